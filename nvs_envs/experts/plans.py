"""One plan per task family, composed from the motion primitives.

A plan is a generator of relative actions that reads the scene when each of its moves starts,
so it works from any start state in which its task is feasible, including a state another
expert left behind (a held block is first set down when the task needs a free gripper).
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from itertools import product

import numpy as np

from nvs_envs.experts.motion import (
    SAFE_Z, Actions, Motion, facing_forward, lean_out, reach_lean, tilted_down, top_down,
)
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.sim import CONTROL_HZ
from nvs_envs.state import DRAWER, SLIDER
from nvs_envs.tasks.predicates import PUSH_MIN_DX

PLACE_DESCENT_Y = -0.05  # ... and where it goes down to shelf height (clear of table slots)
PLACE_FRONT_Y = -0.09  # TCP y in front of a compartment when carrying a block in
PLACE_CARRY_Z = 0.64  # ... and its height: the carried block passes over the door handle
SWITCH_AXIS = np.array([0.0, 0.5, 0.8660254])
YAW_MARGIN = 0.25  # rad kept from the wrist joint's limits
CABINET_NEAR_Y = -0.10  # blocks behind this y are near the cabinet front
COMPARTMENT_FRONT_Y = -0.07  # TCP y in front of the compartments, clear of the door handle
CABINET_FRONT_Y = 0.0  # the door's front face and the cabinet walls start here
HANDLE_FRONT_Y = -0.045  # a hand low over the work surface keeps in front of this y by the door's handle
HAND_LEANS = (0.0, 0.3, 0.5, 0.7)  # rad toward +y tried, least first, for a hand low by the cabinet
NEIGHBOUR_RANGE = 0.13  # other blocks this close steer the closing axis away from them
SWITCH_ON_TILT = 0.45  # rad the fingers lean toward +y when pushing the lever up
SWITCH_OFF_TILT = 0.7  # rad the fingers lean toward +y to reach the raised lever
DOOR_SLACK = 0.03  # m short of its end at which the door counts as fully moved
DOOR_CLEAR_Z = 0.66  # TCP height at which the open fingers pass over the door's top (0.627)
DOOR_SETTLE = 4  # steps the hand holds the door still before letting go
HOLDING_CLEAR_Z = 0.70  # TCP height at which a held block passes over the door's top
HANDLE_NUDGE_Z = 0.56  # TCP height nudging the handle with a full hand: its body clears the door's top
ROTATE_LIFT = 0.06  # m a block is lifted to be turned
ROTATE_HANDLE_RISE = 0.02  # m more it is lifted there: the hand's body then passes over the handle's top
ROTATE_AWAY = 0.07  # m from where the task found it that a block is turned and set down (the task fails
# one moved 0.1 m): carried out so far from the cabinet where taken leaning there, back to so far where a
# rake drew it further
STACK_LEAN_SHIFT = 0.012  # m toward the robot a leaning hand sets a block down on another: tilted with
# the hand, the block reaches further back, and set down centred it would come to rest against the door
PUSH_SHORT = 0.02  # m short of the task's mark at which the cap stops a straight push: only then slant
# (a block stopped closer turns past the round cap and gets there straight)
PUSH_SLOPE_RUN = 0.08  # m of x travel, at least, over which a push line sidesteps the button
PUSH_SLOPE_MAX = 0.6  # dy/dx: the steepest such line (a slanted push slips off a block's corner)
SLIDE_MAX = 0.12  # m a block is pushed sideways over the drawer at most; further it is carried
COMPARTMENT_LEAN_FROM = 0.2  # rad of reach lean beyond which compartments are reached leaning back
COMPARTMENT_TILT = 0.5  # rad the fingers lean toward +y inside a compartment
GRASP_LEANS = (0.0, 0.2, 0.3, 0.4, 0.5)  # rad toward +y tried, least first, for a grasp deep in a compartment
DRAWER_FULL_OPEN = 0.19  # drawer joint below which a lift out of the drawer first opens it fully
DRAWER_REACH_Y = -0.26  # drawer blocks behind this y are close under the desk edge
DRAWER_LEAN = 0.45
DRAWER_SLANTS = (0.0, -0.2, 0.2, -0.35, 0.35)  # rad off a block's sides a drawer grasp may close
LONG_BLOCK = 0.065  # m of length beyond which a block is the long one (8 cm): no grasp along it has room to spare
GRASP_MAX_WIDTH = 0.072  # m of block the open fingers (8.2 cm apart) close across
LONG_GRASP_MAX = 0.081  # m of block length the open fingers straddle with no room to spare
LONG_GRASP_COST = 4.0  # cost of such a grasp: below that of fingers landing on the drawer's walls
DRAWER_CLEAR_Y = -0.30  # drawer blocks in front of this y leave a hand closing along y clear of the desk edge
COMPARTMENT_BACK_Y = DESK.top_plate_front_y - 0.002  # the hand keeps in front of this y low in a compartment (back wall, top plate)
COMPARTMENT_RISE = 0.07  # m a hand closed on a compartment block rises before it backs out: one taken
# off its middle (a wide block squared up only in part) hangs tilted, rises less than the hand and may
# slip out as the hand backs out, so it rises far enough to pass the task's 3 cm first
PUSH_ROOM = 0.04  # m between a block and a wall that the pushing fingertips need
REACH_IN_SPEED = 0.4  # of full speed, moving in over a compartment at SAFE_Z: faster, the stretched-out
# arm's joints (at their torque limits) lag the target and the hand swings off course
REACH_IN_LEASH = 0.02  # m the target may run ahead of the TCP there
REACH_POS_TOL = 0.003  # m: a pose the arm brings the TCP this near counts as within reach
REACH_ROT_TOL = 0.03  # rad: ... and this near in rotation
SLANT_PINCH_OVERLAP = 0.008  # m of a block's half-width along x a slanted pinch keeps between its fingers
SLANTED_LEANS = (0.2, 0.3, 0.35, 0.4)  # rad toward +y tried for a hand grasping a long block across a compartment
DEEP_RAKE_LEANS = (0.6, 0.7, 0.8, 0.9, 1.0)  # rad toward +y tried for a hand raking a block out of a compartment's depth
DEEP_RAKE_Z = 0.006  # m above a block's top that the hand raking it out of a compartment's depth comes down to
DEEP_RAKE_PRESS = 0.015  # m below that the target runs as it pulls: the fingertips press down behind the block
DEEP_RAKE_TO_Y = 0.06  # block y a rake out of a compartment's depth brings it to
DEEP_RAKE_FROM_Y = 0.07  # ... and beyond which a block is raked at all
RAKE_BEFORE_PUSH = 0.03  # m from where a hand closing along x fits beyond which a smaller block lying deep is
# raked forward to the slanted pinch rather than pushed along x (a long push is slow and fails more)
DEEP_RAKE_SLANT = 0.5  # rad off -y toward the compartment's middle that the rake pulls (away from the wall)
DRAG_OUT_Z = -0.008  # m above a block's top a dragging hand comes down to where it fits (more of its back to pull)
DRAG_OUT_YS = (-0.12, -0.07, -0.03)  # block y a drag out of a compartment brings it to, farthest first
HANDLE_GRIP_OFFSET = 0.006  # m in front of the door handle's centre line to grip it
DRAWER_GRIP_DOWN = 0.2  # rad the fingers gripping the drawer handle point below level: level, the arm stops
# 2 cm short of the handle in D and B (the fingertips then hold only its front edge and, with action noise, slip)
DRAWER_GRASP_RISE = 0.008  # m above a drawer block's middle it is grasped: the hand then passes over the drawer's walls
DRAWER_NARROW = 0.16  # m of open drawer span below which a hand placing into it lies along x
RAKE_TO_Y = -0.115  # block y a rake off the cabinet front brings a block to
RAKE_TO_Y_MIN = -0.15  # ... and at most, so that it stays clear of the desk's front edge (-0.18)
RAKE_TILT = 0.6  # rad the fingers lean toward +y when raking a block forward
RAKE_Z = 0.022  # m above the floor the raking TCP pulls at
RAKE_TIP = 0.12  # rad of tilt at which a raked block is being pulled over
STALL_STEPS = 10  # steps a hand held up, moving under 2 mm, is given before a rake goes on
RAKE_STEEP_TILT = 0.8  # rad the fingers lean once a block began to tip: they then press its back edge down as much as they pull
FLICK_FROM = 0.07  # m of push travel after which the steady push turns into a flick
FLICK_LEAD = 0.02  # m the target leads the TCP in the flick's steady push
FLICK_SLIDE = 0.8 * 0.051  # m a block slides on alone per (m/s)^2 of speed: 0.8 v^2 / (2 mu g), mu 0.8
FLICK_MIN_STEP = 0.002  # m per step below which the block is not being pushed along
FLICK_PAD = 0.002  # m: a step more would take the block this close to the mark: brake
FLICK_TRIES = 5
FLICK_EDGE_ROOM = 0.04  # m of room past the mark short of which a push is not flicked: it would slide off the desk
EDGE_KEEP = 0.004  # m a pushed block's middle keeps inside the desk's side edge
FLICK_HELD_UP = 0.005  # m: a flick moving the block less (or under half the way left) is held up
FLICK_RUN_UP = 0.04  # m behind the block a retried flick starts from


# --------------------------------------------------------------------------- grasp geometry
def _wrist_overrun(m: Motion, yaw: float, turns: tuple[float, ...] = (0.0,)) -> float:
    """How far (rad) turning the hand to TCP ``yaw``, and on by each of ``turns``, would take
    the wrist joint past its limits less YAW_MARGIN (0: it stays within them)."""
    q7, lo, hi = m.view.joint7()
    yaw_now = float(m.view.target_euler()[2])
    q_pred = [q7 - (yaw + t - yaw_now) for t in turns]
    return max(0.0, lo + YAW_MARGIN - min(q_pred)) + max(0.0, max(q_pred) - hi + YAW_MARGIN)


def _closing(yaw: float) -> np.ndarray:
    """The horizontal unit along which the fingers of a hand at TCP ``yaw`` close (heading ``yaw - pi/2``)."""
    return np.array([np.sin(yaw), -np.cos(yaw)])


def grasp_yaws(m: Motion, block: str, turns: tuple[float, ...] = (0.0,)) -> float:
    """TCP yaw for a top-down grasp of ``block``, chosen among the equivalent ones so that
    the wrist stays within its limits for every extra turn in ``turns`` (rad, world yaw),
    the hand (long along its closing axis) keeps off the cabinet, and the wrist turns least.

    The closing axis is at heading ``yaw - pi/2``; a block whose long side fits between the
    fingers may be taken across either side (every quarter turn), a big one only across its
    short side (every half turn).
    """
    v = m.view
    heading = v.block_yaw(block)
    fits_long = 2 * v.block_half_size(block)[0] < LONG_BLOCK
    step = np.pi / 2 if fits_long else np.pi
    yaw_now = float(v.target_euler()[2])
    here = v.block_pos(block)
    # the other blocks, and the button (fingers coming down on it toggle the LED)
    neighbours = [v.block_pos(b)[:2] - here[:2] for b in BLOCKS if b != block] + [v.geom_pos("button_cap")[:2] - here[:2]]
    neighbours = [d for d in neighbours if 0.01 < np.linalg.norm(d) < NEIGHBOUR_RANGE]
    # in the drawer, whose open span is shorter than the hand, the fingers may also close
    # across the block at a slant, which the grasp then squares up
    in_drawer = _in_drawer(here)
    candidates = [(heading + k * step + slant, slant) for k, slant in
                  product(range(-6, 7), DRAWER_SLANTS if in_drawer else (0.0,))]
    # a long drawer block the short-side grasp cannot reach (e.g. lying against the front
    # wall) may be taken along its length, which the open fingers only just straddle
    along = in_drawer and not fits_long and 2 * v.block_half_size(block)[0] <= LONG_GRASP_MAX
    if along:
        candidates += [(heading + np.pi / 2 + k * np.pi, 0.0) for k in range(-3, 4)]
    best, best_cost = None, np.inf
    for yaw, slant in candidates:
        closing = _closing(yaw)
        if slant and _width_along(m, block, closing) > GRASP_MAX_WIDTH:
            continue
        out = _wrist_overrun(m, yaw, turns)
        # hand long along y (closing axis along y, |cos yaw| near 1) reaches into the cabinet
        cost = abs(yaw - yaw_now) + 100.0 * out + (5.0 if not hand_clear(m, block, yaw) else 0.0)
        cost += abs(slant) + (5.0 if in_drawer and not _drawer_clear(m, block, yaw) else 0.0)
        lean, outward = reach_lean(here)
        cost += 3.0 * lean * abs(closing @ outward)  # a leaning hand grips best across the lean
        cost += sum(3.0 * abs(closing @ d) / np.linalg.norm(d) for d in neighbours)  # fingers hit neighbours
        if along and _width_along(m, block, closing) > GRASP_MAX_WIDTH:
            cost += LONG_GRASP_COST
        if cost < best_cost:
            best, best_cost = yaw, cost
    return float(best)


def _on_table(pos: np.ndarray) -> bool:
    """Whether a block at ``pos`` lies on the work surface (not stacked, held or in a compartment above it)."""
    return bool(pos[2] < DESK.table_z + 0.03)


def _in_drawer(pos: np.ndarray) -> bool:
    """Whether a block at ``pos`` lies in the drawer, below the work surface."""
    return bool(pos[2] < DESK.table_z - 0.05)


def _width_along(m: Motion, block: str, direction: np.ndarray) -> float:
    """The block's horizontal extent along the unit ``direction``."""
    hx, hy, _ = m.view.block_half_size(block)
    yaw = m.view.block_yaw(block)
    u = np.array([np.cos(yaw), np.sin(yaw)])
    return float(2 * (hx * abs(direction @ u) + hy * abs(direction[0] * u[1] - direction[1] * u[0])))


