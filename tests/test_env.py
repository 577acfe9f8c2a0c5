"""The Gymnasium envs: API conformance, determinism, bad input, state round trips."""

from __future__ import annotations

import importlib
import pickle
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nvs_envs
from nvs_envs.errors import InvalidActionError, InvalidStateError
from nvs_envs.rotations import mat_to_euler
from nvs_envs.tasks import TASK_NAMES


def test_every_task_has_an_id():
    ids = nvs_envs.env_ids()
    assert len(ids) == 35 and len(set(ids)) == 35
    assert "nvs_envs/OpenDrawer-v0" in ids
    for env_id in ids:
        assert env_id in gym.registry


@pytest.mark.parametrize("env_id", nvs_envs.env_ids())
def test_gymnasium_check_env(env_id):
    env = gym.make(env_id, obs_mode="rgb")
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("env_id", nvs_envs.env_ids())
def test_sb3_check_env(env_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, obs_mode="state", language=False) if env_id.endswith("Desk-v0") else gym.make(
        env_id, obs_mode="state")
    sb3_checker.check_env(env.unwrapped, warn=False)
    env.close()


def test_observation_layout_and_cameras():
    env = gym.make("nvs_envs/Desk-v0", obs_mode="rgbd")
    obs, info = env.reset(seed=3)
    assert obs["rgb_static"].shape == (200, 200, 3) and obs["rgb_static"].dtype == np.uint8
    assert obs["rgb_gripper"].shape == (84, 84, 3)
    assert obs["depth_static"].dtype == np.float32 and obs["depth_gripper"].shape == (84, 84)
    assert 0.5 < float(np.median(obs["depth_static"])) < 10.0  # the desk is ~4.5 m from the static camera
    assert float(obs["depth_gripper"].max()) <= 2.0
    assert info["task"] in TASK_NAMES and isinstance(obs["instruction"], str) and obs["instruction"]
    u = env.unwrapped
    for name in ("static", "gripper"):
        cam = u.camera_info(name)
        assert cam.K.shape == (3, 3) and cam.cam_to_world.shape == (4, 4)
        np.testing.assert_allclose(cam.cam_to_world[:3, :3] @ cam.cam_to_world[:3, :3].T, np.eye(3), atol=1e-9)
    static = u.camera_info("static")
    np.testing.assert_allclose(static.cam_to_world[:3, 3], (2.8715, -2.1666, 2.5552), atol=1e-6)
    # an extra camera at the static pose renders the same picture
    rgb, depth = u.render_pose(static.cam_to_world, static.fovy, 200, 200, depth=True, far=10.0)
    assert np.abs(rgb.astype(int) - obs["rgb_static"].astype(int)).mean() < 1.0
    with pytest.raises(ValueError, match="unknown camera"):
        u.camera_info("top")
    env.close()


def _rollout(seed: int, steps: int, obs_mode: str = "rgb"):
    env = gym.make("nvs_envs/Desk-v0", obs_mode=obs_mode, max_episode_steps=None)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        obs, *_ = env.step(rng.uniform(-1, 1, 7))
        out.append(obs)
    env.close()
    return out


def test_same_seed_same_observations_300_steps():
    a, b = _rollout(7, 300), _rollout(7, 300)
    for oa, ob in zip(a, b):
        for key in oa:
            if isinstance(oa[key], str):
                assert oa[key] == ob[key]
            else:
                np.testing.assert_array_equal(oa[key], ob[key])


def test_different_seeds_differ():
    a, b = _rollout(1, 0, "state"), _rollout(2, 0, "state")
    assert not np.array_equal(a[0]["scene_obs"], b[0]["scene_obs"])


@pytest.mark.parametrize("bad, match", [
    (np.array([0, 0, 0, np.nan, 0, 0, 1.0]), "NaN"),
    (np.array([0, 0, np.inf, 0, 0, 0, 1.0]), "NaN or inf"),
    (np.zeros(6), "shape"),
    (np.zeros((7, 1)), "shape"),
    (np.array(["a"] * 7), "dtype"),
    (np.zeros(7, dtype=bool), "dtype"),
])
def test_bad_actions_raise_and_leave_state_unchanged(bad, match):
    env = gym.make("nvs_envs/Desk-v0", obs_mode="state")
    env.reset(seed=0)
    before = env.unwrapped.get_state().physics.copy()
    with pytest.raises(InvalidActionError, match=match):
        env.step(bad)
    np.testing.assert_array_equal(env.unwrapped.get_state().physics, before)
    env.close()


