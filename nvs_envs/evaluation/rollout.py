"""One chain in one env with one agent: the record of :mod:`nvs_envs.evaluation.results`.

The env is reset once per chain; the agent is reset at each subtask, gets the subtask's
instruction and has ``ep_len`` steps; the chain stops at the first failure. Agent and env
faults end the chain as failed with a reason instead of ending the run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from nvs_envs.evaluation.agents import AgentSource
from nvs_envs.evaluation.chain_env import DeskChainEnv
from nvs_envs.evaluation.config import EvalConfig, chain_seed
from nvs_envs.evaluation.sequences import Chain
from nvs_envs.evaluation.video import ChainVideo

MAX_REASON = 300  # characters of an exception message kept in a record


def fault_reason(kind: str, exc: BaseException) -> str:
    """A record's failure reason for ``exc``: ``kind: ExceptionType: message``, cut to MAX_REASON."""
    return f"{kind}: {type(exc).__name__}: {exc}"[:MAX_REASON]


def check_action(action: Any, shape: tuple[int, ...]) -> tuple[np.ndarray | None, str | None]:
    """The action as a float array, or the reason it is unusable."""
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        return None, fault_reason("agent_bad_action", exc)
    if arr.shape != shape:
        return None, f"agent_bad_shape: got {arr.shape}, expected {shape}"
    if not np.all(np.isfinite(arr)):
        return None, "agent_nan: the action holds NaN or inf"
    return arr, None


def make_env(config: EvalConfig, render: bool = False) -> gym.Env:
    """The chain env of ``config`` under its wrappers (``render``: able to render video frames)."""
    env: gym.Env = DeskChainEnv(scene=config.scene, obs_mode=config.obs_mode, phrasing=config.phrasing,
                                ep_len=config.ep_len, render_mode="rgb_array" if render else None)
    for wrapper in config.wrappers:
        env = wrapper.build(env)
    return env


def video_for(chain: Chain, video_dir: str | None, video_k: int) -> ChainVideo | None:
    """The video of ``chain`` when chains 0..video_k-1 are recorded into ``video_dir``, else None."""
    if video_dir is None or chain.index >= video_k:
        return None
    return ChainVideo(Path(video_dir) / f"chain_{chain.index:04d}.mp4")


def run_chain(env: gym.Env, source: AgentSource, chain: Chain, config: EvalConfig,
              video: ChainVideo | None = None) -> dict[str, Any]:
    """Run one chain; the record of :mod:`nvs_envs.evaluation.results`. Agent faults end it as failed."""
    seed = chain_seed(config.seed, chain.index)
    record: dict[str, Any] = {"chain": chain.index, "state_index": chain.state_index, "tasks": list(chain.tasks),
                              "length": 0, "steps": [], "reason": None}
    base = env.unwrapped
    obs, _ = env.reset(seed=seed, options={"chain": chain})
    steps, new_subtask = 0, True
    try:
        agent = source.for_chain(seed)
    except Exception as exc:  # noqa: BLE001 - a broken agent fails its chain, not the run
        record.update(reason=fault_reason("agent_error", exc), steps=[0])
        return record
    if video is not None:
        video.add(base.render(), f"chain {chain.index}  task 1/{len(chain.tasks)}", obs["instruction"])
    while True:
        reason = None
        try:
            if new_subtask:
                agent.reset()
            action = agent.act(obs)
        except Exception as exc:  # noqa: BLE001
            reason = fault_reason("agent_error", exc)
        else:
            action, reason = check_action(action, env.action_space.shape)
        if reason is None:
            instruction = obs["instruction"]
            try:
                obs, _, terminated, truncated, info = env.step(action)
            except Exception as exc:  # noqa: BLE001 - e.g. a wrapper failing on this state
                reason = fault_reason("env_error", exc)
        if reason is not None:
            record["steps"].append(steps)
            record["reason"] = reason
            break
        steps += 1
        new_subtask = bool(info["subtask_success"])
        if video is not None:
            colour = (0, 255, 0) if new_subtask else (255, 80, 80) if truncated else (255, 255, 255)
            k = min(info["completed"] + (not new_subtask), len(chain.tasks))
            video.add(base.render(), f"chain {chain.index}  task {k}/{len(chain.tasks)}  step {steps}",
                      instruction, colour)
        if new_subtask:
            record["length"] += 1
            record["steps"].append(steps)
            steps = 0
        if terminated:
            break
        if truncated:
            record["steps"].append(steps)
            record["reason"] = "timeout"
            break
    if video is not None:
        video.close()
    return record
