"""Grasp geometry that the plans share: the yaw a top-down hand closes at, whether the hand, the
wrist and the open fingers keep off the cabinet, the door's handle, the drawer's walls and the
other blocks, and a block's footprint. Reads the scene through the view; emits no actions.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

from nvs_envs.experts.motion import Motion, reach_lean, tilted_down
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.state import SLIDER


@dataclass(frozen=True)
class GraspParams:
    """Where a hand counts as striking the cabinet, and the yaws and leans a grasp may take."""

    yaw_margin: float = 0.25  # rad kept from the wrist joint's limits
    cabinet_front_y: float = 0.0  # the door's front face and the cabinet walls start here
    handle_front_y: float = -0.045  # a hand low over the work surface keeps in front of this y by the door's handle
    # rad toward +y tried, least first, for a hand low by the cabinet
    hand_leans: tuple[float, ...] = (0.0, 0.3, 0.5, 0.7)
    neighbour_range: float = 0.13  # other blocks this close steer the closing axis away from them
    # rad off a block's sides a drawer grasp may close
    drawer_slants: tuple[float, ...] = (0.0, -0.2, 0.2, -0.35, 0.35)
    # m of length beyond which a block is the long one (8 cm): no grasp along it has room to spare
    long_block: float = 0.065
    grasp_max_width: float = 0.072  # m of block the open fingers (8.2 cm apart) close across
    long_grasp_max: float = 0.081  # m of block length the open fingers straddle with no room to spare
    long_grasp_cost: float = 4.0  # cost of such a grasp: below that of fingers landing on the drawer's walls
    # the hand keeps in front of this y low in a compartment (back wall, top plate)
    compartment_back_y: float = DESK.top_plate_front_y - 0.002
    reach_pos_tol: float = 0.003  # m: a pose the arm brings the TCP this near counts as within reach
    reach_rot_tol: float = 0.03  # rad: ... and this near in rotation


GRASP = GraspParams()


def wrist_overrun(m: Motion, yaw: float, turns: tuple[float, ...] = (0.0,)) -> float:
    """How far (rad) turning the hand to TCP ``yaw``, and on by each of ``turns``, would take
    the wrist joint past its limits less GRASP.yaw_margin (0: it stays within them)."""
    q7, lo, hi = m.view.joint7()
    yaw_now = float(m.view.target_euler()[2])
    q_pred = [q7 - (yaw + t - yaw_now) for t in turns]
    return max(0.0, lo + GRASP.yaw_margin - min(q_pred)) + max(0.0, max(q_pred) - hi + GRASP.yaw_margin)


def closing_axis(yaw: float) -> np.ndarray:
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
    fits_long = 2 * v.block_half_size(block)[0] < GRASP.long_block
    step = np.pi / 2 if fits_long else np.pi
    yaw_now = float(v.target_euler()[2])
    here = v.block_pos(block)
    # the other blocks, and the button (fingers coming down on it toggle the LED)
    neighbours = ([v.block_pos(b)[:2] - here[:2] for b in BLOCKS if b != block]
                  + [v.geom_pos("button_cap")[:2] - here[:2]])
    neighbours = [d for d in neighbours if 0.01 < np.linalg.norm(d) < GRASP.neighbour_range]
    # in the drawer, whose open span is shorter than the hand, the fingers may also close
    # across the block at a slant, which the grasp then squares up
    in_drawer = is_in_drawer(here)
    candidates = [(heading + k * step + slant, slant) for k, slant in
                  product(range(-6, 7), GRASP.drawer_slants if in_drawer else (0.0,))]
    # a long drawer block the short-side grasp cannot reach (e.g. lying against the front
    # wall) may be taken along its length, which the open fingers only just straddle
    along = in_drawer and not fits_long and 2 * v.block_half_size(block)[0] <= GRASP.long_grasp_max
    if along:
        candidates += [(heading + np.pi / 2 + k * np.pi, 0.0) for k in range(-3, 4)]
    best, best_cost = None, np.inf
    for yaw, slant in candidates:
        closing = closing_axis(yaw)
        if slant and width_along(m, block, closing) > GRASP.grasp_max_width:
            continue
        out = wrist_overrun(m, yaw, turns)
        # hand long along y (closing axis along y, |cos yaw| near 1) reaches into the cabinet
        cost = abs(yaw - yaw_now) + 100.0 * out + (5.0 if not hand_clear(m, block, yaw) else 0.0)
        cost += abs(slant) + (5.0 if in_drawer and not _drawer_clear(m, block, yaw) else 0.0)
        lean, outward = reach_lean(here)
        cost += 3.0 * lean * abs(closing @ outward)  # a leaning hand grips best across the lean
        cost += sum(3.0 * abs(closing @ d) / np.linalg.norm(d) for d in neighbours)  # fingers hit neighbours
        if along and width_along(m, block, closing) > GRASP.grasp_max_width:
            cost += GRASP.long_grasp_cost
        if cost < best_cost:
            best, best_cost = yaw, cost
    return float(best)


def is_on_table(pos: np.ndarray) -> bool:
    """Whether a block at ``pos`` lies on the work surface (not stacked, held or in a compartment above it)."""
    return bool(pos[2] < DESK.table_z + 0.03)


def is_in_drawer(pos: np.ndarray) -> bool:
    """Whether a block at ``pos`` lies in the drawer, below the work surface."""
    return bool(pos[2] < DESK.table_z - 0.05)


def width_along(m: Motion, block: str, direction: np.ndarray) -> float:
    """The block's horizontal extent along the unit ``direction``."""
    hx, hy, _ = m.view.block_half_size(block)
    yaw = m.view.block_yaw(block)
    u = np.array([np.cos(yaw), np.sin(yaw)])
    return float(2 * (hx * abs(direction @ u) + hy * abs(direction[0] * u[1] - direction[1] * u[0])))


