"""Expert plans in start states that need their less common moves: a compartment block by the
wall, the door's edge or deep in (raked forward), far out or lying across; drawer blocks under
the desk edge, by a side wall or against the front wall; a part-way door in the way of a full
hand; a block under the door's handle; the button in a push's way (and the slanted push toward
the cabinet); a block raked out to be turned; a block stacked close in front of the door; a
block in a part-open drawer; a move held short of its pose; the drawer handle under action noise."""

from __future__ import annotations

import numpy as np

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.experts import DeskView, ExpertConfig, make_expert
from nvs_envs.experts import compartment, grasp, pick, place, push
from nvs_envs.experts.articulations import ART
from nvs_envs.experts.compartment import COMP
from nvs_envs.experts.grasp import GRASP
from nvs_envs.experts.motion import top_down
from nvs_envs.experts.pick import PICK
from nvs_envs.experts.place import PLACE
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import BLOCKS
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


def _run(env: DeskEnv, task: str, seed: int = 0, watch=None, config: ExpertConfig = ExpertConfig()) -> bool:
    """Run the expert of ``task`` until the task succeeds (True) or EP_LEN steps pass (False);
    either way no block may have left the desk (fallen below the drawer's floor)."""
    expert = make_expert(task, env, np.random.default_rng(seed), config)
    view = DeskView(env)
    done = False
    for _ in range(EP_LEN):
        *_, info = env.step(expert.act())
        if watch is not None:
            watch()
        if info["is_success"]:
            done = True
            break
    fallen = [b for b in BLOCKS if view.block_pos(b)[2] < DESK.drawer_floor_z]
    assert not fallen, f"{fallen} fell off the desk during {task}"
    return done


def test_hand_box_lies_along_the_closing_axis():
    lo, hi = grasp.hand_corners(top_down(np.pi / 2)).min(0), grasp.hand_corners(top_down(np.pi / 2)).max(0)
    assert np.isclose(hi[0] - lo[0], 2 * 0.104, atol=0.02)  # closing along x: long along x
    assert hi[1] - lo[1] < 0.1
    assert lo[2] > 0.07  # the hand body is above the fingertips


def test_footprint_of_a_block_along_a_line():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_red_block_slider")
    _start(env, "lift_red_block_slider", 0, "red_block", -0.25, 0.085, 0.0, slider=0.0)
    view = DeskView(env)
    motion = make_expert("lift_red_block_slider", env).motion
    p, hx = view.block_pos("red_block"), view.block_half_size("red_block")[0]
    lo, hi = grasp.footprint_x(motion, "red_block", float(p[1]))
    assert np.isclose(lo, p[0] - hx, atol=0.003) and np.isclose(hi, p[0] + hx, atol=0.003)
    assert grasp.footprint_x(motion, "red_block", float(p[1]) + 0.05) is None


def test_a_compartment_block_by_the_wall_is_pushed_clear_and_lifted():
    # The route is the point here: this start is the one that exercises the fingertip push along
    # x (centre_in_compartment); the slanted pinch could take the block too, and does on
    # mujoco 4.2, where the fingertips stall on the block after 1.2 cm of the push (one reason
    # the physics is pinned, see pyproject.toml).
    env = DeskEnv(scene="D", obs_mode="state", task="lift_red_block_slider")
    # door on the right: the left compartment is open, its wall at x = slider_x - travel; not
    # deep in (a block deep in is raked forward instead, see below)
    wall = env.sim.variant.slider_x - env.sim.variant.slider_travel
    _start(env, "lift_red_block_slider", 0, "red_block", wall + 0.065, 0.065, np.pi / 2, slider=0.0)
    view = DeskView(env)
    assert view.block_pos("red_block")[1] < COMP.deep_rake_from_y
    assert view.block_pos("red_block")[0] - wall < HAND.half_length  # no room for the hand
    assert _run(env, "lift_red_block_slider")
    assert view.block_pos("red_block")[0] - wall > HAND.half_length  # it was pushed out first


