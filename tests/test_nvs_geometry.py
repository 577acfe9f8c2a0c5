"""Novel-view geometry: the spherical frame, the adaptive angle, viewpoint selection, keyframes."""

from __future__ import annotations

import numpy as np
import pytest

from nvs_envs.cameras import intrinsics
from nvs_envs.nvs import (
    KeyframeConfig, KeyframeSelector, SphericalOffset, ViewpointConfig, adaptive_theta, invert_rigid,
    novel_camera_pose, orbit_pose, pivot_distance, relative_pose, select_viewpoint,
)
from nvs_envs.nvs.geometry import check_rigid, project, rotation_angle_deg


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A random rigid camera-to-world pose."""
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    if np.linalg.det(q) < 0:
        q[:, 0] *= -1
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = q, rng.uniform(-1, 1, 3)
    return pose


def rot_x(deg: float) -> np.ndarray:
    a = np.deg2rad(deg)
    pose = np.eye(4)
    pose[1:3, 1:3] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return pose


@pytest.mark.parametrize("seed", range(5))
def test_zero_offset_reproduces_source_pose_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    src = random_pose(rng)
    d = float(rng.uniform(0.05, 2.0))
    assert np.array_equal(novel_camera_pose(src, d, SphericalOffset()), src)
    assert np.array_equal(orbit_pose(d, SphericalOffset()), np.eye(4))
    vp = select_viewpoint(np.full((8, 8), d), src, rng, ViewpointConfig(angle=0.0, jitter_deg=0, jitter_m=0))
    assert np.array_equal(vp.cam_to_world, src)
    assert np.array_equal(vp.relative_pose, np.eye(4))


@pytest.mark.parametrize("azi, ele, dr", [(30, 0, 0), (-25, 10, 0.05), (5, -40, -0.1), (170, 80, 0.2)])
def test_pivot_stays_at_image_centre_and_on_the_sphere(azi: float, ele: float, dr: float) -> None:
    rng = np.random.default_rng(1)
    src = random_pose(rng)
    d = 0.4
    K = intrinsics(75.0, 84, 84)
    pivot_world = src[:3, :3] @ [0, 0, d] + src[:3, 3]
    novel = novel_camera_pose(src, d, SphericalOffset(azi, ele, dr))
    check_rigid(novel)
    in_novel = invert_rigid(novel) @ np.append(pivot_world, 1.0)
    assert in_novel[2] == pytest.approx(d + dr)
    np.testing.assert_allclose(project(in_novel[None, :3], K)[0], [42.0, 42.0], atol=1e-9)
    assert np.linalg.norm(novel[:3, 3] - pivot_world) == pytest.approx(d + dr)


def test_angles_signs_and_up_vector() -> None:
    src = random_pose(np.random.default_rng(2))
    d = 0.5
    x_src, y_src = src[:3, 0], src[:3, 1]
    right = novel_camera_pose(src, d, SphericalOffset(azimuth_deg=20))
    up = novel_camera_pose(src, d, SphericalOffset(elevation_deg=20))
    assert (right[:3, 3] - src[:3, 3]) @ x_src > 0  # positive azimuth: to the camera's right
    assert (up[:3, 3] - src[:3, 3]) @ y_src < 0  # positive elevation: up (y points down)
    for pose in (right, up, novel_camera_pose(src, d, SphericalOffset(30, 30))):
        assert pose[:3, 0] @ y_src == pytest.approx(0.0, abs=1e-12)  # no roll w.r.t. the source "up"
        assert pose[:3, 1] @ y_src > 0
    assert rotation_angle_deg(src[:3, :3], right[:3, :3]) == pytest.approx(20.0)
    # relative pose maps the source camera centre to where the novel camera sees it
    rel = relative_pose(src, right)
    np.testing.assert_allclose(rel, invert_rigid(right) @ src, atol=1e-12)


def test_orbit_rejects_degenerate_offsets() -> None:
    with pytest.raises(ValueError, match="elevation"):
        orbit_pose(0.5, SphericalOffset(elevation_deg=90))
    with pytest.raises(ValueError, match="radius"):
        orbit_pose(0.5, SphericalOffset(radius_delta=-0.5))
    with pytest.raises(ValueError, match="pivot"):
        orbit_pose(0.0, SphericalOffset())


def test_adaptive_theta_follows_the_paper_and_is_clipped() -> None:
    assert adaptive_theta(0.3) == pytest.approx(34.8)
    assert adaptive_theta(1.0) == pytest.approx(25.0)
    assert adaptive_theta(5.0) == 0.0
    assert adaptive_theta(-1.0) == 45.0
    assert adaptive_theta(0.3, theta_range=(0.0, 30.0)) == 30.0


def test_pivot_distance_ignores_invalid_pixels() -> None:
    depth = np.full((4, 4), 0.5)
    depth[0, 0], depth[1, 1], depth[2, 2], depth[3, 3] = np.nan, 0.0, np.inf, -1.0
    assert pivot_distance(depth) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="no finite positive"):
        pivot_distance(np.zeros((4, 4)))
    with pytest.raises(ValueError, match="2-D"):
        pivot_distance(np.ones(4))


def test_select_viewpoint_adaptive_direction_sign_and_jitter() -> None:
    src = random_pose(np.random.default_rng(3))
    depth = np.full((10, 10), 0.3)
    cfg = ViewpointConfig(sign=-1, jitter_deg=0, jitter_m=0)
    vp = select_viewpoint(depth, src, np.random.default_rng(0), cfg)
    assert vp.theta_deg == pytest.approx(34.8)
    assert (vp.offset.azimuth_deg, vp.offset.elevation_deg, vp.offset.radius_delta) == pytest.approx((-34.8, 0, 0))
    assert vp.pivot_distance == pytest.approx(0.3)
    elev = select_viewpoint(depth, src, np.random.default_rng(0), ViewpointConfig(
        angle=10.0, direction="elevation", sign=1, jitter_deg=0, jitter_m=0))
    assert (elev.offset.azimuth_deg, elev.offset.elevation_deg) == (0.0, 10.0)
    jittered = [select_viewpoint(depth, src, np.random.default_rng(s), ViewpointConfig(angle=20.0)) for s in range(50)]
    azi = np.array([abs(v.offset.azimuth_deg) for v in jittered])
    assert np.all(np.abs(azi - 20.0) <= 2.0) and azi.std() > 0.1
    assert all(abs(v.offset.radius_delta) <= 0.005 for v in jittered)
    signs = {np.sign(v.offset.azimuth_deg) for v in jittered}
    assert signs == {-1.0, 1.0}
    directions = {v.offset.elevation_deg > 5 or v.offset.elevation_deg < -5 for v in
                  (select_viewpoint(depth, src, np.random.default_rng(s), ViewpointConfig(direction="random"))
                   for s in range(30))}
    assert directions == {True, False}
    again = select_viewpoint(depth, src, np.random.default_rng(7), ViewpointConfig())
    assert again.offset == select_viewpoint(depth, src, np.random.default_rng(7), ViewpointConfig()).offset


@pytest.mark.parametrize("kwargs", [{"angle": "big"}, {"angle": 95.0}, {"angle": -1.0}, {"direction": "roll"},
                                    {"sign": 2}, {"theta_range": (30.0, 10.0)}, {"jitter_deg": -1.0}])
def test_viewpoint_config_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        ViewpointConfig(**kwargs)


def test_select_viewpoint_rejects_bad_pose() -> None:
    with pytest.raises(ValueError, match="rigid"):
        select_viewpoint(np.ones((4, 4)), np.diag([2.0, 1, 1, 1]), np.random.default_rng(0))
    with pytest.raises(ValueError, match="4x4"):
        select_viewpoint(np.ones((4, 4)), np.eye(3), np.random.default_rng(0))


def test_keyframes_rotation_translation_and_reset() -> None:
    sel = KeyframeSelector(KeyframeConfig(rotation_deg=10.0, translation_m=0.05))
    base = np.eye(4)
    assert sel(base)  # first frame
    assert not sel(rot_x(5))
    assert sel(rot_x(11))  # rotation above the threshold, relative to the last keyframe
    assert not sel(rot_x(15))  # 4 deg since the keyframe at 11
    moved = rot_x(11)
    moved[:3, 3] = [0.0, 0.06, 0.0]
    assert sel(moved)  # translation alone
    rot, trans = sel.change(moved)
    assert rot == pytest.approx(0.0, abs=1e-6) and trans == 0.0
    sel.reset()
    assert sel(moved)
    both = KeyframeSelector(KeyframeConfig(rotation_deg=10.0, translation_m=0.05, rule="all"))
    assert both(base)
    assert not both(rot_x(20))  # rotation only
    far = rot_x(20)
    far[:3, 3] = [0.1, 0, 0]
    assert both(far)
    rotation_only = KeyframeSelector(KeyframeConfig(rotation_deg=10.0, translation_m=None))
    assert rotation_only(base)
    shifted = np.eye(4)
    shifted[:3, 3] = [1.0, 0, 0]
    assert not rotation_only(shifted)


@pytest.mark.parametrize("kwargs", [{"rotation_deg": None, "translation_m": None}, {"rotation_deg": -1.0},
                                    {"rule": "some"}])
def test_keyframe_config_rejects_bad_values(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        KeyframeConfig(**kwargs)
