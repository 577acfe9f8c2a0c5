"""push_<block>_<left|right> (a steady push that turns into a flick, slanted past the button
where it stands in the way) and push_into_drawer (a push over the open drawer, or a carry).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from nvs_envs.experts.grasp import GRASP, cabinet_grasp, cabinet_lean, half_extent, rake_room
from nvs_envs.experts.motion import SAFE_Z, Actions, Motion, tilted_down, top_down
from nvs_envs.experts.pick import PICK, pick, rake_forward, release_at
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import BLOCKS
from nvs_envs.sim import CONTROL_HZ
from nvs_envs.tasks.predicates import PUSH_MIN_DX


@dataclass(frozen=True)
class PushParams:
    """Distances and slopes of the block pushes."""

    # m short of the task's mark at which the cap stops a straight push: only then slant (a block stopped closer turns
    # past the round cap and gets there straight)
    short: float = 0.02
    slope_run: float = 0.08  # m of x travel, at least, over which a push line sidesteps the button
    slope_max: float = 0.6  # dy/dx: the steepest such line (a slanted push slips off a block's corner)
    slide_max: float = 0.12  # m a block is pushed sideways over the drawer at most; further it is carried
    flick_from: float = 0.07  # m of push travel after which the steady push turns into a flick
    flick_lead: float = 0.02  # m the target leads the TCP in the flick's steady push
    flick_slide: float = 0.8 * 0.051  # m a block slides on alone per (m/s)^2 of speed: 0.8 v^2 / (2 mu g), mu 0.8
    flick_min_step: float = 0.002  # m per step below which the block is not being pushed along
    flick_pad: float = 0.002  # m: a step more would take the block this close to the mark: brake
    flick_tries: int = 5
    # m of room past the mark short of which a push is not flicked: it would slide off the desk
    flick_edge_room: float = 0.04
    edge_keep: float = 0.004  # m a pushed block's middle keeps inside the desk's side edge
    flick_held_up: float = 0.005  # m: a flick moving the block less (or under half the way left) is held up
    flick_run_up: float = 0.04  # m behind the block a retried flick starts from


PUSH = PushParams()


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
    back = p[0] - sign * (half_extent(m, block, 0) + 0.03)
    # close in front of the cabinet the fingers lean toward +y, the hand clear of the door's handle
    span = sorted((back, back + sign * 0.16))
    k = button_slope(m, block, sign)  # the push line's dy per unit of x travel (past the button)
    # the lean for the push line's end nearest the cabinet (a slanted one runs toward it)
    lean = cabinet_lean(m, 1.5, max(p[1], p[1] + k * 0.16), span[0] - HAND.half_length, span[1] + HAND.half_length)
    lean = GRASP.hand_leans[-1] if lean is None else lean
    rot = tilted_down(1.5, lean) if lean else top_down(1.5)
    z = DESK.table_z + 0.015
    ahead = np.array([sign, k]) / np.hypot(1.0, k)
    yield from m.move(m.jitter([back, p[1], SAFE_Z - 0.05]), rot, max_steps=100, tol=0.01)
    yield from m.move([back, p[1], z], rot, speed=m.config.fine_speed, max_steps=50)
    start_x = m.start_blocks[block][0]  # the task's push travel counts from its start

    def moved() -> float:
        return sign * float(v.block_pos(block)[0] - start_x)

    yield from m.push([back + sign * 0.16, p[1] + k * 0.16, z], rot, max_steps=80,
                      until=lambda: moved() > PUSH.flick_from)
    # room to the desk's side edge that the block's middle may travel and stay on it: with
    # little to spare past the mark a flick slides it off, so it is pushed on steadily (with
    # none, it goes over the edge either way and the flick at least carries it past the mark)
    room = DESK.table_half_x - PUSH.edge_keep - sign * start_x
    steady = PUSH_MIN_DX < room < PUSH_MIN_DX + PUSH.flick_edge_room
    for attempt in range(0 if steady else PUSH.flick_tries):
        if moved() > PUSH_MIN_DX or moved() < PUSH.flick_from - 0.01:  # done, or lost (planned afresh)
            break
        if v.snapshot().contacts[block] - {"robot", "table"}:
            break  # pressed against something (it ends touching it anyway): push on through
        x, y = v.block_pos(block)[:2]
        if attempt:  # a run-up from behind the block, which lies a little short of the mark
            run_up = half_extent(m, block, 0) + PUSH.flick_run_up
            behind = [x - sign * run_up, y - k * run_up]
            yield from m.move(v.tcp_pos() + [-sign * 0.01, 0.0, 0.05], rot, max_steps=30, tol=0.01)
            yield from m.move([*behind, z + 0.05], rot, max_steps=40, tol=0.005)
            yield from m.move([*behind, z], rot, speed=m.config.fine_speed, max_steps=40, tol=0.003)
        before = moved()
        # along the push line through the block, anchored (and the hand's reach lean taken) at its start
        anchor = [start_x, y + k * sign * (start_x - x), z]
        yield from m.lead_push(anchor, ahead, PUSH.flick_lead, rot, max_steps=30, until=_flick_braking(moved))
        yield from m.brake(ahead)
        yield from m.hold(6)
        if moved() - before < min(PUSH.flick_held_up, (PUSH_MIN_DX - before) / 2):
            break  # held up (against something): push on steadily instead
    if PUSH.flick_from - 0.01 < moved() < PUSH_MIN_DX:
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


def button_slope(m: Motion, block: str, sign: int) -> float:
    """The dy per unit of x travel of a push line that takes a block pushed along x past the
    button's cap instead of into it (it would stop there, or press it): toward the cabinet
    side of the cap unless the block lies on the far side and the work surface leaves room
    there; 0 where the cap is out of the way."""
    v = m.view
    p, b = v.block_pos(block), v.geom_pos("button_cap")
    hx, hy = half_extent(m, block, 0), half_extent(m, block, 1)
    clear = DESK.button_radius + hy + 0.008
    ahead = sign * (b[0] - p[0]) - hx - DESK.button_radius  # x travel before it meets the cap
    left = PUSH_MIN_DX - sign * (p[0] - m.start_blocks[block][0])  # to the task's mark (a retry has gone some way)
    if not 0.0 < ahead < left - PUSH.short or abs(p[1] - b[1]) >= clear:
        return 0.0  # the cap is behind it, (nearly) beyond the task's mark, or to one side
    below = b[1] - clear
    goal = below if p[1] < b[1] and below > DESK.table_front_y + hy + 0.01 else b[1] + clear
    return float(np.clip((goal - p[1]) / max(PUSH.slope_run, ahead), -PUSH.slope_max, PUSH.slope_max))


def _flick_braking(moved: Callable[[], float]) -> Callable[[], bool]:
    """When a flick brakes, from the block's push travel ``moved()`` read once a step: when,
    let go now, it would slide over the mark alone, or when a step more would take it over in
    the fingers (it then stops short, for another try)."""
    last = moved()

    def brake() -> bool:
        nonlocal last
        d = moved()
        step, last = d - last, d
        if step <= PUSH.flick_min_step:  # not yet moving along with the fingers
            return False
        slide = PUSH.flick_slide * (step * CONTROL_HZ) ** 2
        return d + slide > PUSH_MIN_DX + 0.001 or d + step + PUSH.flick_pad > PUSH_MIN_DX

    return brake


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
    back = p[0] - sign * (half_extent(m, block, 0) + 0.03)
    on_button = (np.linalg.norm(v.geom_pos("button_cap")[:2] - [back, p[1]])
                 < DESK.button_radius + HAND.finger_radius + 0.01)
    handle_bound = not rake_room(m, block) and cabinet_grasp(m, block, (0.0,)) is not None
    if (goal != p[0] and (on_button or abs(goal - p[0]) > PUSH.slide_max)) or handle_bound:
        # the fingers would come down on the button beside it, a long push would let it stray
        # off the desk, or the door's handle leaves no room to reach behind it: carry it over
        # the drawer, out from the cabinet
        yield from pick(m, block, lift=0.04)
        out = min(p[1], PICK.cabinet_near_y - 0.01)
        yield from m.move([v.tcp_pos()[0], out, v.tcp_pos()[2] + 0.02], None, speed=m.config.fine_speed, max_steps=40,
                          tol=0.01)  # straight out from the cabinet first
        yield from release_at(m, np.array([goal, out, p[2] + 0.004]), retreat=0.1)
        yield from m.grip(close=True)
    elif goal != p[0]:  # slide it sideways over the drawer
        yield from m.move([back, p[1], SAFE_Z - 0.05], top_down(1.5), max_steps=100, tol=0.01)
        yield from m.move([back, p[1], DESK.table_z + 0.015], top_down(1.5), speed=m.config.fine_speed, max_steps=50)
        yield from m.push([goal - sign * (half_extent(m, block, 0) + 0.01), p[1], DESK.table_z + 0.015], top_down(1.5),
                          max_steps=80)
        yield from m.move(v.tcp_pos() + [-sign * 0.02, 0.0, 0.12], max_steps=30, tol=0.015)
    p = v.block_pos(block)
    behind = p[1] + half_extent(m, block, 1) + 0.03
    if behind + HAND.half_width > GRASP.cabinet_front_y - 0.04:
        # a hand held straight behind a block at the back of the desk would strike the door
        # and its handle: rake it with the fingertips leaning in behind it instead
        yield from rake_forward(m, block, to_y=DESK.table_front_y - 0.03)
        return
    yield from m.move([p[0], behind, SAFE_Z - 0.05], rot, max_steps=100, tol=0.01)
    yield from m.move([p[0], behind, DESK.table_z + 0.015], rot, speed=m.config.fine_speed, max_steps=50)
    yield from m.push([p[0], DESK.table_front_y - 0.05, DESK.table_z + 0.015], rot, max_steps=80,
                      until=lambda: v.block_pos(block)[1] < DESK.table_front_y - 0.03)
    yield from m.move(v.tcp_pos() + [0.0, 0.03, 0.12], rot, max_steps=30, tol=0.015)