def _finger_reach(closing: np.ndarray, axis: int) -> float:
    """How far (at least HAND.finger_radius) an open finger of a hand closing along ``closing``
    reaches from its middle along world ``axis`` (0 x, 1 y): wide across the closing axis."""
    return max(HAND.finger_radius,
               HAND.finger_half_thickness * abs(closing[axis]) + HAND.finger_half_width * abs(closing[1 - axis]))


def _drawer_clear(m: Motion, block: str, yaw: float) -> bool:
    """Whether a top-down grasp of a drawer block at TCP ``yaw`` (moved off the walls as
    :func:`drawer_shift` says) keeps the open fingers off the drawer's front wall and the
    hand's far end short of the desk edge."""
    v = m.view
    closing = closing_axis(yaw)
    p = v.block_pos(block)[:2] + drawer_shift(m, block, yaw)
    front = v.geom_pos("drawer_handle")[1] + DESK.drawer_inner_from_handle
    fingers_y = [p[1] + side * HAND.finger_span * closing[1] for side in (-1, 1)]
    reach = HAND.half_length * abs(closing[1]) + HAND.half_width * abs(closing[0])
    return min(fingers_y) > front + _finger_reach(closing, 1) + 0.004 and p[1] + reach < DESK.table_front_y - 0.003


def drawer_shift(m: Motion, block: str, yaw: float) -> np.ndarray:
    """How far (x, y) to move a top-down grasp of a drawer block at TCP ``yaw`` along the
    closing axis so that the open fingers come down clear of the drawer's front and side
    walls: the fingers, 8 cm apart, may stand off-centre by what the block leaves them
    (they centre it as they close). The least such shift, or as much as there is."""
    v = m.view
    p = v.block_pos(block)[:2]
    c = closing_axis(yaw)
    room = max(0.0, HAND.finger_gap - width_along(m, block, c) / 2)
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


def clear_y(m: Motion, block: str, yaw: float) -> float:
    """The y in front of which a top-down grasp of ``block`` at TCP ``yaw`` keeps the hand
    off the cabinet and the door's handle."""
    reach = HAND.half_length * abs(np.cos(yaw)) + HAND.half_width * abs(np.sin(yaw))
    across = HAND.half_length * abs(np.sin(yaw)) + HAND.half_width * abs(np.cos(yaw))
    x = m.view.block_pos(block)[0]
    return _cabinet_front(m, x - across, x + across) - reach