def _finger_reach(closing: np.ndarray, axis: int) -> float:
    """How far (at least HAND.finger_radius) an open finger of a hand closing along ``closing``
    reaches from its middle along world ``axis`` (0 x, 1 y): wide across the closing axis."""
    return max(HAND.finger_radius, HAND.finger_half_thickness * abs(closing[axis]) + HAND.finger_half_width * abs(closing[1 - axis]))


def _drawer_clear(m: Motion, block: str, yaw: float) -> bool:
    """Whether a top-down grasp of a drawer block at TCP ``yaw`` (moved off the walls as
    :func:`_drawer_shift` says) keeps the open fingers off the drawer's front wall and the
    hand's far end short of the desk edge."""
    v = m.view
    closing = _closing(yaw)
    p = v.block_pos(block)[:2] + _drawer_shift(m, block, yaw)
    front = v.geom_pos("drawer_handle")[1] + DESK.drawer_inner_from_handle
    fingers_y = [p[1] + side * HAND.finger_span * closing[1] for side in (-1, 1)]
    reach = HAND.half_length * abs(closing[1]) + HAND.half_width * abs(closing[0])
    return min(fingers_y) > front + _finger_reach(closing, 1) + 0.004 and p[1] + reach < DESK.table_front_y - 0.003


def _drawer_shift(m: Motion, block: str, yaw: float) -> np.ndarray:
    """How far (x, y) to move a top-down grasp of a drawer block at TCP ``yaw`` along the
    closing axis so that the open fingers come down clear of the drawer's front and side
    walls: the fingers, 8 cm apart, may stand off-centre by what the block leaves them
    (they centre it as they close). The least such shift, or as much as there is."""
    v = m.view
    p = v.block_pos(block)[:2]
    c = _closing(yaw)
    room = max(0.0, HAND.finger_gap - _width_along(m, block, c) / 2)
    front = v.geom_pos("drawer_handle")[1] + DESK.drawer_inner_from_handle + _finger_reach(c, 1) + 0.004
    left = v.geom_box("drawer_side_l")[1][0] + HAND.finger_radius + 0.003
    right = v.geom_box("drawer_side_r")[0][0] - HAND.finger_radius - 0.003
    lo, hi = -room, room  # the shift t along c: each finger at p + (t +- HAND.finger_span) c
    for side in (-1.0, 1.0):
        for axis, bound, above in ((1, front, True), (0, left, True), (0, right, False)):
            k = c[axis]
            if abs(k) < 1e-6:
                continue
            # finger coordinate p[axis] + (t + side * HAND.finger_span) * k against the bound
            t_edge = (bound - p[axis]) / k - side * HAND.finger_span
            if (k > 0) == above:
                lo = max(lo, t_edge)
            else:
                hi = min(hi, t_edge)
    t = 0.0 if lo <= 0.0 <= hi else (lo if lo > 0.0 else hi)
    return float(np.clip(t, -room, room)) * c


def _clear_y(m: Motion, block: str, yaw: float) -> float:
    """The y in front of which a top-down grasp of ``block`` at TCP ``yaw`` keeps the hand
    off the cabinet and the door's handle."""
    reach = HAND.half_length * abs(np.cos(yaw)) + HAND.half_width * abs(np.sin(yaw))
    across = HAND.half_length * abs(np.sin(yaw)) + HAND.half_width * abs(np.cos(yaw))
    x = m.view.block_pos(block)[0]
    return _cabinet_front(m, x - across, x + across) - reach


def hand_clear(m: Motion, block: str, yaw: float) -> bool:
    """Whether a top-down grasp of ``block`` at TCP ``yaw`` keeps the hand off the cabinet
    and the door's handle."""
    return bool(m.view.block_pos(block)[1] < _clear_y(m, block, yaw))


def _cabinet_front(m: Motion, x_lo: float, x_hi: float) -> float:
    """The y that a hand spanning ``x_lo``..``x_hi`` low over the work surface keeps in front
    of: the door's handle where it lies in that span, else the cabinet's front."""
    handle_x = m.view.geom_pos("slider_handle")[0]
    return HANDLE_FRONT_Y if x_lo - 0.01 < handle_x < x_hi + 0.01 else CABINET_FRONT_Y - 0.004


def _cabinet_lean(m: Motion, yaw: float, y: float, x_lo: float, x_hi: float) -> float | None:
    """The least lean toward +y that keeps a hand at TCP ``yaw`` and ``y``, spanning
    ``x_lo``..``x_hi``, off the cabinet and the door's handle (None: none does)."""
    front = _cabinet_front(m, x_lo, x_hi)
    for lean in HAND_LEANS:
        if y + _hand_corners(tilted_down(yaw, lean))[:, 1].max() < front:
            return lean
    return None


def _rake_room(m: Motion, block: str) -> bool:
    """Whether the raking fingertips fit in behind a block in front of the cabinet: only the
    door's handle, standing out from the door, leaves them no room."""
    v = m.view
    p = v.block_pos(block)
    behind = p[1] + _half_extent(m, block, 1) + 0.028
    front = _cabinet_front(m, p[0] - HAND.half_length, p[0] + HAND.half_length)
    return front != HANDLE_FRONT_Y or behind + HAND.finger_half_width < front


def _cabinet_grasp(m: Motion, block: str, turns: tuple[float, ...]) -> tuple[float, float] | None:
    """For a block close in front of the cabinet: a grasp closing along x with the fingers
    leaning toward +y, which keeps the hand in front of the cabinet and the door's handle,
    as (yaw, lean); None if the block is too wide across x or no lean clears."""
    if _width_along(m, block, np.array([1.0, 0.0])) > GRASP_MAX_WIDTH:
        return None
    yaw = _along_x_yaw(m, turns)
    p = m.view.block_pos(block)
    lean = _cabinet_lean(m, yaw, p[1], p[0] - HAND.half_length, p[0] + HAND.half_length)
    return None if lean is None else (yaw, lean)


def _along_x_yaw(m: Motion, turns: tuple[float, ...] = (0.0,)) -> float:
    """The TCP yaw closing along x nearest the hand's, preferring one that keeps the wrist
    (turned on by each of ``turns``) within its limits."""
    yaw_now = float(m.view.target_euler()[2])
    return float(min((np.pi / 2 + k * np.pi for k in range(-3, 4)),
                     key=lambda y: abs(y - yaw_now) + 100.0 * (_wrist_overrun(m, y, turns) > 0)))


def rake_forward(m: Motion, block: str, to_y: float = RAKE_TO_Y, floor: float = DESK.table_z,
                 upright: bool = False) -> Actions:
    """Drag a block toward -y (away from the cabinet, or from under the desk edge in the
    drawer) with the closed fingertips tilted forward, reaching behind it while the hand
    stays in front of it; ``floor`` is the height of the surface it lies on. ``upright``
    (a block to be turned, which the task fails tipped over): a block that begins to tip is
    let fall back and pulled on with the fingers steeper, pressing its back edge down."""
    v = m.view
    yield from m.grip(close=True)
    rot = tilted_down(np.pi / 2, RAKE_TILT)
    p = v.block_pos(block)
    behind = p[1] + _half_extent(m, block, 1) + 0.028  # the leaning finger clears the top edge
    yield from m.move(m.jitter([p[0], behind - 0.03, floor + SAFE_Z - 0.04 - DESK.table_z]), rot, max_steps=100, tol=0.01,
                      until=_stalled(m))
    yield from m.move([p[0], behind, floor + RAKE_Z], rot, speed=m.config.fine_speed, max_steps=60, until=_stalled(m))

    def tipping() -> bool:
        return _tilt(m, block) > RAKE_TIP

    yield from m.push([p[0], to_y - 0.06, floor + RAKE_Z], rot, max_steps=80,
                      until=lambda: v.block_pos(block)[1] < to_y or (upright and tipping()))
    if upright and tipping():  # the fingertip rode up the block's back and pulls it over: let it fall
        # back, and pull on with the fingers steeper
        yield from m.move(v.tcp_pos() + [0.0, 0.01, 0.0], rot, max_steps=10, tol=0.004)
        yield from m.hold(6)
        q = v.block_pos(block)
        back = q[1] + _half_extent(m, block, 1) + 0.028
        steep = tilted_down(np.pi / 2, RAKE_STEEP_TILT)
        yield from m.move([q[0], back, floor + RAKE_Z + 0.03], steep, max_steps=40, tol=0.006)
        yield from m.move([q[0], back, floor + RAKE_Z], steep, speed=m.config.fine_speed, max_steps=40)
        yield from m.push([q[0], to_y - 0.06, floor + RAKE_Z], steep, max_steps=80,
                          until=lambda: v.block_pos(block)[1] < to_y)
    yield from m.move(v.tcp_pos() + [0.0, -0.02, 0.1], rot, max_steps=30, tol=0.015)


