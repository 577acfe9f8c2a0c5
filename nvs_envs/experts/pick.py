"""Picking a block up and setting it down, on the work surface or in the drawer, with a rake
forward off the cabinet front where a top-down hand has no room; and the plans built on them:
rotate, stack, unstack, and the set-down that starts most plans.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from dataclasses import dataclass

import numpy as np

from nvs_envs.experts.grasp import (
    GRASP, along_x_yaw, block_tilt, cabinet_grasp, cabinet_lean, clear_y, drawer_shift, footprint_radius,
    grasp_yaws, half_extent, hand_clear, in_finger_way, is_in_drawer, is_on_table, rake_room,
)
from nvs_envs.experts.motion import SAFE_Z, Actions, Motion, tilted_down, top_down
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import BLOCKS


@dataclass(frozen=True)
class PickParams:
    """Grasp, rake, rotate and stack distances of the pick family."""

    cabinet_near_y: float = -0.10  # blocks behind this y are near the cabinet front
    rotate_lift: float = 0.06  # m a block is lifted to be turned
    rotate_handle_rise: float = 0.02  # m more it is lifted there: the hand's body then passes over the handle's top
    # m from where the task found it that a block is turned and set down (the task fails one moved 0.1 m): carried out
    # so far from the cabinet where taken leaning there, back to so far where a rake drew it further
    rotate_away: float = 0.07
    # m toward the robot a leaning hand sets a block down on another: tilted with the hand, the block reaches further
    # back, and set down centred it would come to rest against the door
    stack_lean_shift: float = 0.012
    # m above a drawer block's middle it is grasped: the hand then passes over the drawer's walls
    drawer_grasp_rise: float = 0.008
    rake_to_y: float = -0.115  # block y a rake off the cabinet front brings a block to
    rake_to_y_min: float = -0.15  # ... and at most, so that it stays clear of the desk's front edge (-0.18)
    rake_tilt: float = 0.6  # rad the fingers lean toward +y when raking a block forward
    rake_z: float = 0.022  # m above the floor the raking TCP pulls at
    rake_tip: float = 0.12  # rad of tilt at which a raked block is being pulled over
    stall_steps: int = 10  # steps a hand held up, moving under 2 mm, is given before a rake goes on
    # rad the fingers lean once a block began to tip: they then press its back edge down as much as they pull
    rake_steep_tilt: float = 0.8


PICK = PickParams()


def rake_forward(m: Motion, block: str, to_y: float = PICK.rake_to_y, floor: float = DESK.table_z,
                 upright: bool = False) -> Actions:
    """Drag a block toward -y (away from the cabinet, or from under the desk edge in the
    drawer) with the closed fingertips tilted forward, reaching behind it while the hand
    stays in front of it; ``floor`` is the height of the surface it lies on. ``upright``
    (a block to be turned, which the task fails tipped over): a block that begins to tip is
    let fall back and pulled on with the fingers steeper, pressing its back edge down."""
    v = m.view
    yield from m.grip(close=True)
    rot = tilted_down(np.pi / 2, PICK.rake_tilt)
    p = v.block_pos(block)
    behind = p[1] + half_extent(m, block, 1) + 0.028  # the leaning finger clears the top edge
    yield from m.move(m.jitter([p[0], behind - 0.03, floor + SAFE_Z - 0.04 - DESK.table_z]), rot, max_steps=100,
                      tol=0.01, until=stalled(m))
    yield from m.move([p[0], behind, floor + PICK.rake_z], rot, speed=m.config.fine_speed, max_steps=60,
                      until=stalled(m))

    def tipping() -> bool:
        return block_tilt(m, block) > PICK.rake_tip

    yield from m.push([p[0], to_y - 0.06, floor + PICK.rake_z], rot, max_steps=80,
                      until=lambda: v.block_pos(block)[1] < to_y or (upright and tipping()))
    if upright and tipping():  # the fingertip rode up the block's back and pulls it over: let it fall
        # back, and pull on with the fingers steeper
        yield from m.move(v.tcp_pos() + [0.0, 0.01, 0.0], rot, max_steps=10, tol=0.004)
        yield from m.hold(6)
        q = v.block_pos(block)
        back = q[1] + half_extent(m, block, 1) + 0.028
        steep = tilted_down(np.pi / 2, PICK.rake_steep_tilt)
        yield from m.move([q[0], back, floor + PICK.rake_z + 0.03], steep, max_steps=40, tol=0.006)
        yield from m.move([q[0], back, floor + PICK.rake_z], steep, speed=m.config.fine_speed, max_steps=40)
        yield from m.push([q[0], to_y - 0.06, floor + PICK.rake_z], steep, max_steps=80,
                          until=lambda: v.block_pos(block)[1] < to_y)
    yield from m.move(v.tcp_pos() + [0.0, -0.02, 0.1], rot, max_steps=30, tol=0.015)


def stalled(m: Motion, steps: int = PICK.stall_steps) -> Callable[[], bool]:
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


def nudge_away(m: Motion, other: str, block: str, yaw: float) -> Actions:
    """Slide ``other`` across the grasp's closing axis, away from the grasp point, until it is
    clear of the fingers' way to ``block`` (e.g. a block pushed up against it); a block right
    in line goes toward the middle of the work surface."""
    v = m.view
    d = np.array([np.cos(yaw), np.sin(yaw)])  # across the closing axis
    o = v.block_pos(other)
    r = footprint_radius(m, other)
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
    yield from m.push([goal[0] - d[0] * (r + 0.01), goal[1] - d[1] * (r + 0.01), DESK.table_z + 0.015], rot,
                      max_steps=60)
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
        on_table = is_on_table(v.block_pos(block))
        if not hand_clear(m, block, yaw) and PICK.cabinet_near_y < v.block_pos(block)[1] < 0.0 \
                and v.block_pos(block)[2] < DESK.table_z + 0.1:
            # a stacked block cannot be raked, nor one the handle leaves no room behind
            leaned = None if on_table and rake and rake_room(m, block) else cabinet_grasp(m, block, turns)
            if leaned is not None:
                yaw, tilt = leaned
            elif on_table:
                # far enough out that the grasp after it keeps the hand off the handle (a
                # long block is taken across its short side, the hand reaching 10 cm toward it)
                clear = clear_y(m, block, grasp_yaws(m, block, turns))
                out = max(min(PICK.rake_to_y, clear - 0.003), PICK.rake_to_y_min)
                yield from rake_forward(m, block, to_y=out, upright=upright)
                yaw = grasp_yaws(m, block, turns)
        crowding = in_finger_way(m, block, yaw)
        if crowding is not None and is_on_table(v.block_pos(block)):
            yield from nudge_away(m, crowding, block, yaw)
            # the wrist turned while nudging
            yaw = grasp_yaws(m, block, turns) if leaned is None else (cabinet_grasp(m, block, turns) or leaned)[0]
        rot = tilted_down(yaw, tilt) if tilt else top_down(yaw)
        p = v.block_pos(block)
        shift = np.append(drawer_shift(m, block, yaw), 0.0) if is_in_drawer(p) else np.zeros(3)
        above = np.array([p[0], p[1], max(p[2] + 0.09, min(SAFE_Z, p[2] + 0.14))]) + shift
        exact = turns != (0.0,)
        yield from m.move(m.jitter(above), rot, max_steps=100, tol=0.01, exact=exact)
        yield from m.grip(close=False)
        p = v.block_pos(block)
        grasp = np.array([p[0], p[1], p[2] + (PICK.drawer_grasp_rise if is_in_drawer(p) else -0.004)]) + shift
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
    ext_x = half_extent(m, block, 0) + HAND.finger_half_width
    out = p[1] + half_extent(m, block, 1) - (GRASP.handle_front_y - 0.006)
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
            if p[1] < GRASP.cabinet_front_y and p[2] < DESK.table_z + 0.05:
                # up a little first: fingers opening low beside a block (one just pushed)
                # would shove it
                yield from m.move(p + [0.0, 0.0, 0.04], max_steps=20, tol=0.01)
            yield from m.grip(close=False)
        return
    yield from m.lift_clear()
    spot = free_table_spot(m, block, m.view.tcp_pos())
    yield from release_at(m, spot + [0.0, 0.0, 0.004])


def rotate(m: Motion, block: str, sign: int) -> Actions:
    """rotate_<block>_<left|right>: grasp, lift a little, turn about z by ~100 deg, carry it
    back toward where it lay if a rake drew it off, put down."""
    turn = sign * np.deg2rad(100)
    yield from m.lift_clear()
    # turn 6 cm up: the hand, long along its closing axis, sweeps toward the door handle
    v = m.view
    leaned = yield from pick(m, block, lift=PICK.rotate_lift, turns=(0.0, turn), upright=True)
    low = v.tcp_pos()[2] - PICK.rotate_lift
    if leaned:  # taken leaning in front of the cabinet: out from it (PICK.rotate_away from where
        # the block began, as the task fails a block moved 0.1 m), and up over the door's
        # handle (the turning hand's end sweeps 3 cm in front of it)
        away = max(0.0, v.block_pos(block)[1] - (m.start_blocks[block][1] - PICK.rotate_away))
        yield from m.move(v.tcp_pos() + [0.0, -away, PICK.rotate_handle_rise], None, speed=m.config.fine_speed,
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
    """Carry a turned, held block back toward where the task found it, to PICK.rotate_away from
    there, so far as it stays in front of the cabinet: a rake (far enough out for the hand
    to clear the door) may have drawn it off further than the task allows."""
    v = m.view
    b = v.block_pos(block)
    off = b[:2] - m.start_blocks[block][:2]
    dist = float(np.linalg.norm(off))
    if dist <= PICK.rotate_away:
        return
    back = -off / dist * (dist - PICK.rotate_away)
    # turned, the block may now reach further along y than it did
    back[1] = max(0.0, min(back[1], GRASP.cabinet_front_y - 0.008 - half_extent(m, block, 1) - b[1]))
    yield from m.move(v.tcp_pos() + [back[0], back[1], 0.0], rot, speed=m.config.fine_speed, max_steps=40, tol=0.005,
                      exact=True)


def pick_up_dropped(m: Motion) -> Actions:
    """Pick the block held when the expert started up again if it now lies on the work surface alone."""
    v = m.view
    block = m.start_held
    if block is None or v.held_block() is not None:
        return
    if v.snapshot().contacts[block] == {"table"}:
        yield from pick(m, block, lift=0.1)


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
        yaw = along_x_yaw(m)
        lean = cabinet_lean(m, yaw, p[1], p[0] - HAND.half_length, p[0] + HAND.half_length)
        rot = tilted_down(yaw, GRASP.hand_leans[-1] if lean is None else lean)
        off[1] -= PICK.stack_lean_shift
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