def test_out_of_range_actions_are_clipped():
    env = gym.make("nvs_envs/Desk-v0", obs_mode="state")
    env.reset(seed=0)
    state = env.unwrapped.get_state()
    env.step(np.array([5.0, 0, 0, 0, 0, 0, 1]))
    clipped = env.unwrapped.sim.controller.target_pos.copy()
    env.unwrapped.set_state(state)
    env.step(np.array([1.0, 0, 0, 0, 0, 0, 1]))
    np.testing.assert_allclose(env.unwrapped.sim.controller.target_pos, clipped)
    np.testing.assert_allclose(clipped - state.target_pos, [0.02, 0, 0])
    env.close()


def test_bad_kwargs_and_options():
    with pytest.raises(ValueError, match="valid scenes: A, B, C, D"):
        gym.make("nvs_envs/Desk-v0", scene="E")
    with pytest.raises(ValueError, match="obs_mode"):
        gym.make("nvs_envs/Desk-v0", obs_mode="depth")
    with pytest.raises(ValueError, match="open_drawer"):
        gym.make("nvs_envs/Desk-v0", task="open_the_fridge")
    env = gym.make("nvs_envs/Desk-v0", obs_mode="state")
    with pytest.raises(ValueError, match="valid: robot_obs, scene_obs, task, sim_state"):
        env.reset(options={"robotobs": np.zeros(15)})
    with pytest.raises(InvalidStateError, match=r"scene_obs must have shape \(24,\)"):
        env.reset(options={"scene_obs": np.zeros(23)})
    with pytest.raises(InvalidStateError, match=r"robot_obs must have shape \(15,\)"):
        env.reset(options={"robot_obs": np.zeros(16), "scene_obs": np.zeros(24)})
    env.close()


def test_reset_from_state_vectors_round_trip():
    env = gym.make("nvs_envs/Desk-v0", obs_mode="state")
    obs, _ = env.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(40):
        obs, *_ = env.step(rng.uniform(-1, 1, 7))
    for _ in range(30):  # come to rest so the restored state is a rest state too
        obs, *_ = env.step(np.array([0, 0, 0, 0, 0, 0, obs["robot_obs"][14]]))
    robot_obs, scene_obs = obs["robot_obs"].astype(float), obs["scene_obs"].astype(float)
    obs2, _ = env.reset(options={"robot_obs": robot_obs, "scene_obs": scene_obs})
    np.testing.assert_allclose(obs2["scene_obs"], scene_obs, atol=1e-5)
    np.testing.assert_allclose(obs2["robot_obs"][7:14], robot_obs[7:14], atol=1e-5)
    np.testing.assert_allclose(obs2["robot_obs"][:6], robot_obs[:6], atol=2e-3)
    env.close()


def test_full_state_restore_is_exact():
    env = gym.make("nvs_envs/Desk-v0", obs_mode="state")
    env.reset(seed=11)
    rng = np.random.default_rng(1)
    for _ in range(20):
        env.step(rng.uniform(-1, 1, 7))
    state = env.unwrapped.get_state()
    actions = rng.uniform(-1, 1, (30, 7))
    first = [env.step(a)[0]["scene_obs"] for a in actions]
    env.unwrapped.set_state(state)
    second = [env.step(a)[0]["scene_obs"] for a in actions]
    np.testing.assert_array_equal(np.array(first), np.array(second))
    env.close()