def _stalled(m: Motion, steps: int = STALL_STEPS) -> Callable[[], bool]:
    """A move's ``until``, read once a step: the hand has moved under 2 mm over the last
    ``steps`` steps while its target lies over 1 cm off (held up, e.g. on the door's handle)."""
    trail: list[np.ndarray] = []

    def stalled() -> bool:
        v = m.view
        trail.append(v.tcp_pos())
        del trail[:-steps]
        far = np.linalg.norm(v.target_pos() - trail[-1]) > 0.01
        return len(trail) == steps and far and float(np.linalg.norm(trail[-1] - trail[0])) < 0.002

    return stalled


def _tilt(m: Motion, block: str) -> float:
    """How far (rad) the block's most upright axis leans from the vertical (any face down: 0)."""
    r = m.view.block_mat(block)
    return float(np.arccos(np.clip(np.abs(r[2]).max(), 0.0, 1.0)))


def _half_extent(m: Motion, block: str, axis: int) -> float:
    """Half the block's horizontal extent along world axis ``axis`` (0 x, 1 y)."""
    hx, hy, _ = m.view.block_half_size(block)
    yaw = m.view.block_yaw(block)
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    return float(hx * c + hy * s) if axis == 0 else float(hx * s + hy * c)


def _footprint_radius(m: Motion, block: str) -> float:
    """The radius of the circle around a block's footprint, whatever its yaw."""
    return float(np.hypot(*m.view.block_half_size(block)[:2]))


def _in_finger_way(m: Motion, block: str, yaw: float) -> str | None:
    """A table block that the open fingers would land on when grasping ``block`` at ``yaw``."""
    v = m.view
    g = v.block_pos(block)[:2]
    closing = _closing(yaw)
    for other in BLOCKS:
        if other == block or not _on_table(v.block_pos(other)):
            continue
        o = v.block_pos(other)[:2]
        r = _footprint_radius(m, other)
        if any(np.linalg.norm(g + side * HAND.finger_span * closing - o) < r + HAND.finger_radius for side in (-1, 1)):
            return other
    return None


def nudge_away(m: Motion, other: str, block: str, yaw: float) -> Actions:
    """Slide ``other`` across the grasp's closing axis, away from the grasp point, until it is
    clear of the fingers' way to ``block`` (e.g. a block pushed up against it); a block right
    in line goes toward the middle of the work surface."""
    v = m.view
    d = np.array([np.cos(yaw), np.sin(yaw)])  # across the closing axis
    o = v.block_pos(other)
    r = _footprint_radius(m, other)
    side = float((o[:2] - v.block_pos(block)[:2]) @ d)
    y_mid = (v.variant.table[2] + v.variant.table[3]) / 2
    if side < -0.01 or (abs(side) <= 0.01 and (o[1] + 0.05 * d[1] - y_mid) ** 2 > (o[1] - 0.05 * d[1] - y_mid) ** 2):
        d = -d
    shift = float(np.clip(r + HAND.finger_radius + 0.012 - abs(side), 0.03, 0.1))
    start = o[:2] - d * (r + 0.02)
    rot = top_down(float(np.arctan2(d[1], d[0])) + np.pi / 2)  # fingers side by side across d
    yield from m.grip(close=True)
    yield from m.move(m.jitter([start[0], start[1], SAFE_Z - 0.05]), rot, max_steps=100, tol=0.01)
    yield from m.move([start[0], start[1], DESK.table_z + 0.015], rot, speed=m.config.fine_speed, max_steps=50)
    goal = o[:2] + d * shift
    yield from m.push([goal[0] - d[0] * (r + 0.01), goal[1] - d[1] * (r + 0.01), DESK.table_z + 0.015], rot, max_steps=60)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.1], rot, max_steps=30, tol=0.015)
    yield from m.grip(close=False)


def pick(m: Motion, block: str, lift: float = 0.1, turns: tuple[float, ...] = (0.0,), tries: int = 3,
         lean: float = 0.0, upright: bool = False, rake: bool = True) -> Generator[np.ndarray, None, bool]:
    """Top-down grasp of ``block`` and a lift of ``lift`` m, retried if the block slipped
    away; a block lying close in front of the cabinet, where a top-down hand would strike it
    or the door's handle, is raked forward where the fingertips find room behind it
    (``upright``: kept from tipping, see :func:`rake_forward`), else taken with the fingers
    leaning toward +y; not ``rake``: the leaning grasp first, the rake only where that does
    not fit. ``lean`` tilts the fingers toward +y (the hand toward the robot), e.g. under the
    desk edge. Returns whether it took the block leaning in front of the cabinet."""
    v = m.view
    for _ in range(tries):
        yaw, tilt, leaned = grasp_yaws(m, block, turns), lean, None
        on_table = _on_table(v.block_pos(block))
        if not hand_clear(m, block, yaw) and CABINET_NEAR_Y < v.block_pos(block)[1] < 0.0 \
                and v.block_pos(block)[2] < DESK.table_z + 0.1:
            # a stacked block cannot be raked, nor one the handle leaves no room behind
            leaned = None if on_table and rake and _rake_room(m, block) else _cabinet_grasp(m, block, turns)
            if leaned is not None:
                yaw, tilt = leaned
            elif on_table:
                # far enough out that the grasp after it keeps the hand off the handle (a
                # long block is taken across its short side, the hand reaching 10 cm toward it)
                out = max(min(RAKE_TO_Y, _clear_y(m, block, grasp_yaws(m, block, turns)) - 0.003), RAKE_TO_Y_MIN)
                yield from rake_forward(m, block, to_y=out, upright=upright)
                yaw = grasp_yaws(m, block, turns)
        crowding = _in_finger_way(m, block, yaw)
        if crowding is not None and _on_table(v.block_pos(block)):
            yield from nudge_away(m, crowding, block, yaw)
            # the wrist turned while nudging
            yaw = grasp_yaws(m, block, turns) if leaned is None else (_cabinet_grasp(m, block, turns) or leaned)[0]
        rot = tilted_down(yaw, tilt) if tilt else top_down(yaw)
        p = v.block_pos(block)
        shift = np.append(_drawer_shift(m, block, yaw), 0.0) if _in_drawer(p) else np.zeros(3)
        above = np.array([p[0], p[1], max(p[2] + 0.09, min(SAFE_Z, p[2] + 0.14))]) + shift
        exact = turns != (0.0,)
        yield from m.move(m.jitter(above), rot, max_steps=100, tol=0.01, exact=exact)
        yield from m.grip(close=False)
        p = v.block_pos(block)
        grasp = np.array([p[0], p[1], p[2] + (DRAWER_GRASP_RISE if _in_drawer(p) else -0.004)]) + shift
        # not halted: a hand held up on the block's edge or a drawer wall slips down beside the block
        # as it presses on (halted here, A's drawer lifts lost 4 starts in 100)
        yield from m.move(m.jitter(grasp, contact=True), rot, speed=m.config.fine_speed, max_steps=60, exact=exact,
                          halt=False)
        yield from m.grip(close=True)
        if v.held_block() == block:
            break
        yield from m.grip(close=False)
        yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.08], rot, max_steps=30, tol=0.015)
    if leaned is not None and v.held_block() == block:
        yield from _slide_from_under_handle(m, block)
    if lift > 0:
        target = v.tcp_pos() + [0.0, 0.0, lift]
        yield from m.move(target, None, speed=m.config.fine_speed, max_steps=60, tol=0.01)
    return leaned is not None


def _slide_from_under_handle(m: Motion, block: str) -> Actions:
    """Draw a held block that lies partly under the door's handle (its bar hangs 4.5 cm above
    the work surface, a block stands 4 cm) out toward -y along the table before lifting it:
    lifted there, the fingers strike the bar and the block slips out."""
    v = m.view
    p, h = v.block_pos(block), v.geom_pos("slider_handle")
    ext_x = _half_extent(m, block, 0) + HAND.finger_half_width
    out = p[1] + _half_extent(m, block, 1) - (HANDLE_FRONT_Y - 0.006)
    if out > 0 and abs(p[0] - h[0]) < ext_x + DESK.door_handle_half_width:
        yield from m.move(v.tcp_pos() + [0.0, -out, 0.002], None, speed=m.config.fine_speed, max_steps=30, tol=0.004)


def release_at(m: Motion, pos: np.ndarray, rot: np.ndarray | None = None, *, retreat: float = 0.08,
               until: Callable[[], bool] | None = None) -> Actions:
    """Carry the held block to ``pos`` (TCP), open and back off upward by ``retreat``."""
    v = m.view
    p = v.tcp_pos()
    if p[2] < pos[2] + 0.04:
        yield from m.move([p[0], p[1], pos[2] + 0.05], rot, max_steps=40, tol=0.01)
    yield from m.move(m.jitter([pos[0], pos[1], pos[2] + 0.05]), rot, max_steps=100, tol=0.01)
    yield from m.move(m.jitter(pos, contact=True), rot, speed=m.config.fine_speed, max_steps=50)
    yield from m.grip(close=False)
    p = v.tcp_pos()
    yield from m.move(p + [0.0, 0.0, retreat], rot, max_steps=40, tol=0.015, until=until)


def free_table_spot(m: Motion, block: str, near: np.ndarray, min_gap: float = 0.09) -> np.ndarray:
    """A point of the work surface near ``near``, clear of the other blocks."""
    v = m.view
    x0, x1, y0, y1 = v.variant.table
    others = [v.block_pos(b)[:2] for b in BLOCKS if b != block]
    best, best_d = None, np.inf
    for x in np.linspace(x0 + 0.03, x1 - 0.03, 12):
        for y in np.linspace(y0, y1, 4):
            q = np.array([x, y])
            if any(np.linalg.norm(q - o) < min_gap for o in others):
                continue
            d = float(np.linalg.norm(q - near[:2]))
            if d < best_d:
                best, best_d = q, d
    if best is None:
        best = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    return np.array([best[0], best[1], DESK.table_z + v.block_half_size(block)[2]])


def set_down(m: Motion) -> Actions:
    """Put a held block down on a free spot of the work surface (prelude of most plans)."""
    block = m.view.held_block()
    if block is None:
        if m.gripper < 0:
            p = m.view.tcp_pos()
            if p[1] < CABINET_FRONT_Y and p[2] < DESK.table_z + 0.05:
                # up a little first: fingers opening low beside a block (one just pushed)
                # would shove it
                yield from m.move(p + [0.0, 0.0, 0.04], max_steps=20, tol=0.01)
            yield from m.grip(close=False)
        return
    yield from m.lift_clear()
    spot = free_table_spot(m, block, m.view.tcp_pos())
    yield from release_at(m, spot + [0.0, 0.0, 0.004])


