"""Scripted experts: a task name -> a plan, run one relative action at a time.

``make_expert(task, env, rng)`` reads the privileged state of ``env`` through
:class:`DeskView` and never writes to the simulation; its actions go through ``env.step`` like
any policy's, so recorded actions replay exactly. :class:`ExpertAgent` wraps it in the
evaluation protocol (``reset()``, ``act(obs)``), reading the task from the instruction.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from nvs_envs.experts import plans
from nvs_envs.experts.motion import Actions, ExpertConfig, Motion
from nvs_envs.experts.view import DeskView
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.tasks.language import eval_phrasing, train_phrasings
from nvs_envs.tasks.predicates import COLOURS, TASK_NAMES, get_task

_NEEDS_HELD = ("place_in_slider", "place_in_drawer", "stack_block")
MAX_ATTEMPTS = 3  # plans per task: the first and two retries from wherever it left the scene
RETRY_SETTLE = 8  # steps held still before a retry


def _plan_for(task: str) -> Callable[[Motion], Actions]:
    """The plan of one task (a function of the motion primitives)."""
    get_task(task)
    for colour, block in zip(COLOURS, BLOCKS):
        for side, sign in (("left", 1), ("right", -1)):
            if task == f"rotate_{colour}_block_{side}":
                return lambda m, b=block, s=sign: plans.rotate(m, b, s)
        for side, sign in (("right", 1), ("left", -1)):
            if task == f"push_{colour}_block_{side}":
                return lambda m, b=block, s=sign: plans.push(m, b, s)
        for where in ("table", "slider", "drawer"):
            if task == f"lift_{colour}_block_{where}":
                return lambda m, b=block, w=where: plans.lift(m, b, w)
    table: dict[str, Callable[[Motion], Actions]] = {
        "move_slider_left": lambda m: plans.slide_door(m, +1),
        "move_slider_right": lambda m: plans.slide_door(m, -1),
        "open_drawer": lambda m: plans.drawer(m, +1),
        "close_drawer": lambda m: plans.drawer(m, -1),
        "place_in_slider": lambda m: plans.place(m, "slider"),
        "place_in_drawer": lambda m: plans.place(m, "drawer"),
        "push_into_drawer": plans.push_into_drawer,
        "turn_on_led": plans.press_button,
        "turn_off_led": plans.press_button,
        "turn_on_lightbulb": lambda m: plans.flip_switch(m, True),
        "turn_off_lightbulb": lambda m: plans.flip_switch(m, False),
        "stack_block": plans.stack,
        "unstack_block": plans.unstack,
    }
    return table[task]


class Expert:
    """A scripted expert for one task, started from the current state of its env."""

    def __init__(self, task: str, env: object, rng: np.random.Generator,
                 config: ExpertConfig = ExpertConfig()) -> None:
        self.task = task
        self.view = DeskView(env)
        self.motion = Motion(self.view, config, rng)
        self._plan = _plan_for(task)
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
            yield from plans.set_down(self.motion)
        else:
            # the block held at the start slipped out on the way: place and stack judge only
            # the start and the end, so take it up again from the work surface
            yield from plans.pick_up_dropped(self.motion)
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