def test_a_compartment_block_by_the_wall_deep_in_is_raked_forward_and_lifted():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_red_block_slider")
    wall = env.sim.variant.slider_x - env.sim.variant.slider_travel
    _start(env, "lift_red_block_slider", 0, "red_block", wall + 0.065, 0.085, np.pi / 2, slider=0.0)
    view = DeskView(env)
    ys: list[float] = []
    assert _run(env, "lift_red_block_slider", watch=lambda: ys.append(float(view.block_pos("red_block")[1])))
    assert min(ys) < COMP.deep_rake_to_y + 0.01  # brought forward to the slanted pinch


def test_a_long_drawer_block_under_the_desk_edge_is_dragged_out_and_lifted():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_drawer")  # pink: the long block in D
    env.reset(seed=0, options={"task": "lift_pink_block_drawer"})
    view = DeskView(env)
    x = env.sim.variant.drawer_x
    _start(env, "lift_pink_block_drawer", 0, "pink_block", x, -0.27, 0.0, drawer=0.22)
    assert place.across_y_near_edge(make_expert("lift_pink_block_drawer", env).motion, "pink_block")
    ys = []
    assert _run(env, "lift_pink_block_drawer", watch=lambda: ys.append(view.block_pos("pink_block")[1]))
    assert min(ys) < PLACE.drawer_clear_y  # dragged toward the drawer's front before the grasp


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
    assert view.joint(SLIDER) > travel - ART.door_slack  # pushed home
    assert not any(set_down)


def test_a_long_block_lying_across_a_compartment_is_taken_with_a_slanted_pinch():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_slider")  # pink: the long block in D
    centre = env.sim.variant.slider_x - env.sim.variant.slider_travel / 2  # of the left compartment
    _start(env, "lift_pink_block_slider", 0, "pink_block", centre, 0.065, 0.0, slider=0.0)
    motion = make_expert("lift_pink_block_slider", env).motion
    assert grasp.width_along(motion, "pink_block", np.array([1.0, 0.0])) > GRASP.grasp_max_width  # too wide across x
    assert compartment.slanted_compartment_grasp(motion, "pink_block") is not None
    assert _run(env, "lift_pink_block_slider")


def test_a_block_by_the_door_edge_with_no_room_to_push_is_taken_with_a_slanted_pinch():
    env = DeskEnv(scene="C", obs_mode="state", task="lift_blue_block_slider")  # blue: the small block in C
    edge = env.sim.variant.slider_x  # door on the right: the left compartment is open up to here
    _start(env, "lift_blue_block_slider", 0, "blue_block", edge - 0.053, 0.065, 0.3, slider=0.0)
    motion = make_expert("lift_blue_block_slider", env).motion
    assert not compartment.straddled(motion, "blue_block")  # a hand closing along x does not fit around it
    rot, _, _ = compartment.slanted_compartment_grasp(motion, "blue_block")
    assert abs(rot[1, 1]) > 0.9  # the fingers close along y (the TCP's y axis)
    assert _run(env, "lift_blue_block_slider")


def test_a_leashed_move_keeps_the_target_near_the_hand():
    lags = {}
    for leash in (None, 0.02):
        env = DeskEnv(scene="C", obs_mode="state", task="lift_blue_block_slider")
        env.reset(seed=0)
        motion = make_expert("lift_blue_block_slider", env).motion
        view, worst = motion.view, 0.0
        for action in motion.move([-0.05, 0.06, 0.6], top_down(np.pi / 2), max_steps=80, leash=leash):
            env.step(action)
            worst = max(worst, float(np.linalg.norm(view.target_pos() - view.tcp_pos())))
        lags[leash] = worst
    assert lags[None] > 0.05  # a free target runs well ahead of the stretched-out arm
    assert lags[0.02] < 0.02 + 0.025  # at most one step (1.6 cm) beyond the leash