# --------------------------------------------------------------------------- block tasks
def lift(m: Motion, block: str, where: str) -> Actions:
    """lift_<block>_<table|slider|drawer>."""
    yield from m.lift_clear()
    if where == "slider":
        yield from clear_compartment(m)
        yield from pick_from_compartment(m, block)
    else:
        if where == "drawer" and m.view.joint(DRAWER) < DRAWER_FULL_OPEN:
            # a drawer left part-open (open_drawer's task ends at its mark) holds the block close
            # under the desk edge, and a hand reaching in pushes it shut: open it fully first
            yield from drawer(m, +1)
        if where == "drawer" and _across_y_near_edge(m, block):
            # the hand, taking it across its short side, would reach under the desk edge: drag
            # it toward the drawer's front first
            yield from rake_forward(m, block, to_y=DRAWER_CLEAR_Y, floor=DESK.drawer_floor_z)
            yield from m.lift_clear()
        # a block that fell in right behind the drawer front lies under the desk edge: reach
        # it with the hand leaning back toward the robot
        under_edge = where == "drawer" and m.view.block_pos(block)[1] > DRAWER_REACH_Y
        yield from pick(m, block, lift=0.1, lean=DRAWER_LEAN if under_edge else 0.0)


def _across_y_near_edge(m: Motion, block: str) -> bool:
    """Whether a block in the drawer can only be grasped across its short side, that side lies
    along y, and a hand closing along y over it would reach the desk edge."""
    v = m.view
    yaw, p = v.block_yaw(block), v.block_pos(block)
    only_short = 2 * v.block_half_size(block)[0] >= LONG_BLOCK
    return only_short and abs(np.cos(yaw)) > abs(np.sin(yaw)) and DRAWER_CLEAR_Y < p[1] <= DRAWER_REACH_Y


def compartment_hand(yaw: float, pos: np.ndarray) -> np.ndarray:
    """The hand for reaching into a compartment at ``pos``: closing along x (the only way it
    fits); where a top-down hand would be at the edge of its reach (the far compartments of B
    and C) it leans back toward the robot about that axis, which brings the wrist nearer the
    base with both fingertips at one height. A level hand sets a carried block down flat."""
    lean, _ = reach_lean(pos)
    return tilted_down(yaw, COMPARTMENT_TILT) if lean > COMPARTMENT_LEAN_FROM else top_down(yaw)


def _compartment_grasp_hand(m: Motion, yaw: float, tcp: np.ndarray) -> np.ndarray:
    """:func:`compartment_hand` for a grasp at ``tcp``, leaning toward +y as little as keeps
    the hand and the wrist, there and risen COMPARTMENT_RISE, off the back wall, the top plate
    and the LED above it (a level hand deep in a compartment strikes the top plate with its
    wrist)."""
    rot = compartment_hand(yaw, tcp)
    if rot[2, 2] > -0.99:
        return rot  # leaning already (far out)
    for lean in GRASP_LEANS:
        rot = tilted_down(yaw, lean) if lean else top_down(yaw)
        if all(_off_cabinet(m, rot, tcp + [0.0, 0.0, rise]) for rise in (0.0, COMPARTMENT_RISE)):
            return rot
    return tilted_down(yaw, COMPARTMENT_TILT)


def _low(z: np.ndarray) -> np.ndarray:
    """Which of the hand's corners at heights ``z`` are low enough to strike the cabinet's
    walls and top plate (the rest pass over them)."""
    return z < DESK.cabinet_top[1] + 0.01


def _off_cabinet(m: Motion, rot: np.ndarray, tcp: np.ndarray) -> bool:
    """Whether the hand and wrist at ``tcp`` turned ``rot`` keep in front of the compartment's
    back wall and top plate where low, and off the LED standing on the top plate."""
    pts = tcp + _hand_corners(rot)
    low = _low(pts[:, 2])
    if low.any() and pts[low, 1].max() >= COMPARTMENT_BACK_Y:
        return False
    lo, hi = m.view.geom_box("led")
    near = (pts[:, 0] > lo[0] - 0.01) & (pts[:, 0] < hi[0] + 0.01) & (pts[:, 2] < hi[2] + 0.01)
    return not (near & (pts[:, 1] > lo[1] - 0.005)).any()


def _hand_corners(rot: np.ndarray) -> np.ndarray:
    """World offsets from the TCP of the corners of the hand body and the wrist above it."""
    return np.vstack([_box_corners(box, rot) for box in (HAND.body, HAND.wrist)])


def _box_corners(box: tuple[np.ndarray, np.ndarray], rot: np.ndarray) -> np.ndarray:
    """World offsets from the TCP of the corners of a box given in the TCP frame (low, high)."""
    lo, hi = box
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) @ rot.T


def _hand_fit(m: Motion) -> tuple[float, float]:
    """The x range over which a hand closing along x fits the open compartment."""
    lo, hi = _open_span(m)
    return lo + HAND.half_length + HAND.fit_margin, hi - HAND.half_length - HAND.fit_margin


def _footprint_points(m: Motion, block: str, across: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """World x and y of a grid over the block's footprint, 41 points along its length and
    ``across`` across it."""
    v = m.view
    hx, hy, _ = v.block_half_size(block)
    yaw, c = v.block_yaw(block), v.block_pos(block)
    a, b = np.meshgrid(np.linspace(-hx, hx, 41), np.linspace(-hy, hy, across))
    return c[0] + a * np.cos(yaw) - b * np.sin(yaw), c[1] + a * np.sin(yaw) + b * np.cos(yaw)


def _footprint_x(m: Motion, block: str, y: float) -> tuple[float, float] | None:
    """The x range the block's footprint covers along the line at world ``y`` (None: misses it)."""
    px, py = _footprint_points(m, block)
    on = np.abs(py - y) < 0.0015
    return (float(px[on].min()), float(px[on].max())) if on.any() else None


def _compartment_grasp_x(m: Motion, block: str) -> float:
    """Where along x a hand closing along x grasps a compartment block: over it, or as near
    it as the hand fits the open compartment."""
    fit_lo, fit_hi = _hand_fit(m)
    x = m.view.block_pos(block)[0]
    return float(np.clip(x, fit_lo, fit_hi)) if fit_lo < fit_hi else (fit_lo + fit_hi) / 2


def _front_blocked(m: Motion, block: str, x: float) -> bool:
    """Whether a table block stands in the way of the open fingers of a hand closing along x at
    ``x`` as they go down in front of the compartments and in at grasp height (the hand's
    body passes above the table blocks)."""
    v = m.view
    for other in BLOCKS:
        o = v.block_pos(other)
        if other == block or not _on_table(o) or o[1] > DESK.shelf_front_y:
            continue
        r = _footprint_radius(m, other) + HAND.finger_radius
        if o[1] + r > COMPARTMENT_FRONT_Y and any(abs(o[0] - (x + side * HAND.finger_span)) < r for side in (-1, 1)):
            return True
    return False


def _straddled(m: Motion, block: str) -> bool:
    """Whether the open fingers of a hand closing along x that fits the open compartment
    straddle the block."""
    gap = abs(_compartment_grasp_x(m, block) - m.view.block_pos(block)[0])
    return gap < max(0.003, HAND.finger_gap - _half_extent(m, block, 0))


def _reach_in(m: Motion, x: float, y: float, rot: np.ndarray, exact: bool = False, reach: bool = True) -> Actions:
    """Move in over a compartment to (x, y) at SAFE_Z, slowly and on a leash: the arm is
    stretched out there (see REACH_IN_SPEED)."""
    yield from m.move([x, y, SAFE_Z], rot, speed=REACH_IN_SPEED, leash=REACH_IN_LEASH, max_steps=80, tol=0.01,
                      exact=exact, reach=reach)


def centre_in_compartment(m: Motion, block: str) -> Actions:
    """Slide a compartment block along x, pushed by the closed fingertips, until a hand
    closing along x fits around it: the hand spans 21 cm, a compartment 28 cm, so a block
    within 11 cm of a wall or of the door's edge leaves it no room. The pushing hand lies
    along y, its body over the block, leaning toward +y for a block deep in the compartment
    (its back end then clears the back wall); it pushes where the block's side leaves it
    room (a turned block's corner may come closer to the wall)."""
    v = m.view
    fit_lo, fit_hi = _hand_fit(m)
    p = v.block_pos(block)
    if _straddled(m, block):
        return
    sign = 1 if p[0] < fit_lo else -1
    wall = _open_span(m)[0 if sign > 0 else 1]
    ext_y = _half_extent(m, block, 1)
    ys = sorted(np.linspace(p[1] - 0.8 * ext_y, p[1] + 0.8 * ext_y, 9), key=lambda y: abs(y - p[1]))
    rooms = []  # (y, x of the block's side there, room from the wall), nearest its middle first
    for y in ys:
        span = _footprint_x(m, block, float(y))
        if span is not None:
            side = span[0] if sign > 0 else span[1]
            rooms.append((float(y), side, sign * (side - wall)))
    q, travel = v.joint(SLIDER), v.variant.slider_travel
    door_side = sign < 0 if q < travel / 2 else sign > 0  # the wall pushed from is the door's edge
    z = DESK.table_z + 0.022
    best = None  # the least lean (and its half turn) that keeps the hand and wrist off the back
    # wall, the cabinet top and the door's top edge, pushing nearest the block's middle
    for lean, yaw in product(HAND_LEANS, (0.0, np.pi)):
        rot = tilted_down(yaw, lean)
        off = _hand_corners(rot)
        low = _low(off[:, 2] + z)
        for y, side, room in rooms:
            in_front = y + off[:, 1] < DESK.shelf_front_y + 0.01
            if room > PUSH_ROOM and (y + off[low, 1]).max() < COMPARTMENT_BACK_Y \
                    and not (door_side and (low & in_front).any()):
                best = (y, side, rot)
                break
        if best is not None:
            break
    else:
        return  # no room for the fingertips beside it: grasp it where it is
    y, side, rot = best
    x = side - sign * (HAND.finger_half_width + 0.003)
    mid = (fit_lo + fit_hi) / 2
    goal = min(fit_lo + 0.01, mid) if sign > 0 else max(fit_hi - 0.01, mid)
    yield from m.grip(close=True)
    yield from m.move(m.jitter([x, COMPARTMENT_FRONT_Y, SAFE_Z]), rot, max_steps=100, tol=0.01, exact=True)
    yield from _reach_in(m, x, y, rot, exact=True)
    yield from m.move([x, y, z], rot, speed=m.config.fine_speed, max_steps=60, tol=0.006, exact=True)
    yield from m.push([x + goal - p[0], y, z], rot, max_steps=80, exact=True,
                      until=lambda: sign * (v.block_pos(block)[0] - goal) > -0.003)
    yield from m.move(v.tcp_pos() + [-sign * 0.01, 0.0, 0.0], rot, max_steps=10, tol=0.004, exact=True)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, SAFE_Z - z], rot, max_steps=60, tol=0.015, exact=True)


