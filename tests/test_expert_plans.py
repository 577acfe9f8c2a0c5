"""Expert plans in start states that need their less common moves: a compartment block by the
wall, a long drawer block under the desk edge, a part-way door in the way of a full hand."""

from __future__ import annotations

import numpy as np

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.experts import DeskView, make_expert
from nvs_envs.experts import plans
from nvs_envs.experts.motion import top_down
from nvs_envs.state import DRAWER, SLIDER, block_slice


def _start(env: DeskEnv, task: str, seed: int, block: str, x: float, y: float, yaw: float, **joints: float):
    """Reset for ``task`` from seed ``seed``, then move ``block`` to (x, y, yaw) and set joints."""
    env.reset(seed=seed, options={"task": task})
    scene = env.sim.scene_obs().copy()
    rows = block_slice(block)
    scene[rows.start:rows.start + 2] = (x, y)
    scene[rows.start + 5] = yaw
    for index, value in joints.items():
        scene[{"slider": SLIDER, "drawer": DRAWER}[index]] = value
    env.reset(options={"task": task, "scene_obs": scene})


def _run(env: DeskEnv, task: str, seed: int = 0, watch=None) -> bool:
    expert = make_expert(task, env, np.random.default_rng(seed))
    for _ in range(EP_LEN):
        *_, info = env.step(expert.act())
        if watch is not None:
            watch()
        if info["is_success"]:
            return True
    return False


def test_hand_box_lies_along_the_closing_axis():
    lo, hi = plans._hand_corners(top_down(np.pi / 2)).min(0), plans._hand_corners(top_down(np.pi / 2)).max(0)
    assert np.isclose(hi[0] - lo[0], 2 * 0.104, atol=0.02)  # closing along x: long along x
    assert hi[1] - lo[1] < 0.1
    assert lo[2] > 0.07  # the hand body is above the fingertips


def test_footprint_of_a_block_along_a_line():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_red_block_slider")
    _start(env, "lift_red_block_slider", 0, "red_block", -0.25, 0.085, 0.0, slider=0.0)
    view = DeskView(env)
    motion = make_expert("lift_red_block_slider", env).motion
    p, hx = view.block_pos("red_block"), view.block_half_size("red_block")[0]
    lo, hi = plans._footprint_x(motion, "red_block", float(p[1]))
    assert np.isclose(lo, p[0] - hx, atol=0.003) and np.isclose(hi, p[0] + hx, atol=0.003)
    assert plans._footprint_x(motion, "red_block", float(p[1]) + 0.05) is None


def test_a_compartment_block_by_the_wall_is_pushed_clear_and_lifted():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_red_block_slider")
    # door on the right: the left compartment is open, its wall at x = slider_x - travel
    wall = env.sim.variant.slider_x - env.sim.variant.slider_travel
    _start(env, "lift_red_block_slider", 0, "red_block", wall + 0.065, 0.085, np.pi / 2, slider=0.0)
    view = DeskView(env)
    assert view.block_pos("red_block")[0] - wall < plans.HAND_HALF_LENGTH  # no room for the hand
    assert _run(env, "lift_red_block_slider")
    assert view.block_pos("red_block")[0] - wall > plans.HAND_HALF_LENGTH  # it was pushed out first


def test_a_long_drawer_block_under_the_desk_edge_is_dragged_out_and_lifted():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_drawer")  # pink: the long block in D
    env.reset(seed=0, options={"task": "lift_pink_block_drawer"})
    view = DeskView(env)
    x = env.sim.variant.drawer_x
    _start(env, "lift_pink_block_drawer", 0, "pink_block", x, -0.27, 0.0, drawer=0.22)
    assert plans._across_y_near_edge(make_expert("lift_pink_block_drawer", env).motion, "pink_block")
    ys = []
    assert _run(env, "lift_pink_block_drawer", watch=lambda: ys.append(view.block_pos("pink_block")[1]))
    assert min(ys) < plans.DRAWER_CLEAR_Y  # dragged toward the drawer's front before the grasp


def test_a_part_way_door_is_nudged_home_with_the_block_still_held():
    env = DeskEnv(scene="D", obs_mode="state")  # not bound to one task: two run back to back
    travel = env.sim.variant.slider_travel
    # door left of the middle, short of its end: the right compartment is too narrow for the hand
    _start(env, "lift_red_block_table", 1, "red_block", 0.12, -0.1, 0.0, slider=travel - 0.07)
    view = DeskView(env)
    assert _run(env, "lift_red_block_table")
    assert view.held_block() == "red_block"
    env.reset(options={"task": "place_in_slider", "sim_state": env.get_state()})  # the next task, same state
    set_down = []  # resting on the work surface in front of the cabinet (not going in)

    def watch() -> None:
        set_down.append("table" in view.snapshot().contacts["red_block"] and view.block_pos("red_block")[1] < -0.02)

    assert _run(env, "place_in_slider", watch=watch)
    assert view.joint(SLIDER) > travel - plans.DOOR_SLACK  # pushed home
    assert not any(set_down)


def test_a_long_block_lying_across_a_compartment_is_taken_with_a_slanted_pinch():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_slider")  # pink: the long block in D
    centre = env.sim.variant.slider_x - env.sim.variant.slider_travel / 2  # of the left compartment
    _start(env, "lift_pink_block_slider", 0, "pink_block", centre, 0.065, 0.0, slider=0.0)
    motion = make_expert("lift_pink_block_slider", env).motion
    assert plans._width_along(motion, "pink_block", np.array([1.0, 0.0])) > plans.GRASP_MAX_WIDTH  # too wide across x
    assert plans._slanted_compartment_grasp(motion, "pink_block") is not None
    assert _run(env, "lift_pink_block_slider")