def test_a_halting_move_held_short_of_its_pose_gives_up_soon_after_its_target_arrives():
    steps = {}
    for halt in (False, True):
        env = DeskEnv(scene="D", obs_mode="state", task="lift_red_block_table")
        env.reset(seed=0)
        motion = make_expert("lift_red_block_table", env).motion
        view, steps[halt] = motion.view, 0
        # 3 cm into the work surface: the fingertips come to rest on it, the pose out of reach
        for action in motion.move([0.2, -0.12, DESK.table_z - 0.03], top_down(np.pi / 2), max_steps=200, halt=halt):
            env.step(action)
            steps[halt] += 1
        assert "table" in env.sim.contacts()["robot"]
        # a pose within reach is still reached within the tolerance
        for action in motion.move([0.1, -0.1, 0.6], top_down(np.pi / 2), max_steps=200, halt=halt):
            env.step(action)
        assert np.linalg.norm(view.tcp_pos() - [0.1, -0.1, 0.6]) < 0.006
    assert steps[False] == 200  # waits out every step it is given
    assert steps[True] < 100  # the target arrives within about 55 steps, and 5 still steps end it


def test_a_noisy_expert_opens_the_drawer_gripping_its_handle_with_the_fingers_pointing_down():
    # in D the arm stops 2 cm short of the handle with the fingers level, and with DART-style
    # action noise they slipped off its front edge in half the starts (4 of these 6)
    env = DeskEnv(scene="D", obs_mode="state", task="open_drawer")
    opened = 0
    for seed in range(6):
        env.reset(seed=seed)
        opened += _run(env, "open_drawer", seed, config=ExpertConfig.noisy(0.5))
    assert opened == 6


def test_a_drawer_grasp_stands_off_the_side_wall():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_drawer")  # pink: the long block in D
    x = env.sim.variant.drawer_x + 0.16  # its side 3 cm from the drawer's right wall
    _start(env, "lift_pink_block_drawer", 0, "pink_block", x, -0.3, np.pi / 2, drawer=0.22)
    motion = make_expert("lift_pink_block_drawer", env).motion
    shift = grasp.drawer_shift(motion, "pink_block", grasp.grasp_yaws(motion, "pink_block"))
    assert shift[0] < -0.005  # away from the wall, along x (the closing axis)
    drawer = []
    assert _run(env, "lift_pink_block_drawer", watch=lambda: drawer.append(motion.view.joint(DRAWER)))
    assert min(drawer) > 0.2  # no finger came down on the wall and pushed the drawer in


def test_a_block_under_the_door_handle_is_drawn_out_before_it_is_turned():
    env = DeskEnv(scene="A", obs_mode="state", task="rotate_pink_block_right")  # pink: the small block in A
    env.reset(seed=0, options={"task": "rotate_pink_block_right"})
    handle = DeskView(env).geom_pos("slider_handle")
    _start(env, "rotate_pink_block_right", 0, "pink_block", handle[0], -0.033, -0.7, slider=0.0)
    view = DeskView(env)
    start = view.block_pos("pink_block")
    assert start[1] + 0.02 > GRASP.handle_front_y  # partly under the handle's bar
    assert _run(env, "rotate_pink_block_right")
    assert np.linalg.norm(view.block_pos("pink_block")[:2] - start[:2]) < 0.1  # the task's limit


def test_a_push_slants_past_the_button():
    env = DeskEnv(scene="C", obs_mode="state", task="push_red_block_left")  # red: the long block in C
    env.reset(seed=0, options={"task": "push_red_block_left"})
    button = DeskView(env).geom_pos("button_cap")
    _start(env, "push_red_block_left", 0, "red_block", button[0] + 0.13, button[1] + 0.022, 0.0)
    motion = make_expert("push_red_block_left", env).motion
    assert push.button_slope(motion, "red_block", -1) > 0.1  # passes on the cabinet side of the cap
    led = motion.view.led()
    assert _run(env, "push_red_block_left")
    assert motion.view.led() == led  # the cap was not pressed