def _slanted_compartment_grasp(m: Motion, block: str) -> tuple[np.ndarray, np.ndarray, bool] | None:
    """For a compartment block that a hand closing along x cannot take (a long block lying
    across, too wide for the open fingers, or one left too near a wall or the door's edge): a
    grasp closing across the side nearest y, from a hand lying along y (3 cm wide across x)
    and leaning toward +y, which tilts the fingers' pinch so that the hand's far end rises
    clear of the back wall, as (rotation, TCP position). The hand may stand up to 1.5 cm
    toward the robot along the closing axis (the far finger then draws the block in as they
    close) and off the block's middle along x, away from a wall; and whether the motion is to
    lean it out for reach (False: steered as it is).
    None where nothing keeps the hand in the compartment with both fingertips within the
    block's height."""
    v = m.view
    if _width_along(m, block, np.array([1.0, 0.0])) <= GRASP_MAX_WIDTH and _straddled(m, block):
        return None
    p, half_z = v.block_pos(block), v.block_half_size(block)[2]
    lo, hi = _open_span(m)
    heading = v.block_yaw(block)
    # TCP yaws along a side of the block that leave the fingers closing across one they span,
    # the closing axis nearest y first
    sides = [heading + k * np.pi / 2 for k in range(-6, 7)] + [k * np.pi for k in range(-2, 3)]
    sides = [y for y in sides if _width_along(m, block, _closing(y)) <= GRASP_MAX_WIDTH]
    yaw_now = float(v.target_euler()[2])
    yaw = min(sides, key=lambda y: (_wrist_overrun(m, y) > 0, round(abs(_closing(y)[0]), 2), abs(y - yaw_now)))
    closing = np.append(_closing(yaw), 0.0)
    toward_robot = -closing if closing[1] > 0 else closing
    # where the closing fingers meet the block: they close along the tilted axis, so the
    # upper one comes down as they close, and meets the block's far face nearer the middle
    meet = _width_along(m, block, closing[:2]) / 2 + HAND.finger_span - HAND.finger_gap
    # far out the motion leans the hand on (lean_out): the pinch then tilts further; where the
    # arm reaches the pose without that lean, it is steered to it as it is
    hands = [(lean_out(tilted_down(yaw, lean), p), True) for lean in SLANTED_LEANS]
    if reach_lean(p)[0] > 0.0:
        hands += [(tilted_down(yaw, lean), False) for lean in SLANTED_LEANS]
    for (rot, reach), shift in product(hands, (0.0, 0.008, 0.015)):
        tips = np.array([rot @ [0.0, side * HAND.finger_span, 0.006] for side in (-1, 1)])  # open fingertips
        z = DESK.table_z + 0.003 - tips[:, 2].min()  # the lower fingertip just above the floor
        upper = max(float((rot @ [0.0, side * meet, 0.006])[2]) for side in (-1, 1))
        if z + upper > p[2] + half_z - 0.004:
            continue  # the upper fingertip would close over the block
        tcp = np.array([p[0], p[1], z]) + shift * toward_robot
        off = _hand_corners(rot)
        low = _low(off[:, 2] + z)
        # off the block's middle along x, toward the compartment's, as far as the walls ask
        # and the fingers (3.4 cm wide) still pinch it
        x_lo, x_hi = lo + 0.003 - off[low, 0].min(), hi - 0.003 - off[low, 0].max()
        x = float(np.clip(tcp[0], x_lo, x_hi))
        if x_lo <= x_hi and abs(x - tcp[0]) <= max(0.0, _half_extent(m, block, 0) - SLANT_PINCH_OVERLAP):
            tcp[0] = x
            if _off_cabinet(m, rot, tcp) and (reach or _within_reach(m, rot, tcp)) \
                    and not _open_finger_on(m, block, rot, tcp):
                return rot, tcp, reach
    return None


def _open_finger_on(m: Motion, block: str, rot: np.ndarray, tcp: np.ndarray) -> bool:
    """Whether an open finger of the hand at ``tcp`` turned ``rot`` would come down on the
    block's top: its tip below the top and over the block's footprint (a hand standing off
    the block along a level closing axis, e.g. clipped to a wall, lands a finger on it)."""
    v = m.view
    p, yaw = v.block_pos(block), v.block_yaw(block)
    hx, hy, hz = v.block_half_size(block)
    c, s = np.cos(yaw), np.sin(yaw)
    grid = np.linspace(-1.0, 1.0, 5)
    for side in (-1, 1):
        tip = tcp + rot @ [0.0, side * HAND.finger_span, 0.006]
        if tip[2] > p[2] + hz:
            continue
        # the finger's footprint: HAND.finger_half_thickness along the closing axis, HAND.finger_half_width across
        pts = np.array([tip + rot @ [a * HAND.finger_half_width, b * HAND.finger_half_thickness, 0.0]
                        for a in grid for b in grid])[:, :2] - p[:2]
        local = pts @ np.array([[c, -s], [s, c]])
        if ((np.abs(local[:, 0]) < hx) & (np.abs(local[:, 1]) < hy)).any():
            return True
    return False


def _within_reach(m: Motion, rot: np.ndarray, tcp: np.ndarray) -> bool:
    """Whether the arm brings the TCP to ``tcp`` turned ``rot``, and 3 cm above it, as they are."""
    for rise in (0.0, 0.03):
        dist, angle = m.view.pose_error(tcp + [0.0, 0.0, rise], rot)
        if dist > REACH_POS_TOL or angle > REACH_ROT_TOL:
            return False
    return True


def _deep_rake_pose(m: Motion, block: str, anywhere: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """For a compartment block that neither a hand closing along x (near a wall, or too wide)
    nor the slanted pinch (lying too deep) takes: a hand lying along y, its closed fingertips
    leaning toward +y down behind the block's back face (4 mm from it, or less where the back
    wall leaves less room), from which pulling toward -y drags the block forward, as
    (rotation, TCP position). The hand leans as little as keeps its back end off the back wall
    and the top plate, its front end off the floor and its sides off the walls; None where no
    lean fits, or where the fingertips find no room behind the block (they would come down
    on its top and tip it over as they pull, and it falls back).

    ``anywhere`` (a drag out of the compartment, :func:`drag_out_of_compartment`): the
    fingertips may come down behind any part of the back edge that leaves them room (a turned
    long block's front end, whose back corner touches the back wall), nearest its middle
    first, and reach DRAG_OUT_Z down past its top where they fit; the arm must reach the pose
    as it is. Else behind the whole back face, over the block's middle as near as the walls let."""
    v = m.view
    p = v.block_pos(block)
    whole, top = p[1] + _half_extent(m, block, 1), p[2] + v.block_half_size(block)[2]
    lo, hi = _open_span(m)
    span = _footprint_x(m, block, whole - 0.008)
    if span is None:
        return None
    half_x = _half_extent(m, block, 0)
    # where along x the fingertips may come down behind it, nearest its middle first
    along = sorted(np.linspace(p[0] - half_x + 0.008, p[0] + half_x - 0.008, 17), key=lambda x: abs(x - p[0]))
    zs = (top + DRAG_OUT_Z, top + DEEP_RAKE_Z) if anywhere else (top + DEEP_RAKE_Z,)
    for z, lean, yaw in product(zs, DEEP_RAKE_LEANS, (0.0, np.pi)):
        rot = tilted_down(yaw, lean)
        hand, tips = _hand_corners(rot), np.vstack([_box_corners(box, rot) for box in (HAND.closed_tips, HAND.closed_fingers)])
        below = z + tips[:, 2] < top - 0.004  # the fingertips' part that reaches down past its top
        sides = z + hand[:, 2] < DESK.cabinet_top[0] + 0.01  # below the side walls' top
        x_lo, x_hi = lo + 0.004 - hand[sides, 0].min(), hi - 0.004 - hand[sides, 0].max()
        if x_lo > x_hi:
            continue
        for x in along if anywhere else [np.clip(p[0], x_lo, x_hi)]:
            x = float(x)
            back = _back_edge(m, block, x) if anywhere else whole
            if not x_lo <= x <= x_hi or back is None:
                continue
            y = min(back + 0.004 - tips[below, 1].min(), DESK.compartment_back_wall_y - 0.004 - tips[:, 1].max())
            if y + tips[below, 1].min() < back:
                continue  # no room for the fingertips behind it: they would come down on its top
            if not anywhere and min(span[1], x + HAND.finger_half_width) - max(span[0], x - HAND.finger_half_width) < 0.006:
                continue  # the fingertips would miss the block's back
            tcp = np.array([x, y, z])
            if (z + hand[:, 2]).min() > DESK.table_z + 0.003 and _off_cabinet(m, rot, tcp) \
                    and _off_cabinet(m, rot, tcp + [0.0, 0.0, 0.04]) \
                    and (not anywhere or (_within_reach(m, rot, tcp)
                                          and _within_reach(m, rot, np.array([x, COMPARTMENT_FRONT_Y, SAFE_Z])))):
                return rot, tcp
    return None


def _back_edge(m: Motion, block: str, x: float, half_width: float = HAND.finger_half_width) -> float | None:
    """The largest y of the block's footprint within ``half_width`` of ``x`` along x (None: none there)."""
    px, py = _footprint_points(m, block, across=21)
    on = np.abs(px - x) < half_width
    return float(py[on].max()) if on.any() else None


def _down_behind(m: Motion, rot: np.ndarray, tcp: np.ndarray) -> Actions:
    """Bring the closed fingertips to ``tcp`` behind a compartment block (a pose of
    :func:`_deep_rake_pose`): in front of the compartment, in over it and down."""
    yield from m.grip(close=True)
    yield from m.move(m.jitter([tcp[0], COMPARTMENT_FRONT_Y, SAFE_Z]), rot, max_steps=100, tol=0.01, exact=True)
    yield from _reach_in(m, tcp[0], tcp[1], rot, exact=True)
    yield from m.move(tcp, rot, speed=m.config.fine_speed, max_steps=30, tol=0.004, exact=True, until=_stalled(m))


def drag_out_of_compartment(m: Motion, block: str, rot: np.ndarray, tcp: np.ndarray) -> Actions:
    """Pull a compartment block out onto the work surface from behind (see
    :func:`_deep_rake_pose`, ``anywhere``), until it lies at one of DRAG_OUT_YS, and let it settle."""
    v = m.view
    yield from _down_behind(m, rot, tcp)
    p = v.block_pos(block)
    # as far out as the arm reaches with the hand leaning so (far along x, it does not reach
    # as near the robot)
    for out in DRAG_OUT_YS:
        end = np.array([tcp[0], tcp[1] - p[1] + out - 0.04, tcp[2] - DEEP_RAKE_PRESS])
        if _within_reach(m, rot, end + [0.0, 0.0, DEEP_RAKE_PRESS]):
            break
    yield from m.push(end, rot, max_steps=120, exact=True, until=lambda: v.block_pos(block)[1] < out)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.06], rot, max_steps=30, tol=0.01, exact=True)
    yield from m.hold(6)


