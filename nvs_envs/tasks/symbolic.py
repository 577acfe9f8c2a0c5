"""The symbolic desk state and the symbolic task model of the long-horizon protocol.

A :class:`SymbolicState` abstracts a concrete state to the lights, the door side, whether the
drawer is open and where each block is. :func:`apply` is the model of spec section 5 (task
preconditions -> effects); chain sampling builds on :func:`transitions`, :func:`apply` and
:func:`initial_states`.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from types import MappingProxyType

import numpy as np

from nvs_envs.scene.geometry import DESK
from nvs_envs.scene.variants import BLOCKS, SceneVariant, get_scene
from nvs_envs.state import DRAWER, LED, LIGHTBULB, SLIDER, DeskSnapshot
from nvs_envs.tasks.predicates import BLOCK_SET, COLOURS, ROBOT, TASK_NAMES, get_task

LOCATIONS: tuple[str, ...] = ("table", "slider_right", "slider_left", "drawer", "grasped",
                              "stacked_top", "stacked_bottom")
SLIDER_SIDES = ("right", "left")
DRAWER_STATES = ("closed", "open")

DRAWER_OPEN_Q = 0.11  # drawer joint above which the drawer counts as open (half its 0.22 range)
STACK_DZ = 0.02  # centre height gap, half a block's height, that makes a block-block contact a stack
STACK_XY = 0.04  # without contacts: centres this close horizontally and one block height apart are stacked
SUPPORTS = frozenset({"table", "shelf", "drawer"}) | BLOCK_SET


@dataclass(frozen=True, eq=False)
class SymbolicState:
    """Lights (0/1), door side, drawer state, block locations and whether a block is held.

    ``blocks`` is stored as a read-only mapping in red, blue, pink order; equality and hashing
    go through :meth:`key`, so states can be set members and dict keys.
    """

    led: int
    lightbulb: int
    slider: str
    drawer: str
    blocks: Mapping[str, str]
    grasped: int

    def __post_init__(self) -> None:
        if set(self.blocks) != set(BLOCKS):
            raise ValueError(f"blocks must give a location for exactly {BLOCKS}, got {sorted(self.blocks)}")
        bad = {b: loc for b, loc in self.blocks.items() if loc not in LOCATIONS}
        if bad:
            raise ValueError(f"unknown block locations {bad}; valid: {LOCATIONS}")
        if self.led not in (0, 1) or self.lightbulb not in (0, 1):
            raise ValueError(f"led and lightbulb must be 0 or 1, got {self.led}, {self.lightbulb}")
        if self.slider not in SLIDER_SIDES or self.drawer not in DRAWER_STATES:
            raise ValueError(f"slider must be one of {SLIDER_SIDES} and drawer one of {DRAWER_STATES}, "
                             f"got {self.slider!r}, {self.drawer!r}")
        if self.grasped != int("grasped" in self.blocks.values()):
            raise ValueError(f"grasped={self.grasped} disagrees with block locations {dict(self.blocks)}")
        object.__setattr__(self, "blocks", MappingProxyType({b: self.blocks[b] for b in BLOCKS}))

    def key(self) -> tuple[int, int, str, str, tuple[str, ...], int]:
        """Hashable form: (led, lightbulb, slider, drawer, block locations in BLOCKS order, grasped)."""
        return (self.led, self.lightbulb, self.slider, self.drawer,
                tuple(self.blocks[b] for b in BLOCKS), self.grasped)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SymbolicState) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())

    def __reduce__(self) -> tuple[type, tuple]:
        # the read-only mapping does not pickle; rebuild from a plain dict (for worker processes)
        return (SymbolicState, (self.led, self.lightbulb, self.slider, self.drawer, dict(self.blocks), self.grasped))

    def replace(self, blocks: Mapping[str, str] | None = None, **changes: object) -> SymbolicState:
        """A copy with some fields changed; ``blocks`` updates only the blocks it names.

        ``grasped`` follows the new block locations.
        """
        new_blocks = {**self.blocks, **(blocks or {})}
        fields = {"led": self.led, "lightbulb": self.lightbulb, "slider": self.slider,
                  "drawer": self.drawer, **changes}
        return SymbolicState(blocks=new_blocks, grasped=int("grasped" in new_blocks.values()), **fields)


# ----------------------------------------------------------------- reading a concrete state
def _blocks_in_line(snap: DeskSnapshot, block: str) -> list[str]:
    """Blocks directly above or below ``block``, about one block height away."""
    p = snap.block_pos(block)
    return [o for o in BLOCKS if o != block
            and np.linalg.norm(snap.block_pos(o)[:2] - p[:2]) < STACK_XY
            and abs(snap.block_pos(o)[2] - p[2]) < 3 * STACK_DZ]


def _block_location(snap: DeskSnapshot, variant: SceneVariant, block: str) -> str:
    """Where ``block`` is, from its contacts first and its position where contacts are silent.

    Held: touches the robot and no support (surface or block). Stacked: touches a block (or,
    touching nothing, sits right above or below one) whose centre is at least half a block
    height lower (top) or higher (bottom). Drawer: touches the
    drawer, or its centre lies over the tray below the work surface. Slider: touches the
    shelf, or sits in a compartment's footprint at or above its floor; the side is that of
    the compartment, split at the door origin. Otherwise table. The position rules cover
    blocks that touch nothing at this instant (falling, or placed exactly at contact).
    """
    contacts = frozenset(snap.contacts.get(block, frozenset()))
    if ROBOT in contacts and not contacts & SUPPORTS:
        return "grasped"
    x, y, z = snap.block_pos(block)
    for other in contacts & BLOCK_SET if contacts else _blocks_in_line(snap, block):
        dz = z - snap.block_pos(other)[2]
        if dz > STACK_DZ:
            return "stacked_top"
        if dz < -STACK_DZ:
            return "stacked_bottom"
    in_tray = abs(x - variant.drawer_x) <= DESK.drawer_half_width and DESK.drawer_floor_z < z < DESK.table_z
    if "drawer" in contacts or in_tray:
        return "drawer"
    lo, hi = variant.slider_x - variant.slider_travel, variant.slider_x + variant.slider_travel
    depth = DESK.compartment_y
    in_compartment = lo <= x <= hi and depth[0] <= y <= depth[1] and z >= DESK.table_z
    if "shelf" in contacts or in_compartment:
        return "slider_left" if x < variant.slider_x else "slider_right"
    return "table"


def symbolic_state(snapshot: DeskSnapshot, variant: str | SceneVariant) -> SymbolicState:
    """The symbolic state of a concrete snapshot in scene ``variant``.

    The door is 'left' past half its travel, the drawer 'open' past 0.11 m, a light on above 0.5.
    """
    v = get_scene(variant)
    obs = snapshot.scene_obs
    blocks = {b: _block_location(snapshot, v, b) for b in BLOCKS}
    return SymbolicState(
        led=int(obs[LED] > 0.5), lightbulb=int(obs[LIGHTBULB] > 0.5),
        slider="left" if obs[SLIDER] > v.slider_travel / 2 else "right",
        drawer="open" if obs[DRAWER] > DRAWER_OPEN_Q else "closed",
        blocks=blocks, grasped=int("grasped" in blocks.values()))


# ----------------------------------------------------------------- the task model
_BLOCK_OF = dict(zip(COLOURS, BLOCKS))
# compartment that the door leaves open: door on the right uncovers slider_left and vice versa
_UNCOVERED = {"right": "slider_left", "left": "slider_right"}


def _block_named(task: str) -> str:
    """The block of a per-block task name such as ``lift_red_block_table``."""
    return _BLOCK_OF[task.split("_")[1]]


def _candidates(task: str, s: SymbolicState) -> Iterator[SymbolicState]:
    """Every successor of ``s`` under ``task``, one per binding of its block variables."""
    group, free, at = get_task(task).group, s.grasped == 0, s.blocks
    if group in ("rotate", "push"):
        if free and at[_block_named(task)] == "table":
            yield s
    elif group == "lift":
        block, where = _block_named(task), task.rsplit("_", 1)[1]
        ok = {"table": at[block] == "table",
              "slider": at[block] == _UNCOVERED[s.slider],
              "drawer": at[block] == "drawer" and s.drawer == "open"}[where]
        if free and ok:
            yield s.replace(blocks={block: "grasped"})
    elif group == "slider":
        side = task.rsplit("_", 1)[1]
        if free and s.slider != side:
            yield s.replace(slider=side)
    elif group == "drawer":
        opening = task == "open_drawer"
        if free and s.drawer == ("closed" if opening else "open"):
            yield s.replace(drawer="open" if opening else "closed")
    elif group == "lights":
        _, state, light = task.split("_")  # turn_<on|off>_<lightbulb|led>
        on = int(state == "on")
        if free and getattr(s, light) != on:
            yield s.replace(**{light: on})
    elif group == "place":
        into_slider = task == "place_in_slider"
        if s.grasped and (into_slider or s.drawer == "open"):
            target = _UNCOVERED[s.slider] if into_slider else "drawer"
            for x in BLOCKS:
                if at[x] == "grasped":
                    yield s.replace(blocks={x: target})
    elif group == "stack":
        for x, y in itertools.permutations(BLOCKS, 2):
            if s.grasped and at[x] == "grasped" and at[y] == "table":
                yield s.replace(blocks={x: "stacked_top", y: "stacked_bottom"})
    elif group == "unstack":
        for x, y in itertools.permutations(BLOCKS, 2):
            if free and at[x] == "stacked_top" and at[y] == "stacked_bottom":
                yield s.replace(blocks={x: "table", y: "table"})
    elif group == "push_into_drawer":
        for x in BLOCKS:
            others_in_slider = all(at[b] in ("slider_left", "slider_right") for b in BLOCKS if b != x)
            if free and s.drawer == "open" and at[x] == "table" and others_in_slider:
                yield s.replace(blocks={x: "drawer"})


def transitions(task: str, state: SymbolicState) -> tuple[SymbolicState, ...]:
    """The distinct successors of ``state`` under ``task`` (empty if its preconditions fail).

    More than one means the task is ambiguous here (e.g. stack_block with two blocks on the
    table to stack onto). An unknown task name raises ValueError.
    """
    return tuple(dict.fromkeys(_candidates(task, state)))


def apply(task: str, state: SymbolicState) -> SymbolicState | None:
    """The successor of ``state`` under ``task``, or None unless exactly one transition exists.

    The chain protocol only takes steps with exactly one valid symbolic transition, so an
    ambiguous step counts as not applicable.
    """
    nxt = transitions(task, state)
    return nxt[0] if len(nxt) == 1 else None


def feasible_tasks(state: SymbolicState) -> list[str]:
    """Names (sorted) of the tasks with exactly one transition from ``state``."""
    return [t for t in TASK_NAMES if apply(t, state) is not None]


def initial_states() -> list[SymbolicState]:
    """The 192 initial states of the evaluation protocol, in a fixed order.

    Blocks on table / slider_left / slider_right with one or two on the table and at most one
    per compartment (12 placements), nothing held or in the drawer, times every combination
    of LED, lightbulb, door side and drawer state (16). Order: led, lightbulb, slider, drawer,
    then placements, each varying in the order of its value tuple.
    """
    places = ("table", "slider_left", "slider_right")
    placements = [p for p in itertools.product(places, repeat=len(BLOCKS))
                  if p.count("table") in (1, 2) and p.count("slider_left") <= 1 and p.count("slider_right") <= 1]
    return [SymbolicState(led, bulb, slider, drawer, dict(zip(BLOCKS, p)), 0)
            for led, bulb, slider, drawer in itertools.product((0, 1), (0, 1), SLIDER_SIDES, DRAWER_STATES)
            for p in placements]