def test_a_push_slanting_toward_the_cabinet_leans_the_hand_for_where_it_ends():
    env = DeskEnv(scene="C", obs_mode="state", task="push_red_block_left")
    env.reset(seed=0, options={"task": "push_red_block_left"})
    button = DeskView(env).geom_pos("button_cap")
    # 1 cm in front of the cap's line: the push line runs 9 cm toward the cabinet, the hand's
    # back edge to the door's handle
    _start(env, "push_red_block_left", 11, "red_block", button[0] + 0.126, button[1] - 0.011, np.deg2rad(12.0))
    motion = make_expert("push_red_block_left", env).motion
    assert push.button_slope(motion, "red_block", -1) > 0.5
    assert _run(env, "push_red_block_left", seed=11)


def test_a_long_block_raked_from_the_handle_comes_out_far_enough_for_the_hand():
    env = DeskEnv(scene="B", obs_mode="state", task="lift_blue_block_table")  # blue: the long block in B
    travel = env.sim.variant.slider_travel
    env.reset(seed=0, options={"task": "lift_blue_block_table"})
    _start(env, "lift_blue_block_table", 12, "blue_block", -0.019, -0.0565, -3.014, slider=travel)
    view = DeskView(env)
    motion = make_expert("lift_blue_block_table", env).motion
    yaw = grasp.grasp_yaws(motion, "blue_block")
    assert not grasp.hand_clear(motion, "blue_block", yaw)  # taken across its short side, the hand reaches the handle
    assert grasp.clear_y(motion, "blue_block", yaw) < PICK.rake_to_y  # ... even from the usual rake's end
    lowest = []
    assert _run(env, "lift_blue_block_table", watch=lambda: lowest.append(view.block_pos("blue_block")[1]))
    assert min(lowest) < PICK.rake_to_y - 0.02  # raked out further


def test_a_long_drawer_block_against_the_front_wall_is_taken_along_its_length():
    env = DeskEnv(scene="C", obs_mode="state", task="lift_red_block_drawer")  # red: the long block in C
    env.reset(seed=0, options={"task": "lift_red_block_drawer"})
    front = DeskView(env).geom_pos("drawer_handle")[1] + DESK.drawer_inner_from_handle
    # lying along x, 8 mm off the front wall: no finger fits between them
    _start(env, "lift_red_block_drawer", 0, "red_block", env.sim.variant.drawer_x, front + 0.028, 0.05, drawer=0.22)
    motion = make_expert("lift_red_block_drawer", env).motion
    closing = grasp.closing_axis(grasp.grasp_yaws(motion, "red_block"))
    assert abs(closing[0]) > 0.95  # along the block's length (x), not across it
    assert _run(env, "lift_red_block_drawer")


def test_a_block_raked_to_be_turned_is_not_pulled_over():
    env = DeskEnv(scene="D", obs_mode="state", task="rotate_pink_block_left")  # pink: the long block in D
    # lying nearly along x close in front of the door: raked out, the fingertip rode up its
    # back edge and rolled it a quarter turn about its length
    _start(env, "rotate_pink_block_left", 16, "pink_block", 0.245, -0.074, np.deg2rad(160.0), slider=0.28)
    view = DeskView(env)
    ups = []  # how near the vertical the block's most upright axis stays
    assert _run(env, "rotate_pink_block_left", seed=16,
                watch=lambda: ups.append(np.abs(view.block_mat("pink_block")[2]).max()))
    assert min(ups) > np.cos(0.5)


def test_a_block_raked_to_be_turned_is_carried_back_toward_where_it_lay():
    env = DeskEnv(scene="B", obs_mode="state", task="rotate_red_block_right")
    # a cube close in front of the door's left end, raked out past the handle's reach: set
    # down there, it lay 10 cm from where it began, at the task's limit however well turned
    _start(env, "rotate_red_block_right", 4, "red_block", -0.239, -0.034, np.deg2rad(149.0), slider=0.304)
    view = DeskView(env)
    start = view.block_pos("red_block")
    assert _run(env, "rotate_red_block_right", seed=4)
    assert np.linalg.norm(view.block_pos("red_block") - start) < PICK.rotate_away + 0.01


