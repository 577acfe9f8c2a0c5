"""Taking a block out of a compartment: a top-down or slanted pinch where the hand fits, a
fingertip push along x to where it does, a rake out of the compartment's depth, or a drag out
onto the work surface.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from itertools import product

import numpy as np

from nvs_envs.experts.grasp import (
    GRASP, back_edge, box_corners, closing_axis, footprint_radius, footprint_x, half_extent, hand_corners,
    is_on_table, off_cabinet, open_span, under_cabinet_top, width_along, within_reach, wrist_overrun,
)
from nvs_envs.experts.motion import SAFE_Z, Actions, Motion, lean_out, reach_lean, tilted_down, top_down
from nvs_envs.experts.pick import pick, stalled
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.state import SLIDER


@dataclass(frozen=True)
class CompartmentParams:
    """Leans, heights and distances of a hand working in a compartment."""

    front_y: float = -0.07  # TCP y in front of the compartments, clear of the door handle
    lean_from: float = 0.2  # rad of reach lean beyond which compartments are reached leaning back
    tilt: float = 0.5  # rad the fingers lean toward +y inside a compartment
    # rad toward +y tried, least first, for a grasp deep in a compartment
    grasp_leans: tuple[float, ...] = (0.0, 0.2, 0.3, 0.4, 0.5)
    # m a hand closed on a compartment block rises before it backs out: one taken off its middle (a wide block squared
    # up only in part) hangs tilted, rises less than the hand and may slip out as the hand backs out, so it rises far
    # enough to pass the task's 3 cm first
    rise: float = 0.07
    push_room: float = 0.04  # m between a block and a wall that the pushing fingertips need
    # of full speed, moving in over a compartment at SAFE_Z: faster, the stretched-out arm's joints (at their torque
    # limits) lag the target and the hand swings off course
    reach_in_speed: float = 0.4
    reach_in_leash: float = 0.02  # m the target may run ahead of the TCP there
    slant_pinch_overlap: float = 0.008  # m of a block's half-width along x a slanted pinch keeps between its fingers
    # rad toward +y tried for a hand grasping a long block across a compartment
    slanted_leans: tuple[float, ...] = (0.2, 0.3, 0.35, 0.4)
    # rad toward +y tried for a hand raking a block out of a compartment's depth
    deep_rake_leans: tuple[float, ...] = (0.6, 0.7, 0.8, 0.9, 1.0)
    # m above a block's top that the hand raking it out of a compartment's depth comes down to
    deep_rake_z: float = 0.006
    # m below that the target runs as it pulls: the fingertips press down behind the block
    deep_rake_press: float = 0.015
    deep_rake_to_y: float = 0.06  # block y a rake out of a compartment's depth brings it to
    deep_rake_from_y: float = 0.07  # ... and beyond which a block is raked at all
    # m from where a hand closing along x fits beyond which a smaller block lying deep is raked forward to the slanted
    # pinch rather than pushed along x (a long push is slow and fails more)
    rake_before_push: float = 0.03
    # rad off -y toward the compartment's middle that the rake pulls (away from the wall)
    deep_rake_slant: float = 0.5
    # m above a block's top a dragging hand comes down to where it fits (more of its back to pull)
    drag_out_z: float = -0.008
    # block y a drag out of a compartment brings it to, farthest first
    drag_out_ys: tuple[float, ...] = (-0.12, -0.07, -0.03)


COMP = CompartmentParams()


def compartment_hand(yaw: float, pos: np.ndarray) -> np.ndarray:
    """The hand for reaching into a compartment at ``pos``: closing along x (the only way it
    fits); where a top-down hand would be at the edge of its reach (the far compartments of B
    and C) it leans back toward the robot about that axis, which brings the wrist nearer the
    base with both fingertips at one height. A level hand sets a carried block down flat."""
    lean, _ = reach_lean(pos)
    return tilted_down(yaw, COMP.tilt) if lean > COMP.lean_from else top_down(yaw)


def compartment_grasp_hand(m: Motion, yaw: float, tcp: np.ndarray) -> np.ndarray:
    """:func:`compartment_hand` for a grasp at ``tcp``, leaning toward +y as little as keeps
    the hand and the wrist, there and risen COMP.rise, off the back wall, the top plate
    and the LED above it (a level hand deep in a compartment strikes the top plate with its
    wrist)."""
    rot = compartment_hand(yaw, tcp)
    if rot[2, 2] > -0.99:
        return rot  # leaning already (far out)
    for lean in COMP.grasp_leans:
        rot = tilted_down(yaw, lean) if lean else top_down(yaw)
        if all(off_cabinet(m, rot, tcp + [0.0, 0.0, rise]) for rise in (0.0, COMP.rise)):
            return rot
    return tilted_down(yaw, COMP.tilt)


def _hand_fit(m: Motion) -> tuple[float, float]:
    """The x range over which a hand closing along x fits the open compartment."""
    lo, hi = open_span(m)
    return lo + HAND.half_length + HAND.fit_margin, hi - HAND.half_length - HAND.fit_margin


def compartment_grasp_x(m: Motion, block: str) -> float:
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
        if other == block or not is_on_table(o) or o[1] > DESK.shelf_front_y:
            continue
        r = footprint_radius(m, other) + HAND.finger_radius
        if o[1] + r > COMP.front_y and any(abs(o[0] - (x + side * HAND.finger_span)) < r for side in (-1, 1)):
            return True
    return False


def straddled(m: Motion, block: str) -> bool:
    """Whether the open fingers of a hand closing along x that fits the open compartment
    straddle the block."""
    gap = abs(compartment_grasp_x(m, block) - m.view.block_pos(block)[0])
    return gap < max(0.003, HAND.finger_gap - half_extent(m, block, 0))


def _reach_in(m: Motion, x: float, y: float, rot: np.ndarray, exact: bool = False, reach: bool = True) -> Actions:
    """Move in over a compartment to (x, y) at SAFE_Z, slowly and on a leash: the arm is
    stretched out there (see COMP.reach_in_speed)."""
    yield from m.move([x, y, SAFE_Z], rot, speed=COMP.reach_in_speed, leash=COMP.reach_in_leash, max_steps=80, tol=0.01,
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
    if straddled(m, block):
        return
    sign = 1 if p[0] < fit_lo else -1
    wall = open_span(m)[0 if sign > 0 else 1]
    ext_y = half_extent(m, block, 1)
    ys = sorted(np.linspace(p[1] - 0.8 * ext_y, p[1] + 0.8 * ext_y, 9), key=lambda y: abs(y - p[1]))
    rooms = []  # (y, x of the block's side there, room from the wall), nearest its middle first
    for y in ys:
        span = footprint_x(m, block, float(y))
        if span is not None:
            side = span[0] if sign > 0 else span[1]
            rooms.append((float(y), side, sign * (side - wall)))
    q, travel = v.joint(SLIDER), v.variant.slider_travel
    door_side = sign < 0 if q < travel / 2 else sign > 0  # the wall pushed from is the door's edge
    z = DESK.table_z + 0.022
    best = None  # the least lean (and its half turn) that keeps the hand and wrist off the back
    # wall, the cabinet top and the door's top edge, pushing nearest the block's middle
    for lean, yaw in product(GRASP.hand_leans, (0.0, np.pi)):
        rot = tilted_down(yaw, lean)
        off = hand_corners(rot)
        low = under_cabinet_top(off[:, 2] + z)
        for y, side, room in rooms:
            in_front = y + off[:, 1] < DESK.shelf_front_y + 0.01
            if room > COMP.push_room and (y + off[low, 1]).max() < GRASP.compartment_back_y \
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
    yield from m.move(m.jitter([x, COMP.front_y, SAFE_Z]), rot, max_steps=100, tol=0.01, exact=True)
    yield from _reach_in(m, x, y, rot, exact=True)
    yield from m.move([x, y, z], rot, speed=m.config.fine_speed, max_steps=60, tol=0.006, exact=True)
    yield from m.push([x + goal - p[0], y, z], rot, max_steps=80, exact=True,
                      until=lambda: sign * (v.block_pos(block)[0] - goal) > -0.003)
    yield from m.move(v.tcp_pos() + [-sign * 0.01, 0.0, 0.0], rot, max_steps=10, tol=0.004, exact=True)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, SAFE_Z - z], rot, max_steps=60, tol=0.015, exact=True)


def slanted_compartment_grasp(m: Motion, block: str) -> tuple[np.ndarray, np.ndarray, bool] | None:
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
    if width_along(m, block, np.array([1.0, 0.0])) <= GRASP.grasp_max_width and straddled(m, block):
        return None
    p, half_z = v.block_pos(block), v.block_half_size(block)[2]
    lo, hi = open_span(m)
    heading = v.block_yaw(block)
    # TCP yaws along a side of the block that leave the fingers closing across one they span,
    # the closing axis nearest y first
    sides = [heading + k * np.pi / 2 for k in range(-6, 7)] + [k * np.pi for k in range(-2, 3)]
    sides = [y for y in sides if width_along(m, block, closing_axis(y)) <= GRASP.grasp_max_width]
    yaw_now = float(v.target_euler()[2])
    yaw = min(sides, key=lambda y: (wrist_overrun(m, y) > 0, round(abs(closing_axis(y)[0]), 2), abs(y - yaw_now)))
    closing = np.append(closing_axis(yaw), 0.0)
    toward_robot = -closing if closing[1] > 0 else closing
    # where the closing fingers meet the block: they close along the tilted axis, so the
    # upper one comes down as they close, and meets the block's far face nearer the middle
    meet = width_along(m, block, closing[:2]) / 2 + HAND.finger_span - HAND.finger_gap
    # far out the motion leans the hand on (lean_out): the pinch then tilts further; where the
    # arm reaches the pose without that lean, it is steered to it as it is
    hands = [(lean_out(tilted_down(yaw, lean), p), True) for lean in COMP.slanted_leans]
    if reach_lean(p)[0] > 0.0:
        hands += [(tilted_down(yaw, lean), False) for lean in COMP.slanted_leans]
    for (rot, reach), shift in product(hands, (0.0, 0.008, 0.015)):
        tips = np.array([rot @ [0.0, side * HAND.finger_span, 0.006] for side in (-1, 1)])  # open fingertips
        z = DESK.table_z + 0.003 - tips[:, 2].min()  # the lower fingertip just above the floor
        upper = max(float((rot @ [0.0, side * meet, 0.006])[2]) for side in (-1, 1))
        if z + upper > p[2] + half_z - 0.004:
            continue  # the upper fingertip would close over the block
        tcp = np.array([p[0], p[1], z]) + shift * toward_robot
        off = hand_corners(rot)
        low = under_cabinet_top(off[:, 2] + z)
        # off the block's middle along x, toward the compartment's, as far as the walls ask
        # and the fingers (3.4 cm wide) still pinch it
        x_lo, x_hi = lo + 0.003 - off[low, 0].min(), hi - 0.003 - off[low, 0].max()
        x = float(np.clip(tcp[0], x_lo, x_hi))
        if x_lo <= x_hi and abs(x - tcp[0]) <= max(0.0, half_extent(m, block, 0) - COMP.slant_pinch_overlap):
            tcp[0] = x
            if off_cabinet(m, rot, tcp) and (reach or within_reach(m, rot, tcp)) \
                    and not open_finger_on(m, block, rot, tcp):
                return rot, tcp, reach
    return None


def open_finger_on(m: Motion, block: str, rot: np.ndarray, tcp: np.ndarray) -> bool:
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


def deep_rake_pose(m: Motion, block: str, anywhere: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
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
    first, and reach COMP.drag_out_z down past its top where they fit; the arm must reach the pose
    as it is. Else behind the whole back face, over the block's middle as near as the walls let."""
    v = m.view
    p = v.block_pos(block)
    whole, top = p[1] + half_extent(m, block, 1), p[2] + v.block_half_size(block)[2]
    lo, hi = open_span(m)
    span = footprint_x(m, block, whole - 0.008)
    if span is None:
        return None
    half_x = half_extent(m, block, 0)
    # where along x the fingertips may come down behind it, nearest its middle first
    along = sorted(np.linspace(p[0] - half_x + 0.008, p[0] + half_x - 0.008, 17), key=lambda x: abs(x - p[0]))
    zs = (top + COMP.drag_out_z, top + COMP.deep_rake_z) if anywhere else (top + COMP.deep_rake_z,)
    for z, lean, yaw in product(zs, COMP.deep_rake_leans, (0.0, np.pi)):
        rot = tilted_down(yaw, lean)
        hand = hand_corners(rot)
        tips = np.vstack([box_corners(box, rot) for box in (HAND.closed_tips, HAND.closed_fingers)])
        below = z + tips[:, 2] < top - 0.004  # the fingertips' part that reaches down past its top
        sides = z + hand[:, 2] < DESK.cabinet_top[0] + 0.01  # below the side walls' top
        x_lo, x_hi = lo + 0.004 - hand[sides, 0].min(), hi - 0.004 - hand[sides, 0].max()
        if x_lo > x_hi:
            continue
        for x in along if anywhere else [np.clip(p[0], x_lo, x_hi)]:
            x = float(x)
            back = back_edge(m, block, x) if anywhere else whole
            if not x_lo <= x <= x_hi or back is None:
                continue
            y = min(back + 0.004 - tips[below, 1].min(), DESK.compartment_back_wall_y - 0.004 - tips[:, 1].max())
            if y + tips[below, 1].min() < back:
                continue  # no room for the fingertips behind it: they would come down on its top
            overlap = min(span[1], x + HAND.finger_half_width) - max(span[0], x - HAND.finger_half_width)
            if not anywhere and overlap < 0.006:
                continue  # the fingertips would miss the block's back
            tcp = np.array([x, y, z])
            if (z + hand[:, 2]).min() > DESK.table_z + 0.003 and off_cabinet(m, rot, tcp) \
                    and off_cabinet(m, rot, tcp + [0.0, 0.0, 0.04]) \
                    and (not anywhere or (within_reach(m, rot, tcp)
                                          and within_reach(m, rot, np.array([x, COMP.front_y, SAFE_Z])))):
                return rot, tcp
    return None