def rake_out_of_compartment(m: Motion, block: str) -> Generator[np.ndarray, None, bool]:
    """Pull a block lying deep in a compartment forward from behind (see :func:`_deep_rake_pose`),
    slanting away from the wall, until it lies at DEEP_RAKE_TO_Y, where the slanted pinch or
    a push clear of the wall fits, and let it settle; False (nothing done) where the
    fingertips find no room behind it."""
    v = m.view
    pose = _deep_rake_pose(m, block)
    if pose is None:
        return False
    rot, tcp = pose
    yield from _down_behind(m, rot, tcp)
    p = v.block_pos(block)
    to_y = tcp[1] - p[1] + DEEP_RAKE_TO_Y - 0.02  # the TCP's, a little past where the block should stop
    lo, hi = _open_span(m)
    dx = np.sign((lo + hi) / 2 - p[0]) * np.tan(DEEP_RAKE_SLANT) * (tcp[1] - to_y)  # toward the compartment's middle
    yield from m.push([tcp[0] + dx, to_y, tcp[2] - DEEP_RAKE_PRESS], rot, max_steps=80, exact=True,
                      until=lambda: v.block_pos(block)[1] < DEEP_RAKE_TO_Y)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.06], rot, max_steps=30, tol=0.01, exact=True)
    yield from m.hold(8)
    return True


def _drag_out_and_pick(m: Motion, block: str) -> Generator[np.ndarray, None, bool]:
    """Drag a compartment block out onto the work surface (a second pull where the first
    left it short but moved it) and take it there; False where no pull fits, or it is still
    in the compartment."""
    v = m.view
    for _ in range(2):
        pose = _deep_rake_pose(m, block, anywhere=True)
        if pose is None:
            return False
        y0 = v.block_pos(block)[1]
        yield from drag_out_of_compartment(m, block, *pose)
        if v.block_pos(block)[1] < DESK.shelf_front_y:
            # out in front of the cabinet: a leaning grasp there is quicker than a rake
            yield from pick(m, block, lift=0.1, rake=False)
            return True
        if y0 - v.block_pos(block)[1] < 0.01:
            return False
    return False


def pick_from_compartment(m: Motion, block: str) -> Actions:
    """Grasp a block in a slider compartment with the fingers straddling it along x (the hand
    fits the compartment only that way), first pushed along x if it lies too near a wall:
    down in front of it and in at grasp height, or, with a table block in front, down into
    the compartment from above; close, rise COMPARTMENT_RISE and back out. A block
    that neither this nor the slanted pinch takes is, if it is the long one, dragged out onto
    the work surface and taken there (one too wide across x for a hand closing along x and
    lying deep, before any push along x); a smaller one lying deep is raked forward first,
    before any push where the push would be long (see RAKE_BEFORE_PUSH)."""
    v = m.view
    yaw_now = float(v.target_euler()[2])
    yaw = min((np.pi / 2, -np.pi / 2, 3 * np.pi / 2), key=lambda y: abs(y - yaw_now) + 10.0 * (_wrist_overrun(m, y) > 0))
    # a block too wide across x for a hand closing along x gains nothing from being pushed
    # along x (which may shove it deeper in) where the slanted pinch takes it as it lies
    wide = _width_along(m, block, np.array([1.0, 0.0])) > GRASP_MAX_WIDTH
    slanted = _slanted_compartment_grasp(m, block) if wide else None
    if wide and slanted is None and not _straddled(m, block) and v.block_pos(block)[1] > DEEP_RAKE_FROM_Y:
        # neither grasp fits and it lies deep: drag it out onto the work surface first
        if (yield from _drag_out_and_pick(m, block)):
            return
    long = 2 * v.block_half_size(block)[0] > LONG_BLOCK
    p = v.block_pos(block)
    if slanted is None and not long and p[1] > DEEP_RAKE_FROM_Y \
            and abs(_compartment_grasp_x(m, block) - p[0]) > RAKE_BEFORE_PUSH:
        # a smaller block deep in and far from where the hand fits: forward to the slanted
        # pinch, which the front of the compartment leaves room for
        if (yield from rake_out_of_compartment(m, block)):
            slanted = _slanted_compartment_grasp(m, block)
    if slanted is None:
        yield from centre_in_compartment(m, block)
        slanted = _slanted_compartment_grasp(m, block)
    if slanted is None and not _straddled(m, block) and long:
        # a long block that neither grasp takes where it lies: out onto the work surface
        if (yield from _drag_out_and_pick(m, block)):
            return
    if slanted is None and not _straddled(m, block) and v.block_pos(block)[1] > DEEP_RAKE_FROM_Y:
        # neither grasp fits and it lies deep: rake it forward first
        if (yield from rake_out_of_compartment(m, block)):
            yield from centre_in_compartment(m, block)
            slanted = _slanted_compartment_grasp(m, block)
    if slanted is not None:  # a long block lying across the compartment
        rot, tcp, reach = slanted
        yield from m.grip(close=False)
        yield from m.move(m.jitter([tcp[0], COMPARTMENT_FRONT_Y, SAFE_Z]), rot, max_steps=100, tol=0.01, exact=True,
                          reach=reach)
        yield from _reach_in(m, tcp[0], tcp[1], rot, exact=True, reach=reach)
        yield from m.move(tcp + [0.0, 0.0, 0.03], rot, max_steps=60, tol=0.006, exact=True, reach=reach)
        yield from m.move(tcp, rot, speed=0.5 * m.config.fine_speed, max_steps=40, tol=0.003, exact=True, reach=reach)
        yield from m.grip(close=True)
        yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.04], rot, speed=m.config.fine_speed, max_steps=40, tol=0.008,
                          exact=True, reach=reach)
        return
    p = v.block_pos(block)
    z = p[2] + 0.004
    x = _compartment_grasp_x(m, block)
    rot = _compartment_grasp_hand(m, yaw, np.array([x, p[1], z]))
    yield from m.grip(close=False)
    yield from m.move(m.jitter([x, COMPARTMENT_FRONT_Y, SAFE_Z]), rot, max_steps=100, tol=0.01)
    if _front_blocked(m, block, x):  # a table block in front: down into the compartment from above
        yield from _reach_in(m, x, p[1], rot)
        p = v.block_pos(block)
        yield from m.move([x, p[1], z + 0.03], rot, max_steps=60, tol=0.008)
    else:  # down in front of it and in at grasp height, the open fingers passing beside it
        yield from m.move([x, COMPARTMENT_FRONT_Y, z], rot, max_steps=60, tol=0.008)
    # the fingers clear a turned block by a few millimetres only: settle over its x first
    yield from m.move([x, v.tcp_pos()[1], z], rot, speed=m.config.fine_speed, max_steps=20, tol=0.002)
    p = v.block_pos(block)
    # slowly past a block that fits between the fingers, so that the hand does not drift
    # into it; a wider one is squared up by the fingers' push
    fits = _half_extent(m, block, 0) < HAND.finger_gap
    yield from m.move([x, p[1], z], rot, speed=m.config.fine_speed * (0.5 if fits else 1.0), max_steps=80)
    yield from m.grip(close=True)
    p = v.tcp_pos()
    yield from m.move(p + [0.0, 0.0, COMPARTMENT_RISE], rot, speed=m.config.fine_speed, max_steps=60, tol=0.008)
    p = v.tcp_pos()
    yield from m.move([p[0], COMPARTMENT_FRONT_Y, p[2]], rot, max_steps=60, tol=0.01)


def rotate(m: Motion, block: str, sign: int) -> Actions:
    """rotate_<block>_<left|right>: grasp, lift a little, turn about z by ~100 deg, carry it
    back toward where it lay if a rake drew it off, put down."""
    turn = sign * np.deg2rad(100)
    yield from m.lift_clear()
    # turn 6 cm up: the hand, long along its closing axis, sweeps toward the door handle
    v = m.view
    leaned = yield from pick(m, block, lift=ROTATE_LIFT, turns=(0.0, turn), upright=True)
    low = v.tcp_pos()[2] - ROTATE_LIFT
    if leaned:  # taken leaning in front of the cabinet: out from it (ROTATE_AWAY from where
        # the block began, as the task fails a block moved 0.1 m), and up over the door's
        # handle (the turning hand's end sweeps 3 cm in front of it)
        away = max(0.0, v.block_pos(block)[1] - (m.start_blocks[block][1] - ROTATE_AWAY))
        yield from m.move(v.tcp_pos() + [0.0, -away, ROTATE_HANDLE_RISE], None, speed=m.config.fine_speed,
                          max_steps=40, tol=0.01)
    yaw = float(v.target_euler()[2]) + turn
    rot = top_down(yaw)
    yield from m.move(v.tcp_pos(), rot, speed=m.config.speed, max_steps=80, rot_tol=0.08, exact=True)
    yield from _carry_back_toward_start(m, block, rot)
    p = v.tcp_pos()
    # let go a few millimetres above the table: the task ends as the block lands, and a block
    # the fingers no longer touch can be the start of any next task (push_into_drawer needs it)
    yield from m.move([p[0], p[1], low + 0.006], rot, speed=m.config.fine_speed, max_steps=40, exact=True)
    yield from m.grip(close=False)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.08], rot, max_steps=30, tol=0.015)


def _carry_back_toward_start(m: Motion, block: str, rot: np.ndarray) -> Actions:
    """Carry a turned, held block back toward where the task found it, to ROTATE_AWAY from
    there, so far as it stays in front of the cabinet: a rake (far enough out for the hand
    to clear the door) may have drawn it off further than the task allows."""
    v = m.view
    b = v.block_pos(block)
    off = b[:2] - m.start_blocks[block][:2]
    dist = float(np.linalg.norm(off))
    if dist <= ROTATE_AWAY:
        return
    back = -off / dist * (dist - ROTATE_AWAY)
    # turned, the block may now reach further along y than it did
    back[1] = max(0.0, min(back[1], CABINET_FRONT_Y - 0.008 - _half_extent(m, block, 1) - b[1]))
    yield from m.move(v.tcp_pos() + [back[0], back[1], 0.0], rot, speed=m.config.fine_speed, max_steps=40, tol=0.005,
                      exact=True)