def test_a_far_slanted_pinch_is_steered_without_the_reach_lean_where_the_arm_reaches_it():
    env = DeskEnv(scene="C", obs_mode="state", task="lift_red_block_slider")  # red: the long block in C
    # lying nearly along x in the far (right) compartment: the reach lean would tilt the pinch
    # 29 degrees, past the block's height
    _start(env, "lift_red_block_slider", 18, "red_block", 0.202, 0.059, np.deg2rad(161.0), slider=0.24)
    motion = make_expert("lift_red_block_slider", env).motion
    rot, tcp, reach = compartment.slanted_compartment_grasp(motion, "red_block")
    assert not reach and np.degrees(np.arccos(-rot[2, 2])) < 25.0
    assert _run(env, "lift_red_block_slider", seed=18)


def test_a_grasp_deep_in_a_compartment_leans_the_wrist_off_the_top_plate():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_red_block_slider")
    env.reset(seed=26)  # the red block 11 cm in: a level hand there strikes the top plate with its wrist
    motion = make_expert("lift_red_block_slider", env).motion
    p = motion.view.block_pos("red_block")
    assert p[1] > 0.11
    grasp = np.array([compartment.compartment_grasp_x(motion, "red_block"), p[1], p[2] + 0.004])
    assert compartment.compartment_grasp_hand(motion, np.pi / 2, grasp)[2, 2] > -0.99  # leaning toward +y
    assert _run(env, "lift_red_block_slider", seed=26)


def test_a_held_up_hand_counts_as_stalled_and_a_moving_one_does_not():
    class View:
        def __init__(self):
            self.tcp, self.target = np.zeros(3), np.array([0.0, 0.05, 0.0])

        def tcp_pos(self):
            return self.tcp.copy()

        def target_pos(self):
            return self.target.copy()

    class Hand:
        view = View()

    hand = Hand()
    stalled = pick.stalled(hand, steps=5)
    assert not any(stalled() for _ in range(4))  # not yet 5 steps watched
    assert stalled()  # 5 steps without moving, 5 cm short of its target
    moving = pick.stalled(hand, steps=5)
    for i in range(8):
        hand.view.tcp = np.array([0.0, 0.002 * i, 0.0])
        assert not moving()
    hand.view.target = hand.view.tcp.copy()  # arrived: still, but not held up
    arrived = pick.stalled(hand, steps=5)
    assert not any(arrived() for _ in range(6))


def test_a_block_deep_by_the_door_edge_is_raked_forward_then_lifted():
    env = DeskEnv(scene="C", obs_mode="state", task="lift_blue_block_slider")  # blue: the small block in C
    # door on the right: the left compartment is open up to the door's edge at x = slider_x;
    # 10 cm in and 1.5 cm from that edge, no push along x, no grasp closing along x and no
    # slanted pinch fits
    _start(env, "lift_blue_block_slider", 0, "blue_block", env.sim.variant.slider_x - 0.035, 0.10, 0.3, slider=0.0)
    view = DeskView(env)
    motion = make_expert("lift_blue_block_slider", env).motion
    assert not compartment.straddled(motion, "blue_block")
    assert compartment.slanted_compartment_grasp(motion, "blue_block") is None
    rot, tcp = compartment.deep_rake_pose(motion, "blue_block")
    assert tcp[1] > view.block_pos("blue_block")[1] and grasp.off_cabinet(motion, rot, tcp)
    ys: list[float] = []
    assert _run(env, "lift_blue_block_slider", watch=lambda: ys.append(float(view.block_pos("blue_block")[1])))
    assert min(ys) < COMP.deep_rake_to_y + 0.005  # it was raked forward first