def _down_behind(m: Motion, rot: np.ndarray, tcp: np.ndarray) -> Actions:
    """Bring the closed fingertips to ``tcp`` behind a compartment block (a pose of
    :func:`deep_rake_pose`): in front of the compartment, in over it and down."""
    yield from m.grip(close=True)
    yield from m.move(m.jitter([tcp[0], COMP.front_y, SAFE_Z]), rot, max_steps=100, tol=0.01, exact=True)
    yield from _reach_in(m, tcp[0], tcp[1], rot, exact=True)
    yield from m.move(tcp, rot, speed=m.config.fine_speed, max_steps=30, tol=0.004, exact=True, until=stalled(m))


def drag_out_of_compartment(m: Motion, block: str, rot: np.ndarray, tcp: np.ndarray) -> Actions:
    """Pull a compartment block out onto the work surface from behind (see
    :func:`deep_rake_pose`, ``anywhere``), until it lies at one of COMP.drag_out_ys, and let it settle."""
    v = m.view
    yield from _down_behind(m, rot, tcp)
    p = v.block_pos(block)
    # as far out as the arm reaches with the hand leaning so (far along x, it does not reach
    # as near the robot)
    for out in COMP.drag_out_ys:
        end = np.array([tcp[0], tcp[1] - p[1] + out - 0.04, tcp[2] - COMP.deep_rake_press])
        if within_reach(m, rot, end + [0.0, 0.0, COMP.deep_rake_press]):
            break
    yield from m.push(end, rot, max_steps=120, exact=True, until=lambda: v.block_pos(block)[1] < out)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.06], rot, max_steps=30, tol=0.01, exact=True)
    yield from m.hold(6)


