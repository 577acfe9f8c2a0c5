"""Scripted experts: a task name -> a plan, run one relative action at a time.

``make_expert(task, env, rng)`` reads the privileged state of ``env`` through
:class:`DeskView` and never writes to the simulation; its actions go through ``env.step`` like
any policy's, so recorded actions replay exactly. :class:`ExpertAgent` wraps it in the
evaluation protocol (``reset()``, ``act(obs)``), reading the task from the instruction.
"""

from __future__ import annotations

import numpy as np

from nvs_envs.experts.motion import Actions, ExpertConfig, Motion
from nvs_envs.experts.pick import pick_up_dropped, set_down
from nvs_envs.experts.plans import plan_for
from nvs_envs.experts.view import DeskView
from nvs_envs.tasks.language import eval_phrasing, train_phrasings
from nvs_envs.tasks.predicates import TASK_NAMES

_NEEDS_HELD = ("place_in_slider", "place_in_drawer", "stack_block")
MAX_ATTEMPTS = 3  # plans per task: the first and two retries from wherever it left the scene
RETRY_SETTLE = 8  # steps held still before a retry


class Expert:
    """A scripted expert for one task, started from the current state of its env."""

    def __init__(self, task: str, env: object, rng: np.random.Generator,
                 config: ExpertConfig = ExpertConfig()) -> None:
        self.task = task
        self.view = DeskView(env)
        self.motion = Motion(self.view, config, rng)
        self._plan = plan_for(task)
        self.attempts = 1
        self._actions = self._script()
        self.done = False

    def _script(self) -> Actions:
        if self.attempts > 1:
            # a finished plan that is still asked for actions has not succeeded: let the
            # scene settle (a released block may still be landing), then plan again from
            # the state the last attempt left
            yield from self.motion.hold(RETRY_SETTLE)
        if self.task not in _NEEDS_HELD:
            yield from set_down(self.motion)
        else:
            # the block held at the start slipped out on the way: place and stack judge only
            # the start and the end, so take it up again from the work surface
            yield from pick_up_dropped(self.motion)
        yield from self._plan(self.motion)

    def act(self) -> np.ndarray:
        """The next relative action (float32, shape (7,)); after :data:`MAX_ATTEMPTS` plans, holds still.

        ``clean_action`` is then the same action without the DART action noise (the label a
        learner imitates where the noisy one was executed)."""
        while not self.done:
            try:
                action = np.asarray(next(self._actions), np.float32)
                self.clean_action = np.asarray(self.motion.clean_action, np.float32)
                return action
            except StopIteration:
                if self.attempts >= MAX_ATTEMPTS:
                    self.done = True
                else:
                    self.attempts += 1
                    self._actions = self._script()
        hold = np.zeros(7, np.float32)
        hold[6] = self.motion.gripper
        self.clean_action = hold.copy()
        return hold


def make_expert(task: str, env: object, rng: np.random.Generator | None = None,
                config: ExpertConfig = ExpertConfig()) -> Expert:
    """A scripted expert for ``task`` acting in ``env`` (a DeskEnv, wrapped or not, or a DeskSim)."""
    return Expert(task, env, rng if rng is not None else np.random.default_rng(0), config)


def _instruction_table() -> dict[str, str]:
    table: dict[str, str] = {}
    for task in TASK_NAMES:
        for text in (eval_phrasing(task), *train_phrasings(task)):
            table[_normalise(text)] = task
    return table


def _normalise(text: str) -> str:
    return " ".join(text.lower().strip().rstrip(".").split())


class ExpertAgent:
    """The scripted expert as an evaluation agent: ``reset()`` per subtask, ``act(obs)``.

    The task is read from ``obs["instruction"]`` (any of our phrasings); a fresh expert is
    planned from the state at the first ``act`` after each ``reset``.
    """

    def __init__(self, env: object, seed: int = 0, config: ExpertConfig = ExpertConfig()) -> None:
        self.env = env
        self.config = config
        self.rng = np.random.default_rng(seed)
        self._table = _instruction_table()
        self._expert: Expert | None = None
        self._instruction: str | None = None

    def reset(self) -> None:
        self._expert = None
        self._instruction = None

    def act(self, obs: dict) -> np.ndarray:
        text = obs.get("instruction") if isinstance(obs, dict) else None
        if text is None:
            raise ValueError("ExpertAgent needs obs['instruction'] to know its task")
        if self._expert is None or text != self._instruction:
            key = _normalise(text)
            if key not in self._table:
                raise ValueError(f"ExpertAgent does not know the instruction {text!r}")
            self._expert = make_expert(self._table[key], self.env, self.rng, self.config)
            self._instruction = text
        return self._expert.act()