def hand_clear(m: Motion, block: str, yaw: float) -> bool:
    """Whether a top-down grasp of ``block`` at TCP ``yaw`` keeps the hand off the cabinet
    and the door's handle."""
    return bool(m.view.block_pos(block)[1] < clear_y(m, block, yaw))


def _cabinet_front(m: Motion, x_lo: float, x_hi: float) -> float:
    """The y that a hand spanning ``x_lo``..``x_hi`` low over the work surface keeps in front
    of: the door's handle where it lies in that span, else the cabinet's front."""
    handle_x = m.view.geom_pos("slider_handle")[0]
    return GRASP.handle_front_y if x_lo - 0.01 < handle_x < x_hi + 0.01 else GRASP.cabinet_front_y - 0.004


def cabinet_lean(m: Motion, yaw: float, y: float, x_lo: float, x_hi: float) -> float | None:
    """The least lean toward +y that keeps a hand at TCP ``yaw`` and ``y``, spanning
    ``x_lo``..``x_hi``, off the cabinet and the door's handle (None: none does)."""
    front = _cabinet_front(m, x_lo, x_hi)
    for lean in GRASP.hand_leans:
        if y + hand_corners(tilted_down(yaw, lean))[:, 1].max() < front:
            return lean
    return None


def rake_room(m: Motion, block: str) -> bool:
    """Whether the raking fingertips fit in behind a block in front of the cabinet: only the
    door's handle, standing out from the door, leaves them no room."""
    v = m.view
    p = v.block_pos(block)
    behind = p[1] + half_extent(m, block, 1) + 0.028
    front = _cabinet_front(m, p[0] - HAND.half_length, p[0] + HAND.half_length)
    return front != GRASP.handle_front_y or behind + HAND.finger_half_width < front


def cabinet_grasp(m: Motion, block: str, turns: tuple[float, ...]) -> tuple[float, float] | None:
    """For a block close in front of the cabinet: a grasp closing along x with the fingers
    leaning toward +y, which keeps the hand in front of the cabinet and the door's handle,
    as (yaw, lean); None if the block is too wide across x or no lean clears."""
    if width_along(m, block, np.array([1.0, 0.0])) > GRASP.grasp_max_width:
        return None
    yaw = along_x_yaw(m, turns)
    p = m.view.block_pos(block)
    lean = cabinet_lean(m, yaw, p[1], p[0] - HAND.half_length, p[0] + HAND.half_length)
    return None if lean is None else (yaw, lean)


def along_x_yaw(m: Motion, turns: tuple[float, ...] = (0.0,)) -> float:
    """The TCP yaw closing along x nearest the hand's, preferring one that keeps the wrist
    (turned on by each of ``turns``) within its limits."""
    yaw_now = float(m.view.target_euler()[2])
    return float(min((np.pi / 2 + k * np.pi for k in range(-3, 4)),
                     key=lambda y: abs(y - yaw_now) + 100.0 * (wrist_overrun(m, y, turns) > 0)))


def block_tilt(m: Motion, block: str) -> float:
    """How far (rad) the block's most upright axis leans from the vertical (any face down: 0)."""
    r = m.view.block_mat(block)
    return float(np.arccos(np.clip(np.abs(r[2]).max(), 0.0, 1.0)))


def half_extent(m: Motion, block: str, axis: int) -> float:
    """Half the block's horizontal extent along world axis ``axis`` (0 x, 1 y)."""
    hx, hy, _ = m.view.block_half_size(block)
    yaw = m.view.block_yaw(block)
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    return float(hx * c + hy * s) if axis == 0 else float(hx * s + hy * c)


def footprint_radius(m: Motion, block: str) -> float:
    """The radius of the circle around a block's footprint, whatever its yaw."""
    return float(np.hypot(*m.view.block_half_size(block)[:2]))


