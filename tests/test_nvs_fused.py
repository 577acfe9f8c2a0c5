"""The fused backend: synthetic two-camera scenes, its merge rule, bad inputs, and the desk envs."""

from __future__ import annotations

import pickle
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
import pytest

import nvs_envs
from nvs_envs.cameras import intrinsics
from nvs_envs.nvs import (
    CameraView, FusedBackend, FusedConfig, NovelViewObservation, SynthesisInputError, ViewpointConfig, WarpConfig,
    available_backends, forward_warp, fused_warp, make_backend, make_view_pair, relative_pose, static_view,
    uses_static,
)
from nvs_envs.nvs.geometry import invert_rigid, look_at

H = W = 64
K = intrinsics(60.0, W, H)
HS = WS = 96  # the static camera: another size and field of view
KS = intrinsics(70.0, WS, HS)
NO_FILL = FusedConfig(fill=WarpConfig(inpaint="none"))
WALL_Z, BOX_Z, BOX_HALF = 1.0, 0.6, 0.12  # world (= wrist camera) frame, metres
BOX_COLOUR = (0, 0, 200)
ENV_ID = "nvs_envs/OpenDrawer-v0"
NO_JITTER = ViewpointConfig(jitter_deg=0.0, jitter_m=0.0)


@dataclass(frozen=True)
class Frame:
    image: np.ndarray
    depth: np.ndarray