def test_no_deep_rake_where_the_fingertips_find_no_room_behind_the_block():
    env = DeskEnv(scene="C", obs_mode="state", task="lift_blue_block_slider")
    x = env.sim.variant.slider_x - 0.035
    _start(env, "lift_blue_block_slider", 0, "blue_block", x, 0.10, 0.0, slider=0.0)
    motion = make_expert("lift_blue_block_slider", env).motion
    assert compartment.deep_rake_pose(motion, "blue_block") is not None  # 4 cm from the back wall
    _start(env, "lift_blue_block_slider", 0, "blue_block", x, 0.125, 0.0, slider=0.0)
    motion = make_expert("lift_blue_block_slider", env).motion
    assert compartment.deep_rake_pose(motion, "blue_block") is None  # 1.5 cm: the fingertips would land on its top


def test_a_block_is_stacked_with_a_leaning_hand_close_in_front_of_the_door():
    env = DeskEnv(scene="B", obs_mode="state", task="stack_block")
    env.reset(seed=9)  # the base lies 7.5 cm in front of the door: a top-down hand strikes it
    motion = make_expert("stack_block", env).motion
    base = "blue_block"
    assert motion.view.held_block() == "pink_block" and motion.view.block_pos(base)[1] > -0.08
    assert not grasp.hand_clear(motion, base, grasp.grasp_yaws(motion, base))
    assert _run(env, "stack_block", seed=9)


def test_a_block_in_a_part_open_drawer_is_lifted_after_the_drawer_is_opened_fully():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_drawer")
    env.reset(seed=0)
    # as a just-finished open_drawer leaves it: 12.5 cm out, the block close under the desk edge
    scene = env.sim.scene_obs().copy()
    scene[DRAWER] -= 0.095
    scene[block_slice("pink_block").start + 1] += 0.095
    env.reset(options={"task": "lift_pink_block_drawer", "scene_obs": scene})
    view = DeskView(env)
    assert view.joint(DRAWER) < PLACE.drawer_full_open
    assert _run(env, "lift_pink_block_drawer")
    assert view.joint(DRAWER) > PLACE.drawer_full_open


def test_a_long_block_turned_against_the_back_wall_is_dragged_out_by_its_front_end_and_lifted():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_slider")  # pink: the long block in D
    # turned 26 deg, 10.5 cm in: one back corner all but touches the back wall, so no rake
    # behind its middle, no grasp closing along x and no slanted pinch fits
    _start(env, "lift_pink_block_slider", 0, "pink_block", -0.30, 0.105, 0.45, slider=0.0)
    view = DeskView(env)
    motion = make_expert("lift_pink_block_slider", env).motion
    assert not compartment.straddled(motion, "pink_block")
    assert compartment.slanted_compartment_grasp(motion, "pink_block") is None
    assert compartment.deep_rake_pose(motion, "pink_block") is None
    _, tcp = compartment.deep_rake_pose(motion, "pink_block", anywhere=True)
    assert tcp[0] < view.block_pos("pink_block")[0] - 0.02  # behind its front (left) end
    ys: list[float] = []
    assert _run(env, "lift_pink_block_slider", watch=lambda: ys.append(float(view.block_pos("pink_block")[1])))
    assert min(ys) < DESK.shelf_front_y - 0.05  # it was dragged out onto the work surface first


def test_a_wide_block_taken_off_its_middle_in_a_compartment_is_risen_past_the_lift_mark():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_slider")  # pink: the long block in D
    # lying along x, 10 cm into the open compartment, too long for the open fingers: they
    # square it up only in part and it hangs tilted; risen 4 cm it had not climbed the task's
    # 3 cm, and slipped out as the hand backed out
    _start(env, "lift_pink_block_slider", 166, "pink_block", -0.245, 0.099, np.deg2rad(3.0), slider=0.0)
    assert _run(env, "lift_pink_block_slider", seed=166)


