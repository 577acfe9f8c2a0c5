"""The desk as a dm_control environment, for dm_env users (Acme-style loops) and ``dm_control.viewer``.

``load("open_drawer", scene="D")`` gives a :class:`dm_control.rl.control.Environment` whose
physics wraps the ``MjModel``/``MjData`` of a :class:`~nvs_envs.envs.DeskEnv`'s own
:class:`~nvs_envs.sim.DeskSim`, and whose task hands the episode start, the action, the
observation and the reward to that env: the same seed and actions give the same observations
as ``gym.make``. A control step is 8 physics steps of 1/240 s (30 Hz).

Observations are an OrderedDict with the Gymnasium env's names and arrays; ``task=None`` (the
language-conditioned ``Desk-v0``) adds ``instruction`` as a 0-d string array. The reward is the
env's (sparse success by default). An episode ends on success with discount 0 (a single-task
env) or after ``max_steps`` steps with discount 1.
"""

from __future__ import annotations

import collections
from typing import Any

import numpy as np
from gymnasium import spaces

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.sim import SUBSTEPS, DeskSim

try:
    from dm_control import mujoco
    from dm_control.mujoco import wrapper
    from dm_control.rl import control
    from dm_env import specs
except ImportError as e:  # the envs-only install has no dm_control
    raise ImportError("nvs_envs.dm needs dm_control: pip install 'nvs-desk[dm]'") from e

Observation = collections.OrderedDict[str, np.ndarray]


class DeskPhysics(mujoco.Physics):
    """A dm_control Physics over a DeskSim's model and data; a step is the desk's own substeps."""

    def __init__(self, sim: DeskSim) -> None:
        self.sim = sim
        super().__init__(wrapper.MjData(sim.data))

    def step(self, nstep: int = 1) -> None:
        """``nstep`` physics steps under the current controls, then the lights (DeskSim.advance).

        The desk's stepping leaves poses and contacts of the state reached up to date, so
        ``legacy_step`` has nothing to add.
        """
        with self.check_invalid_state():
            self.sim.advance(nstep)

    def after_reset(self) -> None:
        """Kinematics with the actuators on: the desk's reset has already set their controls.

        (dm_control's default turns actuation off here, which would leave zero actuator forces.)
        """
        self.forward()


class DeskTask(control.Task):
    """Hands episode start, action, observation and reward to a DeskEnv sharing the physics' sim."""

    def __init__(self, env: DeskEnv, seed: int | None = None, max_steps: int = EP_LEN) -> None:
        if max_steps < 1:
            raise ValueError(f"max_steps must be at least 1, got {max_steps}")
        self.env = env
        self.max_steps = max_steps
        self._seed = seed
        self._steps = 0
        self._observation: Observation = collections.OrderedDict()
        self._reward = 0.0
        self._terminated = False

    def initialize_episode(self, physics: DeskPhysics) -> None:
        """Reset the env: ``seed`` seeds its generator on the first episode, later ones go on from it."""
        obs, _ = self.env.reset(seed=self._seed)
        self._seed = None
        self._steps = 0
        self._record(obs, 0.0, False)

    def before_step(self, action: np.ndarray, physics: DeskPhysics) -> None:
        self.env.apply_action(action)

    def after_step(self, physics: DeskPhysics) -> None:
        obs, reward, terminated, _, _ = self.env.outcome()
        self._steps += 1
        self._record(obs, reward, terminated)

    def action_spec(self, physics: DeskPhysics) -> specs.BoundedArray:
        return _spec(self.env.action_space, "action")

    def observation_spec(self, physics: DeskPhysics) -> collections.OrderedDict[str, specs.Array]:
        return collections.OrderedDict((k, _spec(s, k)) for k, s in self.env.observation_space.items())

    def get_observation(self, physics: DeskPhysics) -> Observation:
        return self._observation

    def get_reward(self, physics: DeskPhysics) -> float:
        return self._reward

    def get_termination(self, physics: DeskPhysics) -> float | None:
        """0 on success (the env terminated), 1 at the step limit (truncation), else None."""
        if self._terminated:
            return 0.0
        return 1.0 if self._steps >= self.max_steps else None

    def _record(self, obs: dict[str, Any], reward: float, terminated: bool) -> None:
        self._observation = collections.OrderedDict(
            (k, np.array(obs[k], dtype=object) if isinstance(obs[k], str) else obs[k])
            for k in self.env.observation_space)
        self._reward = reward
        self._terminated = terminated


class DeskEnvironment(control.Environment):
    """control.Environment whose ``close`` also releases the env's renderer."""

    def close(self) -> None:
        self.task.env.close()


def load(task: str | None, scene: str = "D", *, seed: int | None = None, max_steps: int = EP_LEN,
         **env_kwargs: Any) -> DeskEnvironment:
    """The desk's ``task`` (None: a feasible task per episode, with its instruction) as a dm_env.

    ``env_kwargs`` are DeskEnv's: ``obs_mode`` (default ``rgb``), ``action_mode``, ``reward``,
    ``phrasing``, ``language``.
    """
    env = DeskEnv(scene=scene, task=task, **env_kwargs)
    return DeskEnvironment(DeskPhysics(env.sim), DeskTask(env, seed, max_steps), n_sub_steps=SUBSTEPS)


def _spec(space: spaces.Space, name: str) -> specs.Array:
    """The dm_env spec of a Gymnasium space: Box -> (Bounded)Array, Text -> 0-d StringArray."""
    if isinstance(space, spaces.Text):
        return specs.StringArray((), name=name)
    if not isinstance(space, spaces.Box):
        raise TypeError(f"no dm_env spec for {type(space).__name__} {name!r}")
    if np.isfinite(space.low).all() and np.isfinite(space.high).all():
        return specs.BoundedArray(space.shape, space.dtype, space.low, space.high, name=name)
    return specs.Array(space.shape, space.dtype, name=name)
