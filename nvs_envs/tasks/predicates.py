"""The 34 CALVIN subtasks: their names, categories and success oracles.

Every oracle compares the snapshot taken when the subtask began (``start``) with the current
one (``end``); the conditions are those of ``shared/spec/calvin.md`` section 4. Contact sets
name parts (see :data:`nvs_envs.scene.builder.PARTS`): ``table`` is the work surface,
``shelf`` the floor of the slider compartments and ``drawer`` the drawer tray, so that a
block resting in each can be told apart. The 34 tasks are built from ten parametrised
predicates rather than written out one by one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from nvs_envs.errors import InvalidStateError
from nvs_envs.rotations import euler_to_mat, mat_to_euler
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.state import DRAWER, LED, LIGHTBULB, SLIDER, DeskSnapshot, block_slice

Oracle = Callable[[DeskSnapshot, DeskSnapshot], bool]

ROBOT = "robot"
BLOCK_SET = frozenset(BLOCKS)
COLOURS: tuple[str, ...] = tuple(b.removesuffix("_block") for b in BLOCKS)

# thresholds of spec section 4
ROTATE_MIN_DEG, ROTATE_MAX_TILT_DEG, ROTATE_MAX_SHIFT = 60.0, 30.0, 0.1
PUSH_MIN_DX = 0.1
SLIDER_MIN_DQ, DRAWER_MIN_DQ = 0.15, 0.12
LIFT_MIN_DZ = {"table": 0.05, "shelf": 0.03, "drawer": 0.05}
MAX_SPEED = 1.0


@dataclass(frozen=True)
class Task:
    """One subtask: name, chain category (1..11), group, description and success oracle.

    ``success(start, end)`` is true when the change from ``start`` to ``end`` completes the task.
    """

    name: str
    category: int
    group: str
    description: str
    success: Oracle


# ----------------------------------------------------------------- helpers
def _contacts(snap: DeskSnapshot, name: str) -> frozenset[str]:
    return frozenset(snap.contacts.get(name, frozenset()))


def _non_robot(snap: DeskSnapshot, name: str) -> frozenset[str]:
    return _contacts(snap, name) - {ROBOT}


def _euler(snap: DeskSnapshot, block: str) -> np.ndarray:
    return snap.scene_obs[block_slice(block)][3:6]


def _slow(snap: DeskSnapshot, block: str) -> bool:
    """All linear and angular velocity components of ``block`` below 1 (needs ``block_vel``)."""
    if block not in snap.block_vel:
        raise InvalidStateError(f"snapshot has no velocity for {block}; stack/unstack oracles need block_vel")
    return bool(np.all(np.abs(np.asarray(snap.block_vel[block], float)) < MAX_SPEED))


def _light(snap: DeskSnapshot, index: int) -> int:
    return int(snap.scene_obs[index] > 0.5)


def relative_rotation_deg(start: DeskSnapshot, end: DeskSnapshot, block: str) -> np.ndarray:
    """Rotation ``end * start^-1`` of ``block`` as extrinsic xyz Euler angles in degrees."""
    rel = euler_to_mat(_euler(end, block)) @ euler_to_mat(_euler(start, block)).T
    return np.degrees(mat_to_euler(rel))


# ----------------------------------------------------------------- predicates
def _rotate(block: str, sign: int, start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """Yaw of at least 60 deg toward ``sign`` (+1 left), tilt under 30 deg, shift under 0.1 m.

    A block that ends touching nothing but the robot (or nothing at all) is held, not rotated.
    """
    if np.linalg.norm(end.block_pos(block) - start.block_pos(block)) > ROTATE_MAX_SHIFT:
        return False
    if not _non_robot(end, block):
        return False
    x, y, z = (float(a) for a in relative_rotation_deg(start, end, block))
    return abs(x) < ROTATE_MAX_TILT_DEG and abs(y) < ROTATE_MAX_TILT_DEG and ROTATE_MIN_DEG < sign * z < 180.0


def _push(block: str, sign: int, start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """Slid more than 0.1 m along ``sign`` * x while keeping every non-robot support it had."""
    before, after = _non_robot(start, block), _non_robot(end, block)
    if not before or not after or not before <= after:
        return False
    dx = float(end.block_pos(block)[0] - start.block_pos(block)[0])
    return sign * dx > PUSH_MIN_DX


def _joint(index: int, sign: int, threshold: float, start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """Articulation ``index`` of scene_obs moved by more than ``threshold`` toward ``sign``."""
    return sign * float(end.scene_obs[index] - start.scene_obs[index]) > threshold


def _lift(block: str, surface: str, start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """Rested on ``surface`` at the start, raised past the threshold, held by the robot alone."""
    dz = float(end.block_pos(block)[2] - start.block_pos(block)[2])
    return (dz > LIFT_MIN_DZ[surface] and _contacts(end, block) == {ROBOT}
            and surface in _contacts(start, block))


def _place(surface: str, start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """The one block held in the air at the start is let go onto ``surface``."""
    held = _contacts(start, ROBOT)
    if len(held) != 1 or not held <= BLOCK_SET:
        return False
    (block,) = held
    if _contacts(start, block) != {ROBOT}:
        return False
    after = _contacts(end, block)
    return ROBOT not in after and surface in after


def _push_into_drawer(start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """A block lying only on the work surface ends in the drawer, untouched by the robot."""
    return any(_contacts(start, b) == {"table"} and "drawer" in _contacts(end, b)
               and ROBOT not in _contacts(end, b) for b in BLOCKS)


def _switch_light(index: int, on: bool, start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """Light ``index`` of scene_obs went 0 -> 1 (``on``) or 1 -> 0."""
    return (_light(start, index), _light(end, index)) == ((0, 1) if on else (1, 0))


def _stack(start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """A block free of other blocks at the start ends resting on blocks only, and settled."""
    for b in BLOCKS:
        after = _contacts(end, b)
        if not _contacts(start, b) & BLOCK_SET and after and after <= BLOCK_SET and _slow(end, b):
            return True
    return False


def _unstack(start: DeskSnapshot, end: DeskSnapshot) -> bool:
    """A block resting on blocks only (and settled) at the start ends touching no block."""
    for b in BLOCKS:
        before = _contacts(start, b)
        if before and before <= BLOCK_SET and not _contacts(end, b) & BLOCK_SET and _slow(start, b):
            return True
    return False


# ----------------------------------------------------------------- registry
_SIDE = {"left": 1, "right": -1}  # rotation: +z (counter-clockwise from above) is left
_PUSH_SIDE = {"right": 1, "left": -1}  # push: +x is right
_LIFT_FROM = {"table": ("table", 4, "the work surface"),
              "slider": ("shelf", 5, "the floor of a slider compartment"),
              "drawer": ("drawer", 6, "the drawer tray")}


def _build() -> dict[str, Task]:
    tasks: list[Task] = []
    for colour, block in zip(COLOURS, BLOCKS):
        for side, sign in _SIDE.items():
            turn = "counter-clockwise" if side == "left" else "clockwise"
            tasks.append(Task(
                f"rotate_{colour}_block_{side}", 1, "rotate",
                f"Turn the {colour} block {turn} (seen from above) about the vertical axis. "
                f"Starts with the {colour} block on the work surface and nothing held. Succeeds when "
                f"the relative rotation end*start^-1 has extrinsic xyz Euler angles with "
                f"{'60 < z < 180' if sign > 0 else '-180 < z < -60'} deg and |x|, |y| < 30 deg, the "
                f"block moved at most 0.1 m and it still rests on something besides the robot.",
                partial(_rotate, block, sign)))
        for side, sign in _PUSH_SIDE.items():
            tasks.append(Task(
                f"push_{colour}_block_{side}", 1, "push",
                f"Slide the {colour} block toward {'+x' if sign > 0 else '-x'} (the robot's {side}). "
                f"Starts with the {colour} block on the work surface and nothing held. Succeeds when "
                f"it moved {'more than +0.1' if sign > 0 else 'less than -0.1'} m in x and its "
                f"non-robot contacts are non-empty at both ends, the start ones kept at the end.",
                partial(_push, block, sign)))
        for where, (surface, category, words) in _LIFT_FROM.items():
            tasks.append(Task(
                f"lift_{colour}_block_{where}", category, "lift",
                f"Pick the {colour} block up from {words}. Starts with it resting there"
                f"{' with the door uncovering its compartment' if where == 'slider' else ''}"
                f"{' and the drawer open' if where == 'drawer' else ''}, nothing held. Succeeds when "
                f"it rose by more than {LIFT_MIN_DZ[surface]} m, touched '{surface}' at the start "
                f"and touches only the robot at the end.",
                partial(_lift, block, surface)))
    for side, sign in (("left", 1), ("right", -1)):
        tasks.append(Task(
            f"move_slider_{side}", 2, "slider",
            f"Slide the cabinet door to the {side}. Starts with the door on the "
            f"{'right' if sign > 0 else 'left'}. Succeeds when the door joint changed by "
            f"{'more than +' if sign > 0 else 'less than -'}{SLIDER_MIN_DQ} m.",
            partial(_joint, SLIDER, sign, SLIDER_MIN_DQ)))
    for verb, sign in (("open", 1), ("close", -1)):
        tasks.append(Task(
            f"{verb}_drawer", 3, "drawer",
            f"{verb.capitalize()} the drawer under the desk. Starts with the drawer "
            f"{'closed' if sign > 0 else 'open'}. Succeeds when the drawer joint changed by "
            f"{'more than +' if sign > 0 else 'less than -'}{DRAWER_MIN_DQ} m.",
            partial(_joint, DRAWER, sign, DRAWER_MIN_DQ)))
    for where, surface in (("slider", "shelf"), ("drawer", "drawer")):
        tasks.append(Task(
            f"place_in_{where}", 7, "place",
            f"Put the block the robot holds into the "
            f"{'uncovered slider compartment' if where == 'slider' else 'open drawer'}. "
            f"Starts with one block grasped (after a lift). Succeeds when at the start the robot "
            f"touched exactly one body, a block touching only the robot, and at the end the robot "
            f"no longer touches that block and the block touches '{surface}'.",
            partial(_place, surface)))
    tasks.append(Task(
        "push_into_drawer", 9, "push_into_drawer",
        "Sweep a block off the work surface into the open drawer. Starts with one block on the "
        "work surface, the other two in the slider compartments, the drawer open. Succeeds when a "
        "block whose only contact at the start was the work surface ends touching the drawer, "
        "with the robot touching it neither at the start nor at the end.",
        _push_into_drawer))
    for light, index, words in (("lightbulb", LIGHTBULB, "the lightbulb (with the switch)"),
                                ("led", LED, "the LED (with the button)")):
        for on in (True, False):
            state = "on" if on else "off"
            tasks.append(Task(
                f"turn_{state}_{light}", 8, "lights",
                f"Turn {state} {words}. Starts with it {'off' if on else 'on'}. Succeeds when its "
                f"state went {'0 -> 1' if on else '1 -> 0'}.",
                partial(_switch_light, index, on)))
    tasks.append(Task(
        "stack_block", 10, "stack",
        "Set the held block on top of another block. Starts with one block grasped and another "
        "on the work surface. Succeeds when some block that touched no block at the start ends "
        "touching at least one block and nothing else, every velocity component below 1.",
        _stack))
    tasks.append(Task(
        "unstack_block", 11, "unstack",
        "Take the top block off a stack. Starts with one block stacked on another, nothing held. "
        "Succeeds when some block that touched only blocks at the start (with all velocity "
        "components below 1 then) ends touching no block.",
        _unstack))
    return {t.name: t for t in tasks}


TASKS: dict[str, Task] = _build()
TASK_NAMES: tuple[str, ...] = tuple(sorted(TASKS))


def get_task(name: str) -> Task:
    """The task called ``name``; a ValueError lists the valid names for an unknown one."""
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r}; valid tasks: {', '.join(TASK_NAMES)}")
    return TASKS[name]
