"""NovelViewObservation on the desk envs, and the VAE pair data."""

from __future__ import annotations

import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nvs_envs
from nvs_envs.nvs import (
    KeyframeConfig, NovelViewObservation, SynthesisInputError, ViewpointConfig, adaptive_theta, make_view_pair,
)
from nvs_envs.nvs.geometry import check_rigid, invert_rigid, project

ENV_ID = "nvs_envs/OpenDrawer-v0"
NO_JITTER = ViewpointConfig(jitter_deg=0.0, jitter_m=0.0)
NEVER = KeyframeConfig(rotation_deg=1e3, translation_m=1e3)  # only the first frame is a keyframe


def action(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(-1, 1, 7).astype(np.float32)


@pytest.mark.parametrize("obs_mode", ["rgb", "rgbd", "state"])
def test_adds_keys_to_space_and_leaves_the_base_observation_alone(obs_mode: str) -> None:
    wrapped = NovelViewObservation(gym.make(ENV_ID, obs_mode=obs_mode))
    plain = gym.make(ENV_ID, obs_mode=obs_mode)
    space = wrapped.observation_space
    assert space["rgb_novel"] == gym.spaces.Box(0, 255, (84, 84, 3), np.uint8)
    assert space["novel_mask"] == gym.spaces.Box(0, 1, (84, 84), np.uint8)
    assert set(space.spaces) == set(plain.observation_space.spaces) | {"rgb_novel", "novel_mask"}
    rng = np.random.default_rng(0)
    obs, info = wrapped.reset(seed=3)
    base, _ = plain.reset(seed=3)
    for t in range(3):
        assert space.contains(obs)
        assert obs["rgb_novel"].dtype == np.uint8 and obs["novel_mask"].dtype == np.uint8
        for key, value in base.items():
            assert np.array_equal(obs[key], value), key
        assert {"novel_keyframe", "novel_theta", "novel_offset", "novel_pivot_depth", "novel_pose"} <= set(info)
        a = action(rng)
        obs, _, _, _, info = wrapped.step(a)
        base, *_ = plain.step(a)


@pytest.mark.parametrize("backend", ["render", "warp"])
def test_zero_angle_reproduces_the_wrist_image(backend: str) -> None:
    env = NovelViewObservation(gym.make(ENV_ID, obs_mode="rgb"), backend=backend, angle=0.0, keyframes=False,
                               viewpoint=NO_JITTER)
    obs, info = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(3):
        assert np.array_equal(obs["rgb_novel"], obs["rgb_gripper"])
        assert not obs["novel_mask"].any()
        assert np.array_equal(info["novel_pose"], env.unwrapped.camera_info("gripper").cam_to_world)
        obs, _, _, _, info = env.step(action(rng))


def test_info_pose_theta_and_render_agree() -> None:
    env = NovelViewObservation(gym.make(ENV_ID, obs_mode="state"), backend="render", keyframes=False)
    obs, info = env.reset(seed=2)
    unwrapped = env.unwrapped
    rng = np.random.default_rng(2)
    for _ in range(3):
        cam = unwrapped.camera_info("gripper")
        d = info["novel_pivot_depth"]
        _, depth = unwrapped.render_named("gripper", depth=True)
        assert d == pytest.approx(float(depth.mean()), rel=1e-6)
        assert info["novel_theta"] == pytest.approx(adaptive_theta(d))
        assert abs(abs(info["novel_offset"][0]) - info["novel_theta"]) <= 2.0 + 1e-9
        pose = check_rigid(info["novel_pose"])
        pivot = cam.cam_to_world @ [0.0, 0.0, d, 1.0]
        np.testing.assert_allclose(project((invert_rigid(pose) @ pivot)[None, :3], cam.K)[0], [42, 42], atol=1e-6)
        expected, _ = unwrapped.render_pose(pose, cam.fovy, cam.width, cam.height)
        assert np.array_equal(obs["rgb_novel"], expected)
        assert not np.array_equal(obs["rgb_novel"], unwrapped.render_named("gripper")[0])
        obs, _, _, _, info = env.step(action(rng))


@pytest.mark.parametrize("non_keyframe", ["blank", "last"])
def test_non_keyframes_get_blank_or_the_last_synthesis(non_keyframe: str) -> None:
    env = NovelViewObservation(gym.make(ENV_ID), keyframes=NEVER, non_keyframe=non_keyframe)
    obs, info = env.reset(seed=0)
    assert info["novel_keyframe"] and obs["rgb_novel"].any()
    first, first_mask, first_pose = obs["rgb_novel"], obs["novel_mask"], info["novel_pose"]
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, _, _, _, info = env.step(action(rng))
        assert not info["novel_keyframe"]
        assert np.array_equal(info["novel_pose"], first_pose)
        if non_keyframe == "blank":
            assert not obs["rgb_novel"].any() and obs["novel_mask"].all()
        else:
            assert np.array_equal(obs["rgb_novel"], first) and np.array_equal(obs["novel_mask"], first_mask)
    _, info = env.reset(seed=1)
    assert info["novel_keyframe"]


def test_keyframes_follow_the_viewpoint_change() -> None:
    env = NovelViewObservation(gym.make(ENV_ID, obs_mode="state"), backend="blank",
                               keyframes=KeyframeConfig(rotation_deg=None, translation_m=0.03))
    env.reset(seed=4)
    unwrapped = env.unwrapped
    last = unwrapped.camera_info("gripper").cam_to_world[:3, 3]
    keys = []
    for _ in range(12):
        *_, info = env.step(np.array([1, 0, 0, 0, 0, 0, 1], np.float32))  # 2 cm per step along x
        now = unwrapped.camera_info("gripper").cam_to_world[:3, 3]
        assert info["novel_keyframe"] == (np.linalg.norm(now - last) > 0.03)
        keys.append(info["novel_keyframe"])
        if info["novel_keyframe"]:
            last = now
    assert 2 <= sum(keys) <= 10  # some frames are keyframes, some are not
    every = NovelViewObservation(gym.make(ENV_ID, obs_mode="state"), backend="blank", keyframes=False)
    every.reset(seed=4)
    assert all(every.step(np.zeros(7, np.float32))[4]["novel_keyframe"] for _ in range(3))


def test_seeded_resets_are_reproducible() -> None:
    a = NovelViewObservation(gym.make(ENV_ID), keyframes=False)
    b = NovelViewObservation(gym.make(ENV_ID), keyframes=False)
    offsets = []
    for seed in (5, 5, 6):
        env = a if len(offsets) != 1 else b
        obs, info = env.reset(seed=seed)
        offsets.append((info["novel_offset"].copy(), obs["rgb_novel"].copy()))
    assert np.array_equal(offsets[0][0], offsets[1][0]) and np.array_equal(offsets[0][1], offsets[1][1])
    assert not np.array_equal(offsets[0][0], offsets[2][0])


def test_works_on_every_env_id() -> None:
    for env_id in nvs_envs.env_ids():
        env = NovelViewObservation(gym.make(env_id, obs_mode="state"))
        obs, _ = env.reset(seed=0)
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs), env_id
        env.close()


