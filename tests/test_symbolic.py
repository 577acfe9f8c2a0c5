"""Symbolic state: reading hand-built snapshots, the task model and the 192 initial states."""

from __future__ import annotations

import pickle
from collections import Counter
from collections.abc import Mapping

import numpy as np
import pytest

from nvs_envs.scene.variants import BLOCKS, get_scene
from nvs_envs.state import DeskSnapshot, block_slice
from nvs_envs.tasks import (
    TASK_NAMES, SymbolicState, apply, feasible_tasks, initial_states, symbolic_state, transitions,
)

RED, BLUE, PINK = BLOCKS
HOME = {RED: (0.05, -0.12, 0.46), BLUE: (0.23, -0.12, 0.46), PINK: (-0.24, 0.09, 0.46)}
RESTING = {RED: {"table"}, BLUE: {"table"}, PINK: {"shelf"}, "robot": set()}


def snap(slider: float = 0.0, drawer: float = 0.0, bulb: int = 0, led: int = 0,
         pos: Mapping[str, tuple[float, float, float]] | None = None,
         contacts: Mapping[str, set[str]] | None = None) -> DeskSnapshot:
    """A scene-D snapshot with red and blue on the table and pink in the left compartment."""
    scene = np.zeros(24)
    scene[:6] = (slider, drawer, 0.0, 0.0, bulb, led)
    for b in BLOCKS:
        scene[block_slice(b)] = (*(pos or {}).get(b, HOME[b]), 0.0, 0.0, 0.0)
    con = {k: frozenset(v) for k, v in {**RESTING, **(contacts or {})}.items()}
    return DeskSnapshot(np.zeros(15), scene, con)


def state(red: str = "table", blue: str = "table", pink: str = "slider_left", *, led: int = 0, lightbulb: int = 0,
          slider: str = "right", drawer: str = "closed") -> SymbolicState:
    blocks = {RED: red, BLUE: blue, PINK: pink}
    return SymbolicState(led, lightbulb, slider, drawer, blocks, int("grasped" in blocks.values()))


# ----------------------------------------------------------------- reading concrete states
def test_reads_default_layout() -> None:
    assert symbolic_state(snap(), "D") == state()


@pytest.mark.parametrize(("scene", "q", "side"), [("D", 0.13, "right"), ("D", 0.15, "left"),
                                                  ("B", 0.15, "right"), ("B", 0.16, "left")])
def test_slider_side_at_half_travel(scene: str, q: float, side: str) -> None:
    assert symbolic_state(snap(slider=q), scene).slider == side


@pytest.mark.parametrize(("q", "drawer"), [(0.0, "closed"), (0.105, "closed"), (0.115, "open"), (0.22, "open")])
def test_drawer_open_past_0_11(q: float, drawer: str) -> None:
    assert symbolic_state(snap(drawer=q), "D").drawer == drawer


def test_lights() -> None:
    s = symbolic_state(snap(bulb=1, led=0), "D")
    assert (s.lightbulb, s.led) == (1, 0)
    s = symbolic_state(snap(bulb=0, led=1), "D")
    assert (s.lightbulb, s.led) == (0, 1)


def test_grasped_block() -> None:
    s = symbolic_state(snap(pos={RED: (0.05, -0.12, 0.55)}, contacts={RED: {"robot"}, "robot": {RED}}), "D")
    assert s.blocks[RED] == "grasped" and s.grasped == 1
    carried = snap(pos={RED: (0.0, 0.0, 0.6)}, contacts={RED: {"robot", "slider"}})  # brushing the door
    assert symbolic_state(carried, "D").blocks[RED] == "grasped"


def test_pushed_block_is_not_grasped() -> None:
    s = symbolic_state(snap(contacts={RED: {"robot", "table"}}), "D")
    assert s.blocks[RED] == "table" and s.grasped == 0


def test_stack_read_by_contact_and_height() -> None:
    stacked = snap(pos={RED: (0.23, -0.12, 0.50)}, contacts={RED: {BLUE}, BLUE: {RED, "table"}})
    s = symbolic_state(stacked, "D")
    assert (s.blocks[RED], s.blocks[BLUE]) == ("stacked_top", "stacked_bottom")
    side_by_side = snap(pos={RED: (0.19, -0.12, 0.46)}, contacts={RED: {BLUE, "table"}, BLUE: {RED, "table"}})
    s = symbolic_state(side_by_side, "D")
    assert (s.blocks[RED], s.blocks[BLUE]) == ("table", "table")


