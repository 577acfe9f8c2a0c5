"""lift_<block>_<table|slider|drawer> and place_in_<slider|drawer>: a block out of or into a
compartment (the door moved aside first) or the drawer (opened fully first).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nvs_envs.experts.articulations import clear_compartment, drawer, nudge_door_holding
from nvs_envs.experts.compartment import compartment_hand, pick_from_compartment
from nvs_envs.experts.grasp import GRASP, half_extent, open_span
from nvs_envs.experts.motion import Actions, Motion, top_down
from nvs_envs.experts.pick import pick, rake_forward, release_at, set_down
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.state import DRAWER, SLIDER


@dataclass(frozen=True)
class PlaceParams:
    """Carry heights and drawer reach limits of lift and place."""

    front_y: float = -0.09  # TCP y in front of a compartment when carrying a block in
    carry_z: float = 0.64  # ... and its height: the carried block passes over the door handle
    descent_y: float = -0.05  # ... and where it goes down to shelf height (clear of table slots)
    drawer_full_open: float = 0.19  # drawer joint below which a lift out of the drawer first opens it fully
    drawer_reach_y: float = -0.26  # drawer blocks behind this y are close under the desk edge
    drawer_lean: float = 0.45  # rad the fingers lean toward +y for a drawer block close under the desk edge
    # drawer blocks in front of this y leave a hand closing along y clear of the desk edge
    drawer_clear_y: float = -0.30
    drawer_narrow: float = 0.16  # m of open drawer span below which a hand placing into it lies along x


PLACE = PlaceParams()


def lift(m: Motion, block: str, where: str) -> Actions:
    """lift_<block>_<table|slider|drawer>."""
    yield from m.lift_clear()
    if where == "slider":
        yield from clear_compartment(m)
        yield from pick_from_compartment(m, block)
    else:
        if where == "drawer" and m.view.joint(DRAWER) < PLACE.drawer_full_open:
            # a drawer left part-open (open_drawer's task ends at its mark) holds the block close
            # under the desk edge, and a hand reaching in pushes it shut: open it fully first
            yield from drawer(m, +1)
        if where == "drawer" and across_y_near_edge(m, block):
            # the hand, taking it across its short side, would reach under the desk edge: drag
            # it toward the drawer's front first
            yield from rake_forward(m, block, to_y=PLACE.drawer_clear_y, floor=DESK.drawer_floor_z)
            yield from m.lift_clear()
        # a block that fell in right behind the drawer front lies under the desk edge: reach
        # it with the hand leaning back toward the robot
        under_edge = where == "drawer" and m.view.block_pos(block)[1] > PLACE.drawer_reach_y
        yield from pick(m, block, lift=0.1, lean=PLACE.drawer_lean if under_edge else 0.0)


def across_y_near_edge(m: Motion, block: str) -> bool:
    """Whether a block in the drawer can only be grasped across its short side, that side lies
    along y, and a hand closing along y over it would reach the desk edge."""
    v = m.view
    yaw, p = v.block_yaw(block), v.block_pos(block)
    only_short = 2 * v.block_half_size(block)[0] >= GRASP.long_block
    return only_short and abs(np.cos(yaw)) > abs(np.sin(yaw)) and PLACE.drawer_clear_y < p[1] <= PLACE.drawer_reach_y


def place(m: Motion, where: str) -> Actions:
    """place_in_<slider|drawer>: carry the held block into the uncovered compartment or drawer."""
    v = m.view
    block = v.held_block()
    if block is None:
        return
    half_z = v.block_half_size(block)[2]
    if where == "slider":
        yield from m.lift_clear()
        if open_span(m)[1] - open_span(m)[0] < HAND.fit:
            # the door is in the way: nudge it home by its handle with the full hand; failing
            # that, put the block down, push the door and take the block again
            yield from nudge_door_holding(m)
        if open_span(m)[1] - open_span(m)[0] < HAND.fit:
            yield from set_down(m)
            yield from clear_compartment(m)
            yield from pick(m, block, lift=0.1)
        left_open = v.joint(SLIDER) < v.variant.slider_travel / 2  # door on the right
        side = "slider_left" if left_open else "slider_right"
        yield from m.home()  # a known arm posture: the compartments are at the edge of its reach
        if v.held_block() != block:
            return  # it slipped out on the way (a retry picks it up again)
        lo, hi = open_span(m)
        x = float(np.clip(v.variant.slider_slots[side][0], lo + HAND.fit / 2, hi - HAND.fit / 2))
        y = 0.075
        rot = compartment_hand(np.pi / 2, np.array([x, y, DESK.table_z]))
        occupant = _compartment_occupant(m, block, x)
        if occupant is not None:  # set it down in front of the block already there, wholly on
            # the compartment's floor, shoving that block back where the room in front is short
            o = v.block_pos(occupant)
            y = max(DESK.shelf_front_y + half_extent(m, block, 1) + 0.004,
                    o[1] - half_extent(m, occupant, 1) - 0.008 - v.block_half_size(block)[0])
        yield from m.lift_clear()
        # line up in front of the compartment first: on the way the held block would drag the
        # door by its handle, which stands out to y = -0.04
        # high, so as to pass over the blocks on the table, then down just in front of it
        yield from m.move([x, PLACE.front_y, PLACE.carry_z], rot, max_steps=100, tol=0.015)
        if v.held_block() != block:
            return
        yield from m.move([x, PLACE.descent_y, PLACE.carry_z], rot, max_steps=40, tol=0.01)
        yield from m.move([x, PLACE.descent_y, DESK.table_z + half_z + 0.03], rot, max_steps=60, tol=0.01)
        yield from m.move(m.jitter([x, y, DESK.table_z + half_z + 0.03], contact=True), rot, speed=m.config.fine_speed,
                          max_steps=80)  # slowly: a fast arm drifts sideways into the walls
        yield from m.move([x, y, DESK.table_z + half_z + 0.006], rot, speed=m.config.fine_speed, max_steps=40)
        yield from m.grip(close=False)
        p = v.tcp_pos()
        yield from m.move([p[0], -0.05, p[2] + 0.01], max_steps=60, tol=0.01)
    else:
        x = v.variant.drawer_x
        handle_y = v.geom_pos("drawer_handle")[1]
        # the drawer's open span runs from its front wall's inner face to the work surface's
        # front edge; a drawer opened just past open_drawer's 0.12 m leaves about 10 cm
        front = handle_y + DESK.drawer_inner_from_handle
        y = min(handle_y + 0.11, (front + DESK.table_front_y) / 2)
        # in a narrow span the hand must lie along x, or its body catches the surface's edge
        rot = top_down(np.pi / 2) if DESK.table_front_y - front < PLACE.drawer_narrow else None
        yield from m.lift_clear()
        # over the drawer at carrying height first: a slanting descent clips that edge
        yield from m.move([x, y, v.tcp_pos()[2]], rot, max_steps=80, tol=0.015)
        yield from release_at(m, np.array([x, y, DESK.drawer_floor_z + half_z + 0.03]), rot)


def _compartment_occupant(m: Motion, held: str, x: float) -> str | None:
    """A block other than ``held`` lying in the compartment around ``x``."""
    v = m.view
    for b in BLOCKS:
        p = v.block_pos(b)
        if b != held and abs(p[0] - x) < v.variant.slider_travel / 2 and p[1] > DESK.shelf_front_y and p[2] < 0.56:
            return b
    return None