def push(m: Motion, block: str, sign: int) -> Actions:
    """push_<block>_<left|right>: closed fingers behind the block slide it along x past the
    task's 0.1 m. The last centimetres are a flick: a steady push that brakes hard once the
    block's slide will carry it over the mark alone, so that the task ends with the fingers
    off the block (a next task may need a block that only the table touches). A flick that
    would cross in the fingers anyway is cut short and retried with a run-up; a block that
    the flicks cannot get over (held up, or the tries spent) is pushed on through."""
    v = m.view
    yield from m.lift_clear()
    yield from m.grip(close=True)
    p = v.block_pos(block)
    back = p[0] - sign * (_half_extent(m, block, 0) + 0.03)
    # close in front of the cabinet the fingers lean toward +y, the hand clear of the door's handle
    span = sorted((back, back + sign * 0.16))
    k = _button_slope(m, block, sign)  # the push line's dy per unit of x travel (past the button)
    # the lean for the push line's end nearest the cabinet (a slanted one runs toward it)
    lean = _cabinet_lean(m, 1.5, max(p[1], p[1] + k * 0.16), span[0] - HAND.half_length, span[1] + HAND.half_length)
    lean = HAND_LEANS[-1] if lean is None else lean
    rot = tilted_down(1.5, lean) if lean else top_down(1.5)
    z = DESK.table_z + 0.015
    ahead = np.array([sign, k]) / np.hypot(1.0, k)
    yield from m.move(m.jitter([back, p[1], SAFE_Z - 0.05]), rot, max_steps=100, tol=0.01)
    yield from m.move([back, p[1], z], rot, speed=m.config.fine_speed, max_steps=50)
    start_x = m.start_blocks[block][0]  # the task's push travel counts from its start

    def moved() -> float:
        return sign * float(v.block_pos(block)[0] - start_x)

    yield from m.push([back + sign * 0.16, p[1] + k * 0.16, z], rot, max_steps=80, until=lambda: moved() > FLICK_FROM)
    # room to the desk's side edge that the block's middle may travel and stay on it: with
    # little to spare past the mark a flick slides it off, so it is pushed on steadily (with
    # none, it goes over the edge either way and the flick at least carries it past the mark)
    room = DESK.table_half_x - EDGE_KEEP - sign * start_x
    steady = PUSH_MIN_DX < room < PUSH_MIN_DX + FLICK_EDGE_ROOM
    for attempt in range(0 if steady else FLICK_TRIES):
        if moved() > PUSH_MIN_DX or moved() < FLICK_FROM - 0.01:  # done, or lost (planned afresh)
            break
        if v.snapshot().contacts[block] - {"robot", "table"}:
            break  # pressed against something (it ends touching it anyway): push on through
        x, y = v.block_pos(block)[:2]
        if attempt:  # a run-up from behind the block, which lies a little short of the mark
            run_up = _half_extent(m, block, 0) + FLICK_RUN_UP
            behind = [x - sign * run_up, y - k * run_up]
            yield from m.move(v.tcp_pos() + [-sign * 0.01, 0.0, 0.05], rot, max_steps=30, tol=0.01)
            yield from m.move([*behind, z + 0.05], rot, max_steps=40, tol=0.005)
            yield from m.move([*behind, z], rot, speed=m.config.fine_speed, max_steps=40, tol=0.003)
        before = moved()
        # along the push line through the block, anchored (and the hand's reach lean taken) at its start
        anchor = [start_x, y + k * sign * (start_x - x), z]
        yield from m.lead_push(anchor, ahead, FLICK_LEAD, rot, max_steps=30, until=_flick_braking(moved))
        yield from m.brake(ahead)
        yield from m.hold(6)
        if moved() - before < min(FLICK_HELD_UP, (PUSH_MIN_DX - before) / 2):
            break  # held up (against something): push on steadily instead
    if FLICK_FROM - 0.01 < moved() < PUSH_MIN_DX:
        y = v.block_pos(block)[1]
        # past the mark and short of the desk's edge (where there is no room, just past it)
        past = float(np.clip((room - PUSH_MIN_DX) / 2, 0.001, 0.015))
        yield from m.push([v.tcp_pos()[0] + sign * 0.1, y + k * 0.1, z], rot, max_steps=80,
                          speed=m.config.fine_speed * (0.5 if steady else 1.0),
                          until=lambda: moved() > PUSH_MIN_DX + past)
        if steady:  # stop the hand at once: the target it was chasing lies ahead
            yield from m.brake(ahead)
            yield from m.hold(4)
    yield from m.move(v.tcp_pos() + [-sign * 0.02, 0.0, 0.1], rot, max_steps=30, tol=0.015)


def _button_slope(m: Motion, block: str, sign: int) -> float:
    """The dy per unit of x travel of a push line that takes a block pushed along x past the
    button's cap instead of into it (it would stop there, or press it): toward the cabinet
    side of the cap unless the block lies on the far side and the work surface leaves room
    there; 0 where the cap is out of the way."""
    v = m.view
    p, b = v.block_pos(block), v.geom_pos("button_cap")
    hx, hy = _half_extent(m, block, 0), _half_extent(m, block, 1)
    clear = DESK.button_radius + hy + 0.008
    ahead = sign * (b[0] - p[0]) - hx - DESK.button_radius  # x travel before it meets the cap
    left = PUSH_MIN_DX - sign * (p[0] - m.start_blocks[block][0])  # to the task's mark (a retry has gone some way)
    if not 0.0 < ahead < left - PUSH_SHORT or abs(p[1] - b[1]) >= clear:
        return 0.0  # the cap is behind it, (nearly) beyond the task's mark, or to one side
    below = b[1] - clear
    goal = below if p[1] < b[1] and below > DESK.table_front_y + hy + 0.01 else b[1] + clear
    return float(np.clip((goal - p[1]) / max(PUSH_SLOPE_RUN, ahead), -PUSH_SLOPE_MAX, PUSH_SLOPE_MAX))


def _flick_braking(moved: Callable[[], float]) -> Callable[[], bool]:
    """When a flick brakes, from the block's push travel ``moved()`` read once a step: when,
    let go now, it would slide over the mark alone, or when a step more would take it over in
    the fingers (it then stops short, for another try)."""
    last = moved()

    def brake() -> bool:
        nonlocal last
        d = moved()
        step, last = d - last, d
        if step <= FLICK_MIN_STEP:  # not yet moving along with the fingers
            return False
        slide = FLICK_SLIDE * (step * CONTROL_HZ) ** 2
        return d + slide > PUSH_MIN_DX + 0.001 or d + step + FLICK_PAD > PUSH_MIN_DX

    return brake


def pick_up_dropped(m: Motion) -> Actions:
    """Pick the block held when the expert started up again if it now lies on the work surface alone."""
    v = m.view
    block = m.start_held
    if block is None or v.held_block() is not None:
        return
    if v.snapshot().contacts[block] == {"table"}:
        yield from pick(m, block, lift=0.1)


def place(m: Motion, where: str) -> Actions:
    """place_in_<slider|drawer>: carry the held block into the uncovered compartment or drawer."""
    v = m.view
    block = v.held_block()
    if block is None:
        return
    half_z = v.block_half_size(block)[2]
    if where == "slider":
        yield from m.lift_clear()
        if _open_span(m)[1] - _open_span(m)[0] < HAND.fit:
            # the door is in the way: nudge it home by its handle with the full hand; failing
            # that, put the block down, push the door and take the block again
            yield from nudge_door_holding(m)
        if _open_span(m)[1] - _open_span(m)[0] < HAND.fit:
            yield from set_down(m)
            yield from clear_compartment(m)
            yield from pick(m, block, lift=0.1)
        left_open = v.joint(SLIDER) < v.variant.slider_travel / 2  # door on the right
        side = "slider_left" if left_open else "slider_right"
        yield from m.home()  # a known arm posture: the compartments are at the edge of its reach
        if v.held_block() != block:
            return  # it slipped out on the way (a retry picks it up again)
        lo, hi = _open_span(m)
        x = float(np.clip(v.variant.slider_slots[side][0], lo + HAND.fit / 2, hi - HAND.fit / 2))
        y = 0.075
        rot = compartment_hand(np.pi / 2, np.array([x, y, DESK.table_z]))
        occupant = _compartment_occupant(m, block, x)
        if occupant is not None:  # set it down in front of the block already there, wholly on
            # the compartment's floor, shoving that block back where the room in front is short
            o = v.block_pos(occupant)
            y = max(DESK.shelf_front_y + _half_extent(m, block, 1) + 0.004,
                    o[1] - _half_extent(m, occupant, 1) - 0.008 - v.block_half_size(block)[0])
        yield from m.lift_clear()
        # line up in front of the compartment first: on the way the held block would drag the
        # door by its handle, which stands out to y = -0.04
        # high, so as to pass over the blocks on the table, then down just in front of it
        yield from m.move([x, PLACE_FRONT_Y, PLACE_CARRY_Z], rot, max_steps=100, tol=0.015)
        if v.held_block() != block:
            return
        yield from m.move([x, PLACE_DESCENT_Y, PLACE_CARRY_Z], rot, max_steps=40, tol=0.01)
        yield from m.move([x, PLACE_DESCENT_Y, DESK.table_z + half_z + 0.03], rot, max_steps=60, tol=0.01)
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
        rot = top_down(np.pi / 2) if DESK.table_front_y - front < DRAWER_NARROW else None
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


def stack(m: Motion) -> Actions:
    """stack_block: set the held block on another block lying on the work surface (close in
    front of the cabinet with the hand leaning off the door, as a grasp there)."""
    v = m.view
    block = v.held_block()
    if block is None:
        return
    snap = v.snapshot()
    bases = [b for b in BLOCKS if b != block and snap.contacts[b] & {"table"} and not snap.contacts[b] & set(BLOCKS)]
    if not bases:
        return
    base = min(bases, key=lambda b: np.linalg.norm(v.block_pos(b)[:2] - v.tcp_pos()[:2]))
    yield from m.lift_clear()
    p = v.block_pos(base)
    top = p[2] + v.block_half_size(base)[2] + v.block_half_size(block)[2]
    yaw = grasp_yaws(m, base)
    rot = top_down(yaw)
    # centre the held block, not the hand, over the base: a block taken off-centre (in a
    # compartment) would otherwise overhang and topple off
    off = v.tcp_pos()[:2] - v.block_pos(block)[:2]
    if not hand_clear(m, base, yaw):
        # close in front of the cabinet a top-down hand strikes the door or its handle: one
        # closing along x, leaning toward +y as far as keeps it off them (as a grasp there)
        yaw = _along_x_yaw(m)
        lean = _cabinet_lean(m, yaw, p[1], p[0] - HAND.half_length, p[0] + HAND.half_length)
        rot = tilted_down(yaw, HAND_LEANS[-1] if lean is None else lean)
        off[1] -= STACK_LEAN_SHIFT
    yield from release_at(m, np.array([p[0] + off[0], p[1] + off[1], top + 0.006]), rot)


def unstack(m: Motion) -> Actions:
    """unstack_block: lift the top block off its stack and set it on the work surface."""
    v = m.view
    snap = v.snapshot()
    tops = [b for b in BLOCKS if snap.contacts[b] and snap.contacts[b] <= set(BLOCKS)]
    if not tops:
        return
    top = max(tops, key=lambda b: v.block_pos(b)[2])
    yield from m.lift_clear()
    yield from pick(m, top, lift=0.06)
    spot = free_table_spot(m, top, v.tcp_pos())
    yield from release_at(m, spot + [0.0, 0.0, 0.004])