def in_finger_way(m: Motion, block: str, yaw: float) -> str | None:
    """A table block that the open fingers would land on when grasping ``block`` at ``yaw``."""
    v = m.view
    g = v.block_pos(block)[:2]
    closing = closing_axis(yaw)
    for other in BLOCKS:
        if other == block or not is_on_table(v.block_pos(other)):
            continue
        o = v.block_pos(other)[:2]
        r = footprint_radius(m, other)
        if any(np.linalg.norm(g + side * HAND.finger_span * closing - o) < r + HAND.finger_radius for side in (-1, 1)):
            return other
    return None


def under_cabinet_top(z: np.ndarray) -> np.ndarray:
    """Which of the hand's corners at heights ``z`` are low enough to strike the cabinet's
    walls and top plate (the rest pass over them)."""
    return z < DESK.cabinet_top[1] + 0.01


def off_cabinet(m: Motion, rot: np.ndarray, tcp: np.ndarray) -> bool:
    """Whether the hand and wrist at ``tcp`` turned ``rot`` keep in front of the compartment's
    back wall and top plate where low, and off the LED standing on the top plate."""
    pts = tcp + hand_corners(rot)
    low = under_cabinet_top(pts[:, 2])
    if low.any() and pts[low, 1].max() >= GRASP.compartment_back_y:
        return False
    lo, hi = m.view.geom_box("led")
    near = (pts[:, 0] > lo[0] - 0.01) & (pts[:, 0] < hi[0] + 0.01) & (pts[:, 2] < hi[2] + 0.01)
    return not (near & (pts[:, 1] > lo[1] - 0.005)).any()


def hand_corners(rot: np.ndarray) -> np.ndarray:
    """World offsets from the TCP of the corners of the hand body and the wrist above it."""
    return np.vstack([box_corners(box, rot) for box in (HAND.body, HAND.wrist)])


def box_corners(box: tuple[np.ndarray, np.ndarray], rot: np.ndarray) -> np.ndarray:
    """World offsets from the TCP of the corners of a box given in the TCP frame (low, high)."""
    lo, hi = box
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])]) @ rot.T


def _footprint_points(m: Motion, block: str, across: int = 41) -> tuple[np.ndarray, np.ndarray]:
    """World x and y of a grid over the block's footprint, 41 points along its length and
    ``across`` across it."""
    v = m.view
    hx, hy, _ = v.block_half_size(block)
    yaw, c = v.block_yaw(block), v.block_pos(block)
    a, b = np.meshgrid(np.linspace(-hx, hx, 41), np.linspace(-hy, hy, across))
    return c[0] + a * np.cos(yaw) - b * np.sin(yaw), c[1] + a * np.sin(yaw) + b * np.cos(yaw)


def footprint_x(m: Motion, block: str, y: float) -> tuple[float, float] | None:
    """The x range the block's footprint covers along the line at world ``y`` (None: misses it)."""
    px, py = _footprint_points(m, block)
    on = np.abs(py - y) < 0.0015
    return (float(px[on].min()), float(px[on].max())) if on.any() else None


def within_reach(m: Motion, rot: np.ndarray, tcp: np.ndarray) -> bool:
    """Whether the arm brings the TCP to ``tcp`` turned ``rot``, and 3 cm above it, as they are."""
    for rise in (0.0, 0.03):
        dist, angle = m.view.pose_error(tcp + [0.0, 0.0, rise], rot)
        if dist > GRASP.reach_pos_tol or angle > GRASP.reach_rot_tol:
            return False
    return True


def back_edge(m: Motion, block: str, x: float, half_width: float = HAND.finger_half_width) -> float | None:
    """The largest y of the block's footprint within ``half_width`` of ``x`` along x (None: none there)."""
    px, py = _footprint_points(m, block, across=21)
    on = np.abs(px - x) < half_width
    return float(py[on].max()) if on.any() else None


def open_span(m: Motion) -> tuple[float, float]:
    """The x range of the uncovered compartment that the door leaves open (walls included)."""
    v = m.view
    q, x0, t = v.joint(SLIDER), v.variant.slider_x, v.variant.slider_travel
    if q < t / 2:  # door on the right, left compartment [x0 - t, x0] open up to the door's left edge x0 - q
        return x0 - t, x0 - q
    return x0 + (t - q), x0 + t  # door on the left: right compartment open from its right edge