def wall_colour(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """A smooth texture of the wall point (x, y) that inpainting cannot guess: R, G ramps, B waves."""
    waves = 128 + 90 * np.sin(2 * np.pi * x / 0.2) * np.cos(2 * np.pi * y / 0.2)
    return np.stack([np.clip(128 + 300 * x, 0, 255), np.clip(128 + 300 * y, 0, 255), waves],
                    axis=-1).round().astype(np.uint8)


def cast(k: np.ndarray, cam_to_world: np.ndarray, h: int, w: int, box: bool = True) -> Frame:
    """Ray-cast the scene (a textured wall at z = 1 behind a blue square at z = 0.6) from a camera."""
    u, v = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(k).T  # camera z = 1: t is the depth
    d = rays @ cam_to_world[:3, :3].T
    o = cam_to_world[:3, 3]
    t_wall = (WALL_Z - o[2]) / d[..., 2]
    hit = o + t_wall[..., None] * d
    image, depth = wall_colour(hit[..., 0], hit[..., 1]), t_wall
    if box:
        t_box = (BOX_Z - o[2]) / d[..., 2]
        p = o + t_box[..., None] * d
        inside = (np.abs(p[..., 0]) <= BOX_HALF) & (np.abs(p[..., 1]) <= BOX_HALF) & (t_box > 0)
        image[inside], depth = BOX_COLOUR, np.where(inside, t_box, depth)
    return Frame(image, depth)


def translation(x: float, y: float = 0.0, z: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = x, y, z
    return T


WRIST_POSE = np.eye(4)
NOVEL_POSE = translation(0.1)  # the camera moves right: the wall behind the square's right edge appears
STATIC_POSE = look_at(np.array([0.45, -0.05, -0.1]), np.array([0.25, 0.0, WALL_Z]), np.array([0.0, 1.0, 0.0]))


def scene() -> tuple[Frame, CameraView, Frame, np.ndarray]:
    """The wrist frame, the static view posed for NOVEL_POSE, the true novel frame, and rel_pose."""
    wrist, static = cast(K, WRIST_POSE, H, W), cast(KS, STATIC_POSE, HS, WS)
    view = CameraView(static.image, static.depth, KS, relative_pose(STATIC_POSE, NOVEL_POSE))
    return wrist, view, cast(K, NOVEL_POSE, H, W), relative_pose(WRIST_POSE, NOVEL_POSE)


def test_the_static_view_fills_what_the_wrist_view_never_saw() -> None:
    wrist, view, truth, rel = scene()
    _, warp_holes = forward_warp(wrist.image, wrist.depth, K, rel, WarpConfig(inpaint="none"))
    novel, holes = fused_warp(wrist.image, wrist.depth, K, rel, view, NO_FILL)
    hidden = warp_holes & (truth.depth > 0.9)  # the wall the wrist's square and its border hid
    assert hidden.sum() > 200
    assert not holes[hidden].any()  # the static camera saw all of it
    err = np.abs(novel.astype(int) - truth.image).max(axis=-1)[hidden]
    assert np.median(err) <= 10 and np.percentile(err, 95) <= 30  # the wall's own colours, resampled
    full, _ = fused_warp(wrist.image, wrist.depth, K, rel, view)
    warped, _ = forward_warp(wrist.image, wrist.depth, K, rel)
    inpainted = np.abs(warped.astype(int) - truth.image).max(axis=-1)[hidden]
    assert np.abs(full.astype(int) - truth.image).max(axis=-1)[hidden].mean() < 0.4 * inpainted.mean()


def test_without_the_static_view_the_disocclusion_stays_a_hole() -> None:
    """The fill test can fail: a static camera whose points all lie behind the novel one adds nothing."""
    wrist, view, _, rel = scene()
    backwards = translation(0, 0, -0.5) @ np.diag([1.0, -1.0, -1.0, 1.0])  # looks along -z, away from the wall
    away = CameraView(view.image, np.ones((HS, WS)), KS, relative_pose(backwards, NOVEL_POSE))
    _, warp_holes = forward_warp(wrist.image, wrist.depth, K, rel, WarpConfig(inpaint="none"))
    _, holes = fused_warp(wrist.image, wrist.depth, K, rel, away, NO_FILL)
    np.testing.assert_array_equal(holes, warp_holes)


def test_the_source_pose_returns_the_wrist_image_whatever_the_static_view_says() -> None:
    """At rel_pose = identity the wrist sees every nearest surface: silhouette overshoot of the
    static splats and its nearer-looking surfaces at a slit do not override it."""
    wrist = cast(K, WRIST_POSE, H, W)
    wrist.depth[40, 5:60] = 3.0  # a one-pixel slit the wrist sees through; the static view does not resolve it
    for size in (WS, 36):  # 36 px: static pixels of up to 3 target pixels, whose squares overshoot the square
        k = intrinsics(70.0, size, size)
        static = cast(k, STATIC_POSE, size, size)
        view = CameraView(static.image, static.depth, k, relative_pose(STATIC_POSE, WRIST_POSE))
        novel, holes = fused_warp(wrist.image, wrist.depth, K, np.eye(4), view)
        np.testing.assert_array_equal(novel, wrist.image)
        assert not holes.any()


def plane(colour: tuple[int, int, int], h: int, w: int, z: float = 1.0) -> Frame:
    """A fronto-parallel plane at depth ``z`` in one colour, seen from the origin."""
    return Frame(np.full((h, w, 3), colour, np.uint8), np.full((h, w), z))


RED, GREEN = (200, 0, 0), (0, 200, 0)


@pytest.mark.parametrize("scale, static_wins", [(1.0, False), (0.98, False), (1.25, False), (0.8, True)])
def test_disagreeing_depths_follow_the_occlusion_rule(scale: float, static_wins: bool) -> None:
    """Both cameras at the origin; the static one (narrower) sees the plane at ``scale`` times
    the wrist's depth: only a surface nearer by more than occlusion_margin (5 %) overrides the wrist."""
    wrist = plane(RED, H, W)
    static = plane(GREEN, HS, WS, z=scale)
    view = CameraView(static.image, static.depth, intrinsics(45.0, WS, HS), np.eye(4))
    novel, holes = fused_warp(wrist.image, wrist.depth, K, np.eye(4), view)
    assert not holes.any()
    assert np.all(novel[24:40, 24:40] == (GREEN if static_wins else RED))
    assert np.all(novel[:, :3] == RED)  # outside the static camera's field of view: the wrist's
    loose = fused_warp(wrist.image, wrist.depth, K, np.eye(4), view, FusedConfig(occlusion_margin=0.25))[0]
    assert np.all(loose[24:40, 24:40] == RED)  # a wider margin: the same 20 % is an agreement


def test_a_static_point_covers_its_pixel_size_at_the_target() -> None:
    """A coarse static camera near the target: its points splat to squares, without them the plane has gaps."""
    wrist = plane(RED, H, W)
    wrist.depth[...] = np.nan
    wrist.depth[0, 0] = 1.0  # the wrist contributes one pixel: the static view alone covers the rest
    k_coarse = intrinsics(60.0, 24, 24)  # 24 px over the same field of view: a static pixel is ~2.7 target px
    static = plane(GREEN, 24, 24)
    view = CameraView(static.image, static.depth, k_coarse, np.eye(4))
    bare = FusedConfig(fill=WarpConfig(inpaint="none", crack_kernel=0), max_footprint=1)
    _, gaps = fused_warp(wrist.image, wrist.depth, K, np.eye(4), view, bare)
    assert gaps.mean() > 0.5
    _, holes = fused_warp(wrist.image, wrist.depth, K, np.eye(4), view,
                          FusedConfig(fill=WarpConfig(inpaint="none", crack_kernel=0), max_footprint=3))
    assert holes[2:-2, 2:-2].mean() < 0.02


@pytest.mark.parametrize("bad", [np.nan, 0.0, -1.0, np.inf])
def test_invalid_depths_are_not_warped_in_either_view(bad: float) -> None:
    wrist, view, _, rel = scene()
    _, holes = fused_warp(wrist.image, wrist.depth, K, rel, view, NO_FILL)
    depth = wrist.depth.copy()
    depth[20:30, 20:30] = bad
    _, wrist_holes = fused_warp(wrist.image, depth, K, np.eye(4), CameraView(view.image, view.depth, KS,
                                                                             relative_pose(STATIC_POSE, WRIST_POSE)),
                                NO_FILL)
    assert not wrist_holes[20:30, 20:30].any()  # the static view fills the wrist's pixels without depth
    s_depth = view.depth.copy()
    s_depth[...] = bad
    s_depth[::7, ::7] = view.depth[::7, ::7]
    sparse = CameraView(view.image, s_depth, KS, view.rel_pose)
    _, sparse_holes = fused_warp(wrist.image, wrist.depth, K, rel, sparse, NO_FILL)
    assert sparse_holes.sum() > holes.sum()  # the static pixels without depth fill nothing


def test_bad_inputs_raise_the_errors_of_warp() -> None:
    wrist, view, _, rel = scene()
    for args, match in [
        ((wrist.image, np.full((H, W), np.nan), K, rel), "no finite positive"),
        ((wrist.image.astype(np.float32), wrist.depth, K, rel), "uint8"),
        ((wrist.image, wrist.depth, K, 2 * np.eye(4)), "rigid"),
    ]:
        for backend in (make_backend("warp"), make_backend("fused")):
            with pytest.raises(SynthesisInputError, match=match):
                backend(*args, **({"static": view} if uses_static(backend) else {}))
    for static, match in [
        (CameraView(view.image, np.full((HS, WS), np.nan), KS, view.rel_pose), "static view: depth has no finite"),
        (CameraView(view.image, np.zeros((HS, WS)), KS, view.rel_pose), "static view: depth has no finite"),
        (CameraView(view.image, view.depth[:10], KS, view.rel_pose), "static view: depth shape"),
        (CameraView(view.image, view.depth, -KS, view.rel_pose), "static view: K must"),
        (CameraView(view.image, view.depth, KS, np.full((4, 4), np.nan)), "static view: rel_pose"),
        (None, "static=CameraView"),
    ]:
        with pytest.raises(SynthesisInputError, match=match):
            fused_warp(wrist.image, wrist.depth, K, rel, static)  # type: ignore[arg-type]


def test_registry_config_and_interface() -> None:
    assert "fused" in available_backends()
    fused = make_backend("fused", occlusion_margin=0.1)
    assert isinstance(fused, FusedBackend) and fused.config.occlusion_margin == 0.1
    assert uses_static(fused) and not uses_static(make_backend("warp")) and not uses_static(lambda *a: a)
    with pytest.raises(ValueError, match="either"):
        make_backend("fused", config=FusedConfig(), max_footprint=2)
    for kwargs in ({"fill": WarpConfig(splat="soft")}, {"occlusion_margin": 1.0}, {"max_footprint": 0}):
        with pytest.raises(ValueError):
            FusedConfig(**kwargs)


# ---------------------------------------------------------------- the desk envs
@pytest.mark.parametrize("obs_mode", ["rgb", "rgbd", "state"])
def test_wrapper_zero_angle_reproduces_the_wrist_image(obs_mode: str) -> None:
    env = NovelViewObservation(gym.make(ENV_ID, obs_mode=obs_mode), backend="fused", angle=0.0, keyframes=False,
                               viewpoint=NO_JITTER)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(1)
    for _ in range(2):
        wrist = obs["rgb_gripper"] if obs_mode != "state" else env.unwrapped.render_named("gripper")[0]
        assert np.array_equal(obs["rgb_novel"], wrist) and not obs["novel_mask"].any()
        obs, *_ = env.step(rng.uniform(-1, 1, 7).astype(np.float32))


def test_wrapper_fills_from_the_static_camera_the_same_in_every_obs_mode() -> None:
    results = {}
    for obs_mode, backend in (("rgbd", "fused"), ("state", "fused"), ("rgbd", "warp")):
        env = NovelViewObservation(gym.make(ENV_ID, obs_mode=obs_mode), backend=backend, angle=30.0,
                                   keyframes=False, seed=0)
        obs, _ = env.reset(seed=4)
        obs, *_ = env.step(np.zeros(7, np.float32))
        results[obs_mode, backend] = obs["rgb_novel"], obs["novel_mask"]
        env.close()
    (fused, fused_mask), (again, again_mask) = results["rgbd", "fused"], results["state", "fused"]
    np.testing.assert_array_equal(fused, again)  # depth_static of the observation = the extra render
    np.testing.assert_array_equal(fused_mask, again_mask)
    assert fused_mask.mean() < 0.6 * results["rgbd", "warp"][1].mean()


def test_static_view_reads_the_env_cameras() -> None:
    env = gym.make(ENV_ID, obs_mode="rgbd")
    obs, _ = env.reset(seed=0)
    novel = env.unwrapped.camera_info("gripper").cam_to_world
    view = static_view(env, novel, obs)
    cam = env.unwrapped.camera_info("static")
    assert view.image is obs["rgb_static"] and view.depth is obs["depth_static"]
    np.testing.assert_array_equal(view.K, cam.K)
    np.testing.assert_allclose(view.rel_pose, invert_rigid(novel) @ cam.cam_to_world)
    rendered = static_view(env, novel)
    np.testing.assert_array_equal(rendered.depth, obs["depth_static"])


def test_works_on_every_env_id_and_in_vector_envs() -> None:
    for env_id in nvs_envs.env_ids():
        env = NovelViewObservation(gym.make(env_id, obs_mode="state"), backend="fused")
        obs, _ = env.reset(seed=0)
        obs, *_ = env.step(env.action_space.sample())
        assert env.observation_space.contains(obs), env_id
        env.close()
    env = NovelViewObservation(gym.make(ENV_ID), backend="fused", non_keyframe="last")
    env.reset(seed=0)
    clone = pickle.loads(pickle.dumps(env))
    assert clone.observation_space.contains(clone.step(np.zeros(7, np.float32))[0])

    def make() -> gym.Env:
        return NovelViewObservation(gym.make(ENV_ID), backend="fused")

    vec = gym.vector.SyncVectorEnv([make, make])
    obs, _ = vec.reset(seed=0)
    assert all(obs["rgb_novel"][i].any() for i in range(2))  # the first frame is a keyframe
    obs, *_ = vec.step(vec.action_space.sample())
    assert obs["rgb_novel"].shape == (2, 84, 84, 3) and obs["novel_mask"].shape == (2, 84, 84)
    vec.close()


def test_view_pairs_can_synthesize_the_novel_view() -> None:
    env = gym.make(ENV_ID, obs_mode="state")
    env.reset(seed=7)
    rendered = make_view_pair(env, np.random.default_rng(0))
    fused = make_view_pair(env, np.random.default_rng(0), backend="fused")
    assert np.array_equal(fused.wrist, rendered.wrist)  # one random stream either way
    np.testing.assert_array_equal(fused.viewpoint.cam_to_world, rendered.viewpoint.cam_to_world)
    unwrapped = env.unwrapped
    cam = unwrapped.camera_info("gripper")
    wrist, depth = unwrapped.render_named("gripper", depth=True)
    expected, _ = make_backend("fused")(wrist, depth, cam.K, fused.viewpoint.relative_pose,
                                        static=static_view(env, fused.viewpoint.cam_to_world))
    assert np.array_equal(fused.novel_clean, expected)
    assert not np.array_equal(fused.novel_clean, rendered.novel_clean)
