"""``nvs_envs/DeskChain-v0``: one evaluation chain per episode, the instruction advancing on success.

``reset(seed=s, options={"chain": c})`` (``c`` a :class:`~nvs_envs.evaluation.sequences.Chain` or
an index into the 1000 protocol chains; drawn with the env's generator when absent) puts the
desk in the chain's initial symbolic state with :func:`eval_scene_obs`, lets it settle for
:data:`SETTLE_STEPS` still steps, and gives the first subtask's instruction (evaluation phrasing
by default). Each step judges the current subtask between its start and now; on success the
next subtask starts from that state and the returned observation already carries its
instruction. The episode terminates when all tasks succeeded and is truncated when a subtask
is not done within ``ep_len`` steps. Reward: 1 per subtask success.

``info``: ``task`` (the subtask this step was judged on), ``subtask_success``, ``completed``
(successes so far), ``subtask_steps`` (steps spent on the current subtask), ``chain`` (index),
``instruction`` (now in force), ``is_success`` (the whole chain done), ``scene``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.evaluation.eval_reset import SETTLE_STEPS, eval_scene_obs
from nvs_envs.evaluation.sequences import NUM_CHAINS, Chain, sample_chains
from nvs_envs.tasks import get_task, sample_phrasing

CHAIN_OPTIONS = ("chain",)
_STILL = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # relative: hold the pose, gripper open


class DeskChainEnv(DeskEnv):
    """The long-horizon evaluation as a Gymnasium env (see the module docstring)."""

    def __init__(self, scene: str = "D", obs_mode: str = "rgb", render_mode: str | None = None,
                 phrasing: str = "eval", ep_len: int = EP_LEN, settle_steps: int = SETTLE_STEPS) -> None:
        super().__init__(scene=scene, obs_mode=obs_mode, render_mode=render_mode, phrasing=phrasing)
        if int(ep_len) < 1:
            raise ValueError(f"ep_len must be a positive number of steps, got {ep_len}")
        if int(settle_steps) < 0:
            raise ValueError(f"settle_steps must be >= 0, got {settle_steps}")
        self.ep_len, self.settle_steps = int(ep_len), int(settle_steps)
        self.chain: Chain | None = None
        self.completed = 0
        self.subtask_steps = 0

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        options = dict(options or {})
        unknown = set(options) - set(CHAIN_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: {', '.join(CHAIN_OPTIONS)}")
        super(DeskEnv, self).reset(seed=seed)  # gym.Env.reset: seeds np_random
        chain = options.get("chain")
        if chain is None:
            chain = int(self.np_random.integers(NUM_CHAINS))
        if not isinstance(chain, Chain):
            if isinstance(chain, bool) or not isinstance(chain, (int, np.integer)) or not 0 <= chain < NUM_CHAINS:
                raise ValueError(f"options['chain'] must be a Chain or an index in 0..{NUM_CHAINS - 1}, got {chain!r}")
            chain = sample_chains(int(chain) + 1)[int(chain)]
        self.chain, self.completed, self.subtask_steps = chain, 0, 0
        scene_obs = eval_scene_obs(chain.initial, self.sim.variant, self.np_random)
        self.sim.set_from_obs(self.sim.initial_robot_obs(), scene_obs)
        for _ in range(self.settle_steps):
            self.sim.step(_STILL)
        self._start_subtask(self.sim.snapshot())
        return self._observation(self._start), self._info(False)

    def step(self, action):
        if self.chain is None:
            raise RuntimeError("call reset() before step()")
        act = self._validate_action(action)
        self.sim.step(act, absolute=self.action_mode == "absolute")
        now = self.sim.snapshot()
        self.subtask_steps += 1
        judged = self.current_task
        success = bool(get_task(judged).success(self._start, now))
        terminated = truncated = False
        if success:
            self.completed += 1
            if self.completed == len(self.chain.tasks):
                terminated = True
            else:
                self._start_subtask(now)
        elif self.subtask_steps >= self.ep_len:
            truncated = True
        info = self._info(terminated)
        info.update(task=judged, subtask_success=success)
        return self._observation(now), float(success), terminated, truncated, info

    def _start_subtask(self, snap) -> None:
        self._start = snap
        self.current_task = self.chain.tasks[self.completed]
        self.instruction = sample_phrasing(self.current_task, self.np_random, split=self.phrasing)
        self.subtask_steps = 0

    def _info(self, success: bool) -> dict[str, Any]:
        info = super()._info(success)
        info.update(subtask_success=False, completed=self.completed, subtask_steps=self.subtask_steps,
                    chain=None if self.chain is None else self.chain.index)
        return info