def rake_out_of_compartment(m: Motion, block: str) -> Generator[np.ndarray, None, bool]:
    """Pull a block lying deep in a compartment forward from behind (see :func:`deep_rake_pose`),
    slanting away from the wall, until it lies at COMP.deep_rake_to_y, where the slanted pinch or
    a push clear of the wall fits, and let it settle; False (nothing done) where the
    fingertips find no room behind it."""
    v = m.view
    pose = deep_rake_pose(m, block)
    if pose is None:
        return False
    rot, tcp = pose
    yield from _down_behind(m, rot, tcp)
    p = v.block_pos(block)
    to_y = tcp[1] - p[1] + COMP.deep_rake_to_y - 0.02  # the TCP's, a little past where the block should stop
    lo, hi = open_span(m)
    dx = np.sign((lo + hi) / 2 - p[0]) * np.tan(COMP.deep_rake_slant) * (tcp[1] - to_y)  # toward the middle
    yield from m.push([tcp[0] + dx, to_y, tcp[2] - COMP.deep_rake_press], rot, max_steps=80, exact=True,
                      until=lambda: v.block_pos(block)[1] < COMP.deep_rake_to_y)
    yield from m.move(v.tcp_pos() + [0.0, 0.0, 0.06], rot, max_steps=30, tol=0.01, exact=True)
    yield from m.hold(8)
    return True