def push_into_drawer(m: Motion) -> Actions:
    """push_into_drawer: sweep the table block toward -y off the desk edge into the open drawer."""
    v = m.view
    snap = v.snapshot()
    cands = [b for b in BLOCKS if snap.contacts[b] == frozenset({"table"})]
    if not cands:
        return
    block = cands[0]
    yield from m.lift_clear()
    yield from m.grip(close=True)
    rot = top_down(np.pi / 2)  # closing along x: both fingertips side by side behind the block
    lo, hi = v.variant.drawer_x - 0.15, v.variant.drawer_x + 0.15
    p = v.block_pos(block)
    goal = float(np.clip(p[0], lo + 0.03, hi - 0.03))  # over the drawer
    sign = 1 if goal > p[0] else -1
    back = p[0] - sign * (_half_extent(m, block, 0) + 0.03)
    on_button = np.linalg.norm(v.geom_pos("button_cap")[:2] - [back, p[1]]) < DESK.button_radius + HAND.finger_radius + 0.01
    handle_bound = not _rake_room(m, block) and _cabinet_grasp(m, block, (0.0,)) is not None
    if (goal != p[0] and (on_button or abs(goal - p[0]) > SLIDE_MAX)) or handle_bound:
        # the fingers would come down on the button beside it, a long push would let it stray
        # off the desk, or the door's handle leaves no room to reach behind it: carry it over
        # the drawer, out from the cabinet
        yield from pick(m, block, lift=0.04)
        out = min(p[1], CABINET_NEAR_Y - 0.01)
        yield from m.move([v.tcp_pos()[0], out, v.tcp_pos()[2] + 0.02], None, speed=m.config.fine_speed, max_steps=40,
                          tol=0.01)  # straight out from the cabinet first
        yield from release_at(m, np.array([goal, out, p[2] + 0.004]), retreat=0.1)
        yield from m.grip(close=True)
    elif goal != p[0]:  # slide it sideways over the drawer
        yield from m.move([back, p[1], SAFE_Z - 0.05], top_down(1.5), max_steps=100, tol=0.01)
        yield from m.move([back, p[1], DESK.table_z + 0.015], top_down(1.5), speed=m.config.fine_speed, max_steps=50)
        yield from m.push([goal - sign * (_half_extent(m, block, 0) + 0.01), p[1], DESK.table_z + 0.015], top_down(1.5),
                          max_steps=80)
        yield from m.move(v.tcp_pos() + [-sign * 0.02, 0.0, 0.12], max_steps=30, tol=0.015)
    p = v.block_pos(block)
    behind = p[1] + _half_extent(m, block, 1) + 0.03
    if behind + HAND.half_width > CABINET_FRONT_Y - 0.04:
        # a hand held straight behind a block at the back of the desk would strike the door
        # and its handle: rake it with the fingertips leaning in behind it instead
        yield from rake_forward(m, block, to_y=DESK.table_front_y - 0.03)
        return
    yield from m.move([p[0], behind, SAFE_Z - 0.05], rot, max_steps=100, tol=0.01)
    yield from m.move([p[0], behind, DESK.table_z + 0.015], rot, speed=m.config.fine_speed, max_steps=50)
    yield from m.push([p[0], DESK.table_front_y - 0.05, DESK.table_z + 0.015], rot, max_steps=80,
                      until=lambda: v.block_pos(block)[1] < DESK.table_front_y - 0.03)
    yield from m.move(v.tcp_pos() + [0.0, 0.03, 0.12], rot, max_steps=30, tol=0.015)


# --------------------------------------------------------------------------- articulations
def _open_span(m: Motion) -> tuple[float, float]:
    """The x range of the uncovered compartment that the door leaves open (walls included)."""
    v = m.view
    q, x0, t = v.joint(SLIDER), v.variant.slider_x, v.variant.slider_travel
    if q < t / 2:  # door on the right, left compartment [x0 - t, x0] open up to the door's left edge x0 - q
        return x0 - t, x0 - q
    return x0 + (t - q), x0 + t  # door on the left: right compartment open from its right edge


def clear_compartment(m: Motion) -> Actions:
    """Push a door left part-way (as a just-finished move_slider leaves it) to its end, so
    that the compartment it is moving away from is fully open."""
    v = m.view
    q, travel = v.joint(SLIDER), v.variant.slider_travel
    if q < travel / 2 and q > DOOR_SLACK:
        yield from slide_door(m, -1)
    elif q >= travel / 2 and q < travel - DOOR_SLACK:
        yield from slide_door(m, +1)


def _push_door_home(m: Motion, sign: int, pos: np.ndarray, rot: np.ndarray | None) -> Actions:
    """Push the hand from ``pos`` along x by what is left of the door's travel toward its end
    (``sign`` +1: q up, the door toward -x) until it gets there, then hold it still a moment
    so that it comes to rest."""
    v = m.view
    goal_q = v.variant.slider_travel if sign > 0 else 0.0
    left = abs(goal_q - v.joint(SLIDER))
    yield from m.push([pos[0] - sign * (left + 0.01), pos[1], pos[2]], rot, max_steps=90,
                      until=lambda: abs(v.joint(SLIDER) - goal_q) < DOOR_SLACK / 2)
    yield from m.hold(DOOR_SETTLE)


def nudge_door_holding(m: Motion) -> Actions:
    """With a block held, push a part-way door to its end by the side of its handle with the
    block or a finger, whichever stands out further, the hand's body above the door."""
    v = m.view
    block = v.held_block()
    q, travel = v.joint(SLIDER), v.variant.slider_travel
    sign = 1 if q >= travel / 2 else -1  # +1: the door goes on toward -x
    closing = np.abs(_closing(float(v.target_euler()[2])))  # |closing axis| along x and y
    finger = v.gripper_width() / 2 + 0.01  # the outer face of a finger from the middle
    reach = [max(_half_extent(m, block, a), finger * closing[a] + HAND.finger_half_width * closing[1 - a]) for a in (0, 1)]
    h = v.geom_pos("slider_handle")
    x = h[0] + sign * (DESK.door_handle_half_width + reach[0] + 0.004)  # beside the handle, on the side it is pushed from
    y = min(h[1], CABINET_FRONT_Y - 0.006 - reach[1])  # the hand's front clear of the door's face
    yield from m.move([v.tcp_pos()[0], v.tcp_pos()[1], HOLDING_CLEAR_Z], None, max_steps=40, tol=0.015)
    yield from m.move(m.jitter([x + sign * 0.02, y, HOLDING_CLEAR_Z]), None, max_steps=100, tol=0.01)
    yield from m.move([x, y, HANDLE_NUDGE_Z], None, speed=m.config.fine_speed, max_steps=50, tol=0.006)
    yield from _push_door_home(m, sign, np.array([x, y, HANDLE_NUDGE_Z]), None)
    p = v.tcp_pos()
    yield from m.move([p[0] + sign * 0.02, p[1] - 0.03, HOLDING_CLEAR_Z], None, max_steps=40, tol=0.015)


def slide_door(m: Motion, sign: int) -> Actions:
    """move_slider_<left|right>: grip the door handle and slide it to its end (+q moves the door -x)."""
    v = m.view
    yield from m.lift_clear()
    yield from m.grip(close=False)
    h = v.geom_pos("slider_handle")
    rot = top_down(np.pi / 2)
    grip_z = h[2] - 0.01
    grip_y = h[1] - HANDLE_GRIP_OFFSET  # the hand's back then clears the top of the door
    # over the handle above the door's top first: the open fingers, swept low along the
    # door, would knock the handle
    yield from m.move(m.jitter([h[0], grip_y, max(grip_z + 0.08, DOOR_CLEAR_Z)]), rot, max_steps=100, tol=0.01)
    yield from m.move([h[0], grip_y, grip_z], rot, speed=m.config.fine_speed, max_steps=40)
    yield from m.grip(close=True)
    yield from _push_door_home(m, sign, v.tcp_pos(), rot)
    yield from m.grip(close=False)
    p = v.tcp_pos()
    yield from m.move([p[0], p[1] - 0.05, p[2] + 0.05], rot, max_steps=40, tol=0.015)


def drawer(m: Motion, sign: int) -> Actions:
    """open_drawer / close_drawer: grip the handle from the front and pull or push."""
    v = m.view
    yield from m.lift_clear()
    yield from m.grip(close=False)
    rot = facing_forward(DRAWER_GRIP_DOWN)
    h = v.geom_pos("drawer_handle")
    # turn the hand from top-down to level only from the initial arm posture
    yield from m.home()
    yield from m.move(m.jitter([h[0], -0.32, 0.52]), top_down(np.pi / 2), max_steps=100, tol=0.02, exact=True)
    yield from m.move(m.jitter([h[0], h[1] - 0.12, h[2] + 0.08]), rot, max_steps=120, tol=0.015, exact=True)
    yield from m.move([h[0], h[1] - 0.06, h[2]], rot, max_steps=60, tol=0.01, exact=True)
    h = v.geom_pos("drawer_handle")
    yield from m.move([h[0], h[1] + 0.004, h[2]], rot, speed=m.config.fine_speed, max_steps=40, exact=True)
    yield from m.grip(close=True)
    start = v.joint(DRAWER)
    goal_q = 0.22 if sign > 0 else 0.0
    p = v.tcp_pos()
    yield from m.push([p[0], p[1] - (goal_q - start) - sign * 0.01, p[2]], rot, max_steps=90, exact=True,
                      until=lambda: sign * (v.joint(DRAWER) - start) > min(0.18, abs(goal_q - start) - 0.01))
    yield from m.grip(close=False)
    p = v.tcp_pos()
    yield from m.move([p[0], p[1] - 0.06, p[2]], rot, max_steps=40, tol=0.015, exact=True)
    yield from m.move([p[0], p[1] - 0.08, SAFE_Z], top_down(1.5), max_steps=80, tol=0.02)


def press_button(m: Motion) -> Actions:
    """turn_on_led / turn_off_led: press the button until the LED toggles."""
    v = m.view
    start = v.led()
    yield from m.lift_clear()
    yield from m.grip(close=True)
    c = v.geom_pos("button_cap")
    rot = top_down(np.pi / 2)
    for _ in range(3):
        yield from m.move(m.jitter([c[0], c[1], c[2] + 0.07]), rot, max_steps=100, tol=0.01)
        yield from m.push([c[0], c[1], c[2] - 0.005], rot, max_steps=40, until=lambda: v.led() != start)
        yield from m.move([c[0], c[1], c[2] + 0.07], rot, max_steps=40, tol=0.015)
        if v.led() != start:
            return


def flip_switch(m: Motion, on: bool) -> Actions:
    """turn_on_lightbulb / turn_off_lightbulb: push the lever up (from the front) or down (from above)."""
    v = m.view
    yield from m.lift_clear()
    yield from m.grip(close=True)
    rot = top_down(np.pi / 2)
    lever = v.geom_pos("switch_lever")
    done = (lambda: v.lightbulb() == 1) if on else (lambda: v.lightbulb() == 0)
    for _ in range(2):
        lever = v.geom_pos("switch_lever")
        if on:  # fingertips against the lever's front face, low, then up and back along its rail;
            # leaning toward +y keeps the hand in front of the cabinet walls beside the switch
            rot = tilted_down(np.pi / 2, SWITCH_ON_TILT)
            start = lever + [0.0, -0.032 - 0.015, -0.008]
            yield from m.move(m.jitter([start[0], start[1] - 0.03, start[2] + 0.1]), rot, max_steps=100, tol=0.01)
            yield from m.move([start[0], start[1], start[2]], rot, speed=m.config.fine_speed, max_steps=50)
            yield from m.push(start + SWITCH_AXIS * 0.12 + [0, 0.015, 0], rot, max_steps=70, until=done)
        else:  # fingertips leaning in under the cabinet top onto the lever's top, then down its rail
            rot = tilted_down(np.pi / 2, SWITCH_OFF_TILT)
            start = lever + [0.0, -0.012, 0.016 + 0.012]
            yield from m.move(m.jitter(start + [0.0, -0.07, 0.07]), rot, max_steps=100, tol=0.01)
            yield from m.move(start, rot, speed=m.config.fine_speed, max_steps=40)
            yield from m.push(start - SWITCH_AXIS * 0.12, rot, max_steps=70, until=done)
        p = v.tcp_pos()
        yield from m.move([p[0], p[1] - 0.06, p[2] + 0.06], rot, max_steps=40, tol=0.015)
        if done():
            return