def test_single_task_env_starts_feasible_and_terminates_on_success():
    from nvs_envs.tasks import feasible_tasks, symbolic_state

    for task in ("close_drawer", "place_in_slider", "unstack_block", "lift_red_block_drawer", "turn_off_led"):
        env = gym.make(nvs_envs.task_env_id(task), obs_mode="state")
        env.reset(seed=2)
        u = env.unwrapped
        assert task in feasible_tasks(symbolic_state(u.sim.snapshot(), u.sim.variant)), task
        env.close()
    # open_drawer by driving the drawer joint directly: success -> terminated, reward 1
    env = gym.make("nvs_envs/OpenDrawer-v0", obs_mode="state")
    obs, _ = env.reset(seed=0)
    scene = obs["scene_obs"].astype(float)
    scene[1] = 0.0
    env.reset(options={"scene_obs": scene})
    u = env.unwrapped
    u.sim.data.qpos[u.sim.art_qpos[1]] = 0.2
    _, reward, terminated, _, info = env.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
    assert info["is_success"] and terminated and reward == 1.0
    env.close()


def test_a_stack_that_settles_off_its_base_is_drawn_again():
    from nvs_envs.tasks import feasible_tasks, symbolic_state

    # in C the long red block, stacked on a small base near the cabinet, can overhang onto
    # the door (seed 7) or land with its base on a table block (seeds 11, 17)
    env = gym.make(nvs_envs.task_env_id("unstack_block"), obs_mode="state", scene="C")
    u = env.unwrapped
    for seed in range(20):
        env.reset(seed=seed)
        assert "unstack_block" in feasible_tasks(symbolic_state(u.sim.snapshot(), u.sim.variant)), seed
    env.close()


def test_shaped_reward_is_dense():
    env = gym.make("nvs_envs/OpenDrawer-v0", obs_mode="state", reward="shaped")
    env.reset(seed=0)
    rewards = {env.step(np.array([0, 0, -1, 0, 0, 0, 1.0]))[1] for _ in range(5)}
    assert len(rewards) > 1 and all(r < 1.0 for r in rewards)
    env.close()


def _make_desk():
    return gym.make("nvs_envs/Desk-v0", language=False)


def test_pickle_after_rendering():
    env = gym.make("nvs_envs/Desk-v0")
    obs, _ = env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))  # a GL context exists in env: pickling must still work
    obs2, *_ = clone.step(np.zeros(7))
    assert obs2["rgb_static"].shape == obs["rgb_static"].shape
    clone.close()
    env.close()


def test_async_vector_env_two_workers():
    # "spawn": a forked child must not inherit the GL context that earlier tests made here.
    venv = gym.vector.AsyncVectorEnv([_make_desk, _make_desk], context="spawn")
    obs, _ = venv.reset(seed=[0, 1])
    assert obs["rgb_static"].shape == (2, 200, 200, 3)
    for _ in range(3):
        obs, rew, term, trunc, info = venv.step(venv.action_space.sample())
    assert obs["robot_obs"].shape == (2, 15)
    venv.close()


def test_render_rgb_array():
    env = gym.make("nvs_envs/Desk-v0", render_mode="rgb_array", obs_mode="state")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (200, 400, 3) and frame.dtype == np.uint8 and frame.std() > 10
    env.close()


def test_the_controller_checks_a_pose_is_within_reach_without_moving():
    env = gym.make("nvs_envs/Desk-v0", obs_mode="state")
    env.reset(seed=0)
    ctl = env.unwrapped.sim.controller
    target, q_des = ctl.target_pos.copy(), ctl.q_des.copy()
    pos, mat = ctl.fk(q_des)
    here = ctl.pose_error(pos, mat_to_euler(mat))
    assert here[0] < 1e-3 and here[1] < 1e-2
    near = ctl.pose_error(pos + [0.05, 0.05, -0.1], mat_to_euler(mat))
    assert near[0] < 3e-3
    far = ctl.pose_error(np.array([1.5, 0.0, 0.5]), mat_to_euler(mat))  # beyond the arm's 0.85 m
    assert far[0] > 0.3
    np.testing.assert_array_equal(ctl.target_pos, target)
    np.testing.assert_array_equal(ctl.q_des, q_des)
    env.close()


def test_the_dm_control_module_names_its_extra_where_dm_control_is_missing(monkeypatch):
    monkeypatch.setitem(sys.modules, "dm_control", None)  # as in the envs-only install
    monkeypatch.delitem(sys.modules, "nvs_envs.dm", raising=False)
    with pytest.raises(ImportError, match=r"nvs-desk\[dm\]"):
        importlib.import_module("nvs_envs.dm")