def test_a_smaller_block_deep_in_and_far_from_where_the_hand_fits_is_raked_forward_not_pushed():
    env = DeskEnv(scene="C", obs_mode="state", task="lift_pink_block_slider")  # pink: the middle block in C
    # 6.5 cm from the outer wall, 10 cm in: C's 24 cm compartment leaves a hand closing along
    # x a 2 cm band, 4.5 cm away; pushed there along x, the block was not taken in time
    _start(env, "lift_pink_block_slider", 55, "pink_block", -0.115, 0.102, np.deg2rad(-11.6), slider=0.0)
    view = DeskView(env)
    x0 = float(view.block_pos("pink_block")[0])
    track: list[np.ndarray] = []
    assert _run(env, "lift_pink_block_slider", seed=55, watch=lambda: track.append(view.block_pos("pink_block")))
    forward = next(p for p in track if p[1] < COMP.deep_rake_from_y)  # raked forward ...
    assert abs(forward[0] - x0) < 0.03  # ... before any push along x


def test_a_slanted_pinch_never_lands_an_open_finger_on_the_block():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_slider")
    # the long block along y (turned 2 deg off it), 8 cm from the divider: a hand closing
    # along x fits the compartment only 2.5 cm off its middle, where a finger comes down on it
    divider = env.sim.variant.slider_x
    _start(env, "lift_pink_block_slider", 0, "pink_block", divider - 0.082, 0.113, 1.6, slider=0.0)
    motion = make_expert("lift_pink_block_slider", env).motion
    p = DeskView(env).block_pos("pink_block")
    rot = top_down(np.pi / 2)  # closing along x
    low = np.array([p[0], p[1], p[2]])
    assert not compartment.open_finger_on(motion, "pink_block", rot, low)  # 4 cm wide: the fingers pass beside it
    assert compartment.open_finger_on(motion, "pink_block", rot, low - [0.025, 0.0, 0.0])
    assert not compartment.open_finger_on(motion, "pink_block", rot, low + [0.025, 0.0, 0.06])  # above its top
    assert compartment.slanted_compartment_grasp(motion, "pink_block") is None


def test_a_push_toward_the_desk_edge_with_little_room_past_the_mark_keeps_the_block_on_the_desk():
    env = DeskEnv(scene="B", obs_mode="state", task="push_blue_block_left")  # blue: the long block in B
    # 11 cm from the desk's left edge: a flick would slide it off, past the 10 cm mark
    _start(env, "push_blue_block_left", 0, "blue_block", -0.33, -0.08, 0.3)
    view = DeskView(env)
    expert = make_expert("push_blue_block_left", env, np.random.default_rng(0))
    done = None
    for t in range(EP_LEN):
        *_, info = env.step(expert.act())
        done = t if done is None and info["is_success"] else done
        if done is not None and t > done + 20:  # the hand stopped and drew back
            break
    assert done is not None
    p = view.block_pos("blue_block")
    assert p[2] > DESK.table_z and p[0] > -DESK.table_half_x  # still on the desk


def test_the_long_block_along_y_by_the_divider_is_dragged_out_and_lifted():
    env = DeskEnv(scene="D", obs_mode="state", task="lift_pink_block_slider")
    # along y 6.5 cm from the divider: no room to push it along x, no grasp closing along x
    # fits around it and none closes across its 8 cm length
    _start(env, "lift_pink_block_slider", 0, "pink_block", env.sim.variant.slider_x - 0.065, 0.058, 1.75, slider=0.0)
    view = DeskView(env)
    motion = make_expert("lift_pink_block_slider", env).motion
    assert not compartment.straddled(motion, "pink_block")
    assert compartment.slanted_compartment_grasp(motion, "pink_block") is None
    ys: list[float] = []
    assert _run(env, "lift_pink_block_slider", watch=lambda: ys.append(float(view.block_pos("pink_block")[1])))
    assert min(ys) < DESK.shelf_front_y - 0.05  # taken out on the work surface