def test_pickles_and_runs_in_vector_envs() -> None:
    env = NovelViewObservation(gym.make(ENV_ID), non_keyframe="last")
    env.reset(seed=0)
    env.step(np.zeros(7, np.float32))
    clone = pickle.loads(pickle.dumps(env))
    obs, *_ = clone.step(np.zeros(7, np.float32))
    assert clone.observation_space.contains(obs)

    def make() -> gym.Env:
        return NovelViewObservation(gym.make(ENV_ID))

    for vec in (gym.vector.SyncVectorEnv([make, make]), gym.vector.AsyncVectorEnv([make, make], context="spawn")):
        obs, info = vec.reset(seed=0)
        obs, *_, info = vec.step(vec.action_space.sample())
        assert obs["rgb_novel"].shape == (2, 84, 84, 3) and obs["novel_mask"].shape == (2, 84, 84)
        assert info["novel_theta"].shape == (2,)
        vec.close()


def test_passes_the_gymnasium_checker_and_records_its_arguments() -> None:
    env = NovelViewObservation(gym.make(ENV_ID), angle=20.0, non_keyframe="last")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker warns that the env is wrapped and about inf bounds
        check_env(env, skip_render_check=True)
    recorded = env.spec.additional_wrappers[-1]
    assert recorded.name == "NovelViewObservation" and recorded.kwargs["angle"] == 20.0
    remade = gym.make(env.spec)
    assert isinstance(remade, NovelViewObservation) and remade.viewpoint.angle == 20.0
    assert remade.non_keyframe == "last"


def test_bad_arguments_and_bad_backends() -> None:
    base = gym.make(ENV_ID)
    with pytest.raises(ValueError, match="unknown backend"):
        NovelViewObservation(base, backend="genwarp")
    with pytest.raises(ValueError, match="non_keyframe"):
        NovelViewObservation(base, non_keyframe="repeat")
    with pytest.raises(ValueError, match="angle"):
        NovelViewObservation(base, angle="wide")
    with pytest.raises(ValueError, match="backend_kwargs"):
        NovelViewObservation(base, backend=lambda *a: a, backend_kwargs={"x": 1})
    with pytest.raises(ValueError, match="Dict"):
        NovelViewObservation(gym.make("CartPole-v1"))

    def wrong_size(image, depth, K, rel_pose):
        return image[:10], np.zeros(image.shape[:2], bool)

    with pytest.raises(SynthesisInputError, match="backend image"):
        NovelViewObservation(base, backend=wrong_size).reset(seed=0)


def test_view_pairs_render_the_same_state_twice_and_distort_both() -> None:
    env = gym.make(ENV_ID, obs_mode="state")
    env.reset(seed=7)
    unwrapped = env.unwrapped
    pair = make_view_pair(env, np.random.default_rng(0))
    again = make_view_pair(env, np.random.default_rng(0))
    for image in (pair.wrist, pair.novel, pair.wrist_clean, pair.novel_clean):
        assert image.shape == (84, 84, 3) and image.dtype == np.uint8
    assert np.array_equal(pair.wrist_clean, unwrapped.render_named("gripper")[0])
    cam = unwrapped.camera_info("gripper")
    assert np.array_equal(pair.novel_clean, unwrapped.render_pose(pair.viewpoint.cam_to_world, cam.fovy, 84, 84)[0])
    assert not np.array_equal(pair.wrist, pair.wrist_clean) and not np.array_equal(pair.novel, pair.novel_clean)
    assert np.array_equal(pair.novel, again.novel) and np.array_equal(pair.wrist, again.wrist)
    other = make_view_pair(env, np.random.default_rng(1))
    assert not np.array_equal(pair.wrist, other.wrist)