def test_stack_by_position_without_contacts() -> None:
    placed = snap(pos={RED: (0.235, -0.115, 0.50)}, contacts={RED: set(), BLUE: set()})
    s = symbolic_state(placed, "D")
    assert (s.blocks[RED], s.blocks[BLUE]) == ("stacked_top", "stacked_bottom")
    apart = snap(pos={RED: (0.18, -0.12, 0.50)}, contacts={RED: set(), BLUE: set()})  # falling beside blue
    s = symbolic_state(apart, "D")
    assert (s.blocks[RED], s.blocks[BLUE]) == ("table", "table")


def test_block_in_drawer() -> None:
    s = symbolic_state(snap(drawer=0.22, pos={BLUE: (0.2, -0.2, 0.30)}, contacts={BLUE: {"drawer"}}), "D")
    assert s.blocks[BLUE] == "drawer" and s.drawer == "open"


def test_drawer_by_position_without_contacts() -> None:
    placed = snap(drawer=0.22, pos={RED: (0.28, -0.28, 0.30)}, contacts={RED: set()})
    assert symbolic_state(placed, "D").blocks[RED] == "drawer"
    outside_tray = snap(drawer=0.22, pos={RED: (-0.1, -0.28, 0.30)}, contacts={RED: set()})  # D tray: x 0.18 +- 0.22
    assert symbolic_state(outside_tray, "D").blocks[RED] == "table"


@pytest.mark.parametrize(("scene", "x", "where"), [("D", -0.24, "slider_left"), ("D", 0.07, "slider_right"),
                                                   ("B", 0.07, "slider_left"), ("B", 0.2, "slider_right")])
def test_compartment_side_depends_on_scene(scene: str, x: float, where: str) -> None:
    s = symbolic_state(snap(pos={PINK: (x, 0.09, 0.46)}), get_scene(scene))
    assert s.blocks[PINK] == where


def test_compartment_by_position_without_contacts() -> None:
    settling = snap(pos={PINK: (0.07, 0.09, 0.47)}, contacts={PINK: set()})
    assert symbolic_state(settling, "D").blocks[PINK] == "slider_right"
    on_table_edge = snap(pos={PINK: (0.07, 0.0, 0.47)}, contacts={PINK: set()})
    assert symbolic_state(on_table_edge, "D").blocks[PINK] == "table"


# ----------------------------------------------------------------- the state type
def test_state_validation() -> None:
    with pytest.raises(ValueError, match="locations"):
        state(red="floor")
    with pytest.raises(ValueError, match="grasped"):
        SymbolicState(0, 0, "right", "closed", {RED: "grasped", BLUE: "table", PINK: "table"}, 0)
    with pytest.raises(ValueError, match="slider"):
        state(slider="middle")
    with pytest.raises(ValueError, match="exactly"):
        SymbolicState(0, 0, "right", "closed", {RED: "table"}, 0)


def test_state_is_hashable_and_immutable() -> None:
    a, b = state(), state()
    assert a == b and hash(a) == hash(b) and len({a, b, state(led=1)}) == 2
    assert a.key() == (0, 0, "right", "closed", ("table", "table", "slider_left"), 0)
    with pytest.raises(TypeError):
        a.blocks[RED] = "drawer"  # type: ignore[index]
    assert pickle.loads(pickle.dumps(a)) == a


# ----------------------------------------------------------------- the task model
@pytest.mark.parametrize(("task", "before", "after"), [
    ("rotate_red_block_left", state(), state()),
    ("push_blue_block_right", state(), state()),
    ("move_slider_left", state(), state(slider="left")),
    ("move_slider_right", state(slider="left"), state()),
    ("open_drawer", state(), state(drawer="open")),
    ("close_drawer", state(drawer="open"), state()),
    ("turn_on_lightbulb", state(), state(lightbulb=1)),
    ("turn_off_lightbulb", state(lightbulb=1), state()),
    ("turn_on_led", state(), state(led=1)),
    ("turn_off_led", state(led=1), state()),
    ("lift_red_block_table", state(), state(red="grasped")),
    ("lift_pink_block_slider", state(), state(pink="grasped")),
    ("lift_pink_block_slider", state(pink="slider_right", slider="left"), state(pink="grasped", slider="left")),
    ("lift_red_block_drawer", state(red="drawer", drawer="open"), state(red="grasped", drawer="open")),
    ("place_in_slider", state(red="grasped", pink="slider_right"), state(red="slider_left", pink="slider_right")),
    ("place_in_slider", state(red="grasped", slider="left"), state(red="slider_right", slider="left")),
    ("place_in_drawer", state(red="grasped", drawer="open"), state(red="drawer", drawer="open")),
    ("stack_block", state(red="grasped"), state(red="stacked_top", blue="stacked_bottom")),
    ("unstack_block", state(red="stacked_top", blue="stacked_bottom"), state()),
    ("push_into_drawer", state(blue="slider_right", drawer="open"),
     state(red="drawer", blue="slider_right", drawer="open")),
])
def test_transition(task: str, before: SymbolicState, after: SymbolicState) -> None:
    assert apply(task, before) == after


