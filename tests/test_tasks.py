"""Success oracles of the 34 subtasks on hand-built snapshots: each one true and false."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import NamedTuple

import numpy as np
import pytest

from nvs_envs.errors import InvalidStateError
from nvs_envs.rotations import euler_to_mat, mat_to_euler
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.state import DeskSnapshot, block_slice
from nvs_envs.tasks import TASK_NAMES, TASKS, Task, get_task

COLOURS = ("red", "blue", "pink")
HOME = {"red_block": (0.05, -0.12, 0.46), "blue_block": (0.23, -0.12, 0.46), "pink_block": (-0.24, 0.09, 0.46)}
RESTING = {"red_block": {"table"}, "blue_block": {"table"}, "pink_block": {"shelf"}, "robot": set()}


def snap(slider: float = 0.0, drawer: float = 0.0, bulb: int = 0, led: int = 0,
         pos: Mapping[str, tuple[float, float, float]] | None = None,
         euler: Mapping[str, tuple[float, float, float]] | None = None,
         contacts: Mapping[str, set[str]] | None = None,
         vel: Mapping[str, tuple[float, ...]] | None = None) -> DeskSnapshot:
    """A snapshot with the three blocks at rest in HOME unless overridden."""
    scene = np.zeros(24)
    scene[:6] = (slider, drawer, 0.0, 0.0, bulb, led)
    for b in BLOCKS:
        sl = block_slice(b)
        scene[sl] = (*(pos or {}).get(b, HOME[b]), *(euler or {}).get(b, (0.0, 0.0, 0.0)))
    con = {k: frozenset(v) for k, v in {**RESTING, **(contacts or {})}.items()}
    v = {b: np.asarray((vel or {}).get(b, np.zeros(6)), float) for b in BLOCKS}
    return DeskSnapshot(np.zeros(15), scene, con, {}, v)


def shifted(block: str, d: tuple[float, float, float]) -> dict[str, tuple[float, float, float]]:
    return {block: tuple(np.add(HOME[block], d))}


class Case(NamedTuple):
    task: str
    start: DeskSnapshot
    end: DeskSnapshot
    expected: bool
    label: str


def yawed(base: tuple[float, float, float], deg: float) -> tuple[float, float, float]:
    """Euler angles of ``base`` turned by ``deg`` about the world z axis."""
    rz = euler_to_mat((0.0, 0.0, np.radians(deg)))
    return tuple(mat_to_euler(rz @ euler_to_mat(base)))


def _rotate_cases() -> Iterator[Case]:
    for c, b in zip(COLOURS, BLOCKS):
        for side, sign in (("left", 1), ("right", -1)):
            name, other = f"rotate_{c}_block_{side}", f"rotate_{c}_block_{'right' if sign > 0 else 'left'}"
            start = snap(euler={b: (0.0, 0.0, 0.3)})
            good = snap(euler={b: yawed((0, 0, 0.3), sign * 90)}, pos=shifted(b, (0.02, 0.01, 0)))
            yield Case(name, start, good, True, "quarter turn")
            yield Case(other, start, good, False, "opposite direction")
            yield Case(name, start, snap(euler={b: yawed((0, 0, 0.3), sign * 45)}), False, "only 45 deg")
            yield Case(name, start, snap(euler={b: yawed((0, 0, 0.3), sign * 90)}, pos=shifted(b, (0.11, 0, 0))),
                       False, "moved more than 0.1 m")
            yield Case(name, start, snap(euler={b: yawed((0, 0, 0.3), sign * 90)}, contacts={b: {"robot"}}),
                       False, "ends held by the robot only")
            yield Case(name, start, snap(euler={b: yawed((np.radians(40), 0, 0.3), sign * 90)}),
                       False, "tilted 40 deg")
            wrap = snap(euler={b: (0.0, 0.0, np.radians(170 * sign))})
            yield Case(name, wrap, snap(euler={b: yawed((0, 0, np.radians(170 * sign)), sign * 100)}),
                       True, "across the +-180 wrap")
            lying = (np.pi / 2, 0.0, 0.0)  # block on its side: its own z axis is horizontal
            yield Case(name, snap(euler={b: lying}), snap(euler={b: yawed(lying, sign * 90)}),
                       True, "world-z turn of a tilted block")
            local = tuple(mat_to_euler(euler_to_mat(lying) @ euler_to_mat((0, 0, np.radians(sign * 90)))))
            yield Case(name, snap(euler={b: lying}), snap(euler={b: local}), False, "turn about the block's own z")
            yield Case(name, start, snap(euler={BLOCKS[BLOCKS.index(b) - 1]: yawed((0, 0, 0), sign * 90),
                                                b: (0.0, 0.0, 0.3)}), False, "another block turned")


def _push_cases() -> Iterator[Case]:
    for c, b in zip(COLOURS, BLOCKS):
        for side, sign in (("right", 1), ("left", -1)):
            name, other = f"push_{c}_block_{side}", f"push_{c}_block_{'left' if sign > 0 else 'right'}"
            start = snap(contacts={b: {"table"}})
            good = snap(pos=shifted(b, (sign * 0.15, 0.01, 0)), contacts={b: {"table", "robot"}})
            yield Case(name, start, good, True, "slid 0.15 m")
            yield Case(other, start, good, False, "opposite direction")
            yield Case(name, start, snap(pos=shifted(b, (sign * 0.08, 0, 0)), contacts={b: {"table"}}),
                       False, "only 0.08 m")
            yield Case(name, start, snap(pos=shifted(b, (sign * 0.15, 0, 0.1)), contacts={b: {"robot"}}),
                       False, "carried in the air")
            yield Case(name, start, snap(pos=shifted(b, (sign * 0.15, 0, -0.15)), contacts={b: {"drawer"}}),
                       False, "lost its start support")
            yield Case(name, snap(contacts={b: {"robot"}}), good, False, "no support at the start")


def _joint_cases() -> Iterator[Case]:
    yield Case("move_slider_left", snap(slider=0.0), snap(slider=0.2), True, "door 0 -> 0.2")
    yield Case("move_slider_left", snap(slider=0.0), snap(slider=0.1), False, "door 0 -> 0.1")
    yield Case("move_slider_left", snap(slider=0.28), snap(slider=0.0), False, "door moved right")
    yield Case("move_slider_right", snap(slider=0.28), snap(slider=0.1), True, "door 0.28 -> 0.1")
    yield Case("move_slider_right", snap(slider=0.28), snap(slider=0.2), False, "door 0.28 -> 0.2")
    yield Case("move_slider_right", snap(slider=0.0), snap(slider=0.28), False, "door moved left")
    yield Case("open_drawer", snap(drawer=0.0), snap(drawer=0.2), True, "drawer 0 -> 0.2")
    yield Case("open_drawer", snap(drawer=0.0), snap(drawer=0.1), False, "drawer 0 -> 0.1")
    yield Case("close_drawer", snap(drawer=0.22), snap(drawer=0.05), True, "drawer 0.22 -> 0.05")
    yield Case("close_drawer", snap(drawer=0.22), snap(drawer=0.12), False, "drawer 0.22 -> 0.12")
    yield Case("close_drawer", snap(drawer=0.0), snap(drawer=0.22), False, "drawer opened")


def _lift_cases() -> Iterator[Case]:
    for c, b in zip(COLOURS, BLOCKS):
        for where, surface, enough, too_little in (("table", "table", 0.06, 0.04), ("slider", "shelf", 0.04, 0.02),
                                                  ("drawer", "drawer", 0.06, 0.04)):
            name = f"lift_{c}_block_{where}"
            start = snap(contacts={b: {surface}})
            yield Case(name, start, snap(pos=shifted(b, (0, 0, enough)), contacts={b: {"robot"}}), True, "raised, held")
            yield Case(name, start, snap(pos=shifted(b, (0, 0, too_little)), contacts={b: {"robot"}}),
                       False, "not raised enough")
            yield Case(name, start, snap(pos=shifted(b, (0, 0, enough)), contacts={b: {"robot", surface}}),
                       False, f"still touches the {surface}")
            yield Case(name, start, snap(pos=shifted(b, (0, 0, enough)), contacts={b: set()}), False, "falling freely")
            wrong = "drawer" if surface != "drawer" else "table"
            yield Case(name, snap(contacts={b: {wrong}}), snap(pos=shifted(b, (0, 0, 0.06)), contacts={b: {"robot"}}),
                       False, f"started on the {wrong}")


def _place_cases() -> Iterator[Case]:
    for where, surface in (("slider", "shelf"), ("drawer", "drawer")):
        name = f"place_in_{where}"
        held = snap(contacts={"red_block": {"robot"}, "robot": {"red_block"}})
        yield Case(name, held, snap(contacts={"red_block": {surface}, "robot": set()}), True, "released onto it")
        yield Case(name, held, snap(contacts={"red_block": {surface, "robot"}, "robot": {"red_block", surface}}),
                   False, "still held")
        yield Case(name, held, snap(contacts={"red_block": {"table"}}), False, "put on the table instead")
        yield Case(name, snap(contacts={"red_block": {"robot", "table"}, "robot": {"red_block"}}),
                   snap(contacts={"red_block": {surface}}), False, "block was not in the air at the start")
        yield Case(name, snap(contacts={"red_block": {"robot"}, "robot": {"red_block", "cabinet"}}),
                   snap(contacts={"red_block": {surface}}), False, "robot touched two bodies at the start")
        yield Case(name, snap(contacts={"robot": {"table"}}), snap(contacts={"red_block": {surface}}),
                   False, "robot held no block")


def _push_into_drawer_cases() -> Iterator[Case]:
    name = "push_into_drawer"
    start = snap(contacts={"blue_block": {"table"}}, drawer=0.22)
    inside = shifted("blue_block", (0, -0.05, -0.16))
    yield Case(name, start, snap(pos=inside, contacts={"blue_block": {"drawer"}}, drawer=0.22), True, "swept in")
    yield Case(name, start, snap(pos=inside, contacts={"blue_block": {"drawer", "robot"}}, drawer=0.22),
               False, "robot still touches it")
    in_drawer = snap(pos=inside, contacts={"blue_block": {"drawer"}})
    yield Case(name, snap(contacts={"blue_block": {"table", "robot"}}), in_drawer, False,
               "robot touched it at the start")
    yield Case(name, snap(contacts={"blue_block": {"robot"}}), in_drawer, False, "dropped from the gripper")
    yield Case(name, start, snap(contacts={"blue_block": {"table"}}), False, "stayed on the table")


def _light_cases() -> Iterator[Case]:
    for light in ("lightbulb", "led"):
        key = "bulb" if light == "lightbulb" else "led"
        for on in (True, False):
            name = f"turn_{'on' if on else 'off'}_{light}"
            a, b = (0, 1) if on else (1, 0)
            yield Case(name, snap(**{key: a}), snap(**{key: b}), True, f"{a} -> {b}")
            yield Case(name, snap(**{key: b}), snap(**{key: b}), False, f"{b} -> {b}")
            yield Case(name, snap(**{key: a}), snap(**{key: a}), False, f"{a} -> {a}")
            yield Case(name, snap(**{key: b}), snap(**{key: a}), False, f"{b} -> {a}")
            other = {"bulb": "led", "led": "bulb"}[key]
            yield Case(name, snap(**{other: a}), snap(**{other: b}), False, "the other light changed")


def _stack_cases() -> Iterator[Case]:
    held = snap(contacts={"red_block": {"robot"}, "robot": {"red_block"}})
    on_top = {"red_block": {"blue_block"}, "blue_block": {"red_block", "table"}}
    top = shifted("blue_block", (0, 0, 0.04))
    yield Case("stack_block", held, snap(pos={"red_block": top["blue_block"]}, contacts=on_top), True,
               "resting on blue")
    yield Case("stack_block", held, snap(contacts={"red_block": {"blue_block", "table"}}), False,
               "leaning on the table")
    yield Case("stack_block", held, snap(contacts={"red_block": {"blue_block", "robot"}}), False, "still held")
    yield Case("stack_block", held, snap(contacts=on_top, vel={"red_block": (0, 0, -1.5, 0, 0, 0)}), False, "falling")
    yield Case("stack_block", held, snap(contacts=on_top, vel={"red_block": (0, 0, 0, 0, 1.2, 0)}), False, "spinning")
    yield Case("stack_block", snap(contacts=on_top), snap(contacts=on_top), False, "was already stacked")


def _unstack_cases() -> Iterator[Case]:
    stacked = snap(contacts={"red_block": {"blue_block"}, "blue_block": {"red_block", "table"}})
    yield Case("unstack_block", stacked, snap(contacts={"red_block": {"table"}}), True, "put on the table")
    yield Case("unstack_block", stacked, snap(contacts={"red_block": {"robot"}}), True, "lifted off")
    touching = snap(contacts={"red_block": {"table", "blue_block"}, "blue_block": {"red_block", "table"}})
    yield Case("unstack_block", stacked, touching, False, "still touches blue")
    yield Case("unstack_block", snap(contacts={"red_block": {"blue_block"}}, vel={"red_block": (2.0, 0, 0, 0, 0, 0)}),
               snap(contacts={"red_block": {"table"}}), False, "top block was moving fast at the start")
    yield Case("unstack_block", snap(contacts={"red_block": {"blue_block", "robot"}}),
               snap(contacts={"red_block": {"table"}}), False, "robot touched it at the start")
    yield Case("unstack_block", snap(), snap(), False, "nothing stacked")


CASES: list[Case] = [*_rotate_cases(), *_push_cases(), *_joint_cases(), *_lift_cases(), *_place_cases(),
                     *_push_into_drawer_cases(), *_light_cases(), *_stack_cases(), *_unstack_cases()]


@pytest.mark.parametrize("case", CASES, ids=[f"{c.task}-{c.label}" for c in CASES])
def test_oracle(case: Case) -> None:
    assert TASKS[case.task].success(case.start, case.end) is case.expected


@pytest.mark.parametrize("name", TASK_NAMES)
def test_every_task_has_a_true_and_a_false_case(name: str) -> None:
    outcomes = {c.expected for c in CASES if c.task == name}
    assert outcomes == {True, False}


def test_registry() -> None:
    assert len(TASKS) == 34 and TASK_NAMES == tuple(sorted(TASKS))
    expected = {"rotate": 1, "push": 1, "slider": 2, "drawer": 3, "lights": 8, "place": 7,
                "push_into_drawer": 9, "stack": 10, "unstack": 11}
    lift = {"table": 4, "slider": 5, "drawer": 6}
    for name, task in TASKS.items():
        assert isinstance(task, Task) and task.name == name
        want = lift[name.rsplit("_", 1)[1]] if task.group == "lift" else expected[task.group]
        assert task.category == want, name
        assert len(task.description) > 60 and "Succeeds" in task.description and "Starts" in task.description
    sizes = {g: sum(t.group == g for t in TASKS.values()) for g in (*expected, "lift")}
    assert sizes == {"rotate": 6, "push": 6, "slider": 2, "drawer": 2, "lights": 4, "place": 2,
                     "push_into_drawer": 1, "stack": 1, "unstack": 1, "lift": 9}


def test_get_task() -> None:
    assert get_task("open_drawer") is TASKS["open_drawer"]
    with pytest.raises(ValueError, match="valid tasks: close_drawer, lift_blue_block_drawer"):
        get_task("open_the_drawer")


def test_stack_oracle_needs_velocities() -> None:
    held = snap(contacts={"red_block": {"robot"}, "robot": {"red_block"}})
    end = snap(contacts={"red_block": {"blue_block"}})
    no_vel = DeskSnapshot(end.robot_obs, end.scene_obs, end.contacts)
    with pytest.raises(InvalidStateError, match="block_vel"):
        TASKS["stack_block"].success(held, no_vel)