def _drag_out_and_pick(m: Motion, block: str) -> Generator[np.ndarray, None, bool]:
    """Drag a compartment block out onto the work surface (a second pull where the first
    left it short but moved it) and take it there; False where no pull fits, or it is still
    in the compartment."""
    v = m.view
    for _ in range(2):
        pose = deep_rake_pose(m, block, anywhere=True)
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
    the compartment from above; close, rise COMP.rise and back out. A block
    that neither this nor the slanted pinch takes is, if it is the long one, dragged out onto
    the work surface and taken there (one too wide across x for a hand closing along x and
    lying deep, before any push along x); a smaller one lying deep is raked forward first,
    before any push where the push would be long (see COMP.rake_before_push)."""
    v = m.view
    yaw_now = float(v.target_euler()[2])
    yaw = min((np.pi / 2, -np.pi / 2, 3 * np.pi / 2), key=lambda y: abs(y - yaw_now) + 10.0 * (wrist_overrun(m, y) > 0))
    # a block too wide across x for a hand closing along x gains nothing from being pushed
    # along x (which may shove it deeper in) where the slanted pinch takes it as it lies
    wide = width_along(m, block, np.array([1.0, 0.0])) > GRASP.grasp_max_width
    slanted = slanted_compartment_grasp(m, block) if wide else None
    if wide and slanted is None and not straddled(m, block) and v.block_pos(block)[1] > COMP.deep_rake_from_y:
        # neither grasp fits and it lies deep: drag it out onto the work surface first
        if (yield from _drag_out_and_pick(m, block)):
            return
    long = 2 * v.block_half_size(block)[0] > GRASP.long_block
    p = v.block_pos(block)
    if slanted is None and not long and p[1] > COMP.deep_rake_from_y \
            and abs(compartment_grasp_x(m, block) - p[0]) > COMP.rake_before_push:
        # a smaller block deep in and far from where the hand fits: forward to the slanted
        # pinch, which the front of the compartment leaves room for
        if (yield from rake_out_of_compartment(m, block)):
            slanted = slanted_compartment_grasp(m, block)
    if slanted is None:
        yield from centre_in_compartment(m, block)
        slanted = slanted_compartment_grasp(m, block)
    if slanted is None and not straddled(m, block) and long:
        # a long block that neither grasp takes where it lies: out onto the work surface
        if (yield from _drag_out_and_pick(m, block)):
            return
    if slanted is None and not straddled(m, block) and v.block_pos(block)[1] > COMP.deep_rake_from_y:
        # neither grasp fits and it lies deep: rake it forward first
        if (yield from rake_out_of_compartment(m, block)):
            yield from centre_in_compartment(m, block)
            slanted = slanted_compartment_grasp(m, block)
    if slanted is not None:  # a long block lying across the compartment
        rot, tcp, reach = slanted
        yield from m.grip(close=False)
        yield from m.move(m.jitter([tcp[0], COMP.front_y, SAFE_Z]), rot, max_steps=100, tol=0.01, exact=True,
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
    x = compartment_grasp_x(m, block)
    rot = compartment_grasp_hand(m, yaw, np.array([x, p[1], z]))
    yield from m.grip(close=False)
    yield from m.move(m.jitter([x, COMP.front_y, SAFE_Z]), rot, max_steps=100, tol=0.01)
    if _front_blocked(m, block, x):  # a table block in front: down into the compartment from above
        yield from _reach_in(m, x, p[1], rot)
        p = v.block_pos(block)
        yield from m.move([x, p[1], z + 0.03], rot, max_steps=60, tol=0.008)
    else:  # down in front of it and in at grasp height, the open fingers passing beside it
        yield from m.move([x, COMP.front_y, z], rot, max_steps=60, tol=0.008)
    # the fingers clear a turned block by a few millimetres only: settle over its x first
    yield from m.move([x, v.tcp_pos()[1], z], rot, speed=m.config.fine_speed, max_steps=20, tol=0.002)
    p = v.block_pos(block)
    # slowly past a block that fits between the fingers, so that the hand does not drift
    # into it; a wider one is squared up by the fingers' push
    fits = half_extent(m, block, 0) < HAND.finger_gap
    yield from m.move([x, p[1], z], rot, speed=m.config.fine_speed * (0.5 if fits else 1.0), max_steps=80)
    yield from m.grip(close=True)
    p = v.tcp_pos()
    yield from m.move(p + [0.0, 0.0, COMP.rise], rot, speed=m.config.fine_speed, max_steps=60, tol=0.008)
    p = v.tcp_pos()
    yield from m.move([p[0], COMP.front_y, p[2]], rot, max_steps=60, tol=0.01)
