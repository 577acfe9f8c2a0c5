"""Plans for the articulated parts: the sliding door, the drawer, the button and the lightbulb's
switch, and the door pushed aside, by an empty or a full hand, for a hand that must pass it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nvs_envs.experts.grasp import GRASP, closing_axis, half_extent
from nvs_envs.experts.motion import SAFE_Z, Actions, Motion, facing_forward, tilted_down, top_down
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.state import DRAWER, SLIDER


@dataclass(frozen=True)
class ArticulationParams:
    """Grips and heights for the door, the drawer handle and the switch lever."""

    switch_axis: tuple[float, float, float] = (0.0, 0.5, 0.8660254)  # unit: the way the lever swings up
    switch_on_tilt: float = 0.45  # rad the fingers lean toward +y when pushing the lever up
    switch_off_tilt: float = 0.7  # rad the fingers lean toward +y to reach the raised lever
    door_slack: float = 0.03  # m short of its end at which the door counts as fully moved
    door_clear_z: float = 0.66  # TCP height at which the open fingers pass over the door's top (0.627)
    door_settle: int = 4  # steps the hand holds the door still before letting go
    holding_clear_z: float = 0.70  # TCP height at which a held block passes over the door's top
    handle_nudge_z: float = 0.56  # TCP height nudging the handle with a full hand: its body clears the door's top
    handle_grip_offset: float = 0.006  # m in front of the door handle's centre line to grip it
    # rad the fingers gripping the drawer handle point below level: level, the arm stops 2 cm short of the handle in D
    # and B (the fingertips then hold only its front edge and, with action noise, slip)
    drawer_grip_down: float = 0.2


ART = ArticulationParams()


def clear_compartment(m: Motion) -> Actions:
    """Push a door left part-way (as a just-finished move_slider leaves it) to its end, so
    that the compartment it is moving away from is fully open."""
    v = m.view
    q, travel = v.joint(SLIDER), v.variant.slider_travel
    if q < travel / 2 and q > ART.door_slack:
        yield from slide_door(m, -1)
    elif q >= travel / 2 and q < travel - ART.door_slack:
        yield from slide_door(m, +1)


def _push_door_home(m: Motion, sign: int, pos: np.ndarray, rot: np.ndarray | None) -> Actions:
    """Push the hand from ``pos`` along x by what is left of the door's travel toward its end
    (``sign`` +1: q up, the door toward -x) until it gets there, then hold it still a moment
    so that it comes to rest."""
    v = m.view
    goal_q = v.variant.slider_travel if sign > 0 else 0.0
    left = abs(goal_q - v.joint(SLIDER))
    yield from m.push([pos[0] - sign * (left + 0.01), pos[1], pos[2]], rot, max_steps=90,
                      until=lambda: abs(v.joint(SLIDER) - goal_q) < ART.door_slack / 2)
    yield from m.hold(ART.door_settle)


def nudge_door_holding(m: Motion) -> Actions:
    """With a block held, push a part-way door to its end by the side of its handle with the
    block or a finger, whichever stands out further, the hand's body above the door."""
    v = m.view
    block = v.held_block()
    q, travel = v.joint(SLIDER), v.variant.slider_travel
    sign = 1 if q >= travel / 2 else -1  # +1: the door goes on toward -x
    closing = np.abs(closing_axis(float(v.target_euler()[2])))  # |closing axis| along x and y
    finger = v.gripper_width() / 2 + 0.01  # the outer face of a finger from the middle
    reach = [max(half_extent(m, block, a), finger * closing[a] + HAND.finger_half_width * closing[1 - a])
             for a in (0, 1)]
    h = v.geom_pos("slider_handle")
    x = h[0] + sign * (DESK.door_handle_half_width + reach[0] + 0.004)  # beside the handle, on the pushed side
    y = min(h[1], GRASP.cabinet_front_y - 0.006 - reach[1])  # the hand's front clear of the door's face
    yield from m.move([v.tcp_pos()[0], v.tcp_pos()[1], ART.holding_clear_z], None, max_steps=40, tol=0.015)
    yield from m.move(m.jitter([x + sign * 0.02, y, ART.holding_clear_z]), None, max_steps=100, tol=0.01)
    yield from m.move([x, y, ART.handle_nudge_z], None, speed=m.config.fine_speed, max_steps=50, tol=0.006)
    yield from _push_door_home(m, sign, np.array([x, y, ART.handle_nudge_z]), None)
    p = v.tcp_pos()
    yield from m.move([p[0] + sign * 0.02, p[1] - 0.03, ART.holding_clear_z], None, max_steps=40, tol=0.015)


def slide_door(m: Motion, sign: int) -> Actions:
    """move_slider_<left|right>: grip the door handle and slide it to its end (+q moves the door -x)."""
    v = m.view
    yield from m.lift_clear()
    yield from m.grip(close=False)
    h = v.geom_pos("slider_handle")
    rot = top_down(np.pi / 2)
    grip_z = h[2] - 0.01
    grip_y = h[1] - ART.handle_grip_offset  # the hand's back then clears the top of the door
    # over the handle above the door's top first: the open fingers, swept low along the
    # door, would knock the handle
    yield from m.move(m.jitter([h[0], grip_y, max(grip_z + 0.08, ART.door_clear_z)]), rot, max_steps=100, tol=0.01)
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
    rot = facing_forward(ART.drawer_grip_down)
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
            rot = tilted_down(np.pi / 2, ART.switch_on_tilt)
            start = lever + [0.0, -0.032 - 0.015, -0.008]
            yield from m.move(m.jitter([start[0], start[1] - 0.03, start[2] + 0.1]), rot, max_steps=100, tol=0.01)
            yield from m.move([start[0], start[1], start[2]], rot, speed=m.config.fine_speed, max_steps=50)
            yield from m.push(start + np.asarray(ART.switch_axis) * 0.12 + [0, 0.015, 0], rot, max_steps=70, until=done)
        else:  # fingertips leaning in under the cabinet top onto the lever's top, then down its rail
            rot = tilted_down(np.pi / 2, ART.switch_off_tilt)
            start = lever + [0.0, -0.012, 0.016 + 0.012]
            yield from m.move(m.jitter(start + [0.0, -0.07, 0.07]), rot, max_steps=100, tol=0.01)
            yield from m.move(start, rot, speed=m.config.fine_speed, max_steps=40)
            yield from m.push(start - np.asarray(ART.switch_axis) * 0.12, rot, max_steps=70, until=done)
        p = v.tcp_pos()
        yield from m.move([p[0], p[1] - 0.06, p[2] + 0.06], rot, max_steps=40, tol=0.015)
        if done():
            return