@pytest.mark.parametrize(("task", "before"), [
    ("rotate_pink_block_left", state()),  # pink is in the cabinet
    ("rotate_red_block_left", state(blue="grasped")),  # hand busy
    ("push_red_block_right", state(red="drawer", drawer="open")),
    ("move_slider_left", state(slider="left")),
    ("move_slider_right", state()),
    ("open_drawer", state(drawer="open")),
    ("close_drawer", state()),
    ("close_drawer", state(red="grasped", drawer="open")),
    ("turn_on_led", state(led=1)),
    ("turn_off_lightbulb", state()),
    ("turn_on_lightbulb", state(red="grasped")),
    ("lift_red_block_table", state(blue="grasped")),
    ("lift_pink_block_slider", state(slider="left")),  # door covers slider_left
    ("lift_pink_block_slider", state(pink="slider_right")),  # door covers slider_right
    ("lift_red_block_drawer", state(red="drawer")),  # drawer closed
    ("lift_red_block_slider", state()),  # red is on the table
    ("place_in_slider", state()),  # nothing held
    ("place_in_drawer", state(red="grasped")),  # drawer closed
    ("stack_block", state()),  # nothing held
    ("stack_block", state(red="grasped", blue="slider_right")),  # no block on the table
    ("stack_block", state(red="grasped", pink="table")),  # two possible bases: ambiguous
    ("unstack_block", state()),
    ("push_into_drawer", state(blue="slider_right")),  # drawer closed
    ("push_into_drawer", state(drawer="open")),  # two blocks on the table
])
def test_not_applicable(task: str, before: SymbolicState) -> None:
    assert apply(task, before) is None


def test_ambiguous_stack_has_two_transitions() -> None:
    nxt = transitions("stack_block", state(red="grasped", pink="table"))
    assert {(s.blocks[BLUE], s.blocks[PINK]) for s in nxt} == {("stacked_bottom", "table"), ("table", "stacked_bottom")}


def test_feasible_tasks_of_a_start_state() -> None:
    assert feasible_tasks(state()) == sorted([
        "lift_blue_block_table", "lift_pink_block_slider", "lift_red_block_table", "move_slider_left", "open_drawer",
        "push_blue_block_left", "push_blue_block_right", "push_red_block_left", "push_red_block_right",
        "rotate_blue_block_left", "rotate_blue_block_right", "rotate_red_block_left", "rotate_red_block_right",
        "turn_on_led", "turn_on_lightbulb"])
    assert feasible_tasks(state(red="grasped", drawer="open")) == ["place_in_drawer", "place_in_slider", "stack_block"]


def test_a_chain() -> None:
    s = state()
    for task in ("open_drawer", "lift_red_block_table", "place_in_drawer", "lift_red_block_drawer", "stack_block"):
        s = apply(task, s)
        assert s is not None, task
    assert s == state(red="stacked_top", blue="stacked_bottom", drawer="open")
    assert apply("unstack_block", s) == state(drawer="open")


def test_unknown_task() -> None:
    with pytest.raises(ValueError, match="valid tasks"):
        apply("fly_away", state())


# ----------------------------------------------------------------- initial states
def test_192_initial_states() -> None:
    states = initial_states()
    assert len(states) == 192 == len(set(states))
    assert states == initial_states()  # fixed order
    for s in states:
        where = Counter(s.blocks.values())
        assert s.grasped == 0 and set(where) <= {"table", "slider_left", "slider_right"}
        assert where["table"] in (1, 2) and where["slider_left"] <= 1 and where["slider_right"] <= 1
        assert feasible_tasks(s)
    assert len({(s.led, s.lightbulb, s.slider, s.drawer) for s in states}) == 16
    assert len({s.key()[4] for s in states}) == 12


def test_every_task_reachable_from_initial_states() -> None:
    """Breadth-first over the task model: all 34 tasks get used somewhere within 5 steps."""
    used: set[str] = set()
    frontier = set(initial_states())
    for _ in range(5):
        nxt = set()
        for s in frontier:
            for t in feasible_tasks(s):
                used.add(t)
                nxt.add(apply(t, s))
        frontier = nxt
    assert used == set(TASK_NAMES)
