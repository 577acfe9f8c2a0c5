"""nvs_envs: the CALVIN desk re-created in MuJoCo, as Gymnasium environments.

Importing the package registers the env ids (Gymnasium 1.x has no plugin entry points):
``nvs_envs/Desk-v0`` (language-conditioned, a feasible task per episode) and one id per
task for single-task RL, e.g. ``nvs_envs/OpenDrawer-v0``. All take ``scene`` ("A".."D"),
``obs_mode`` ("rgb", "rgbd", "state") and ``render_mode`` ("rgb_array", or "human" for MuJoCo's
viewer window). ``nvs_envs/DeskChain-v0`` is the long-horizon evaluation (one 5-task chain per
episode, see :mod:`nvs_envs.evaluation.chain_env`).
"""

from __future__ import annotations

import os

# Headless rendering by default; must be set before mujoco's GL module is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register, registry  # noqa: E402

from nvs_envs.tasks import TASK_NAMES  # noqa: E402

__version__ = "0.1.0"

EP_LEN = 360  # CALVIN's episode length: 12 s at 30 Hz


def task_env_id(task: str) -> str:
    """Registered id of the single-task env of ``task`` (``open_drawer`` -> ``nvs_envs/OpenDrawer-v0``)."""
    return "nvs_envs/" + "".join(part.capitalize() for part in task.split("_")) + "-v0"


def env_ids() -> list[str]:
    """The ids of the desk suite (Desk-v0 and the per-task envs); DeskChain-v0 is registered besides."""
    return ["nvs_envs/Desk-v0", *(task_env_id(t) for t in TASK_NAMES)]


def _register() -> None:
    if "nvs_envs/DeskChain-v0" not in registry:  # terminates and truncates itself, per subtask
        register(id="nvs_envs/DeskChain-v0", entry_point="nvs_envs.evaluation.chain_env:DeskChainEnv")
    if "nvs_envs/Desk-v0" not in registry:
        register(id="nvs_envs/Desk-v0", entry_point="nvs_envs.envs.desk_env:DeskEnv", max_episode_steps=EP_LEN)
    for task in TASK_NAMES:
        env_id = task_env_id(task)
        if env_id not in registry:
            register(id=env_id, entry_point="nvs_envs.envs.desk_env:DeskEnv", max_episode_steps=EP_LEN,
                     kwargs={"task": task})


_register()
