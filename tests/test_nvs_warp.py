"""The warp backend on synthetic scenes, the backend registry, input checks and distortions."""

from __future__ import annotations

import numpy as np
import pytest

from nvs_envs.cameras import intrinsics
from nvs_envs.nvs import (
    DistortionConfig, SynthesisInputError, WarpConfig, available_backends, distort, forward_warp, make_backend,
    register_backend, unregister_backend,
)
from nvs_envs.nvs.geometry import invert_rigid

H = W = 64
K = intrinsics(60.0, W, H)
NO_FILL = WarpConfig(inpaint="none")


def pose(yaw_deg: float = 0.0, pitch_deg: float = 0.0, t: tuple[float, float, float] = (0, 0, 0)) -> np.ndarray:
    """A rigid 4x4: rotation about y then x, then translation ``t``."""
    a, b = np.deg2rad(yaw_deg), np.deg2rad(pitch_deg)
    ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rx @ ry, t
    return T


def pixel_rays() -> np.ndarray:
    """(H, W, 3) rays K^-1 [u, v, 1] through the pixel centres."""
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    return np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(K).T


def plane_depth(normal: np.ndarray, offset: float) -> np.ndarray:
    """z-depth of the plane n.X = c seen through every pixel centre."""
    return offset / (pixel_rays() @ normal)


def coordinate_image() -> np.ndarray:
    """Colours that encode the source pixel centre: R = 3 * u, G = 3 * v (u, v in pixels)."""
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    return np.stack([3 * u, 3 * v, np.full_like(u, 128)], axis=-1).round().astype(np.uint8)


def test_zero_offset_returns_the_input() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = rng.uniform(0.1, 2.0, (H, W)).astype(np.float32)
    novel, mask = forward_warp(image, depth, K, np.eye(4))
    assert np.array_equal(novel, image) and not mask.any()
    soft, soft_mask = forward_warp(image, depth, K, np.eye(4), WarpConfig(splat="soft"))
    assert np.abs(soft.astype(int) - image).max() <= 1 and not soft_mask.any()


@pytest.mark.parametrize("splat", ["hard", "soft"])
@pytest.mark.parametrize("T", [pose(10, 0, (0.03, 0, 0)), pose(-8, 6, (0.0, 0.02, -0.03)), pose(0, -12)])
def test_plane_matches_the_homography(splat: str, T: np.ndarray) -> None:
    normal = np.array([0.2, -0.1, 1.0])
    normal /= np.linalg.norm(normal)
    c = 0.5
    depth = plane_depth(normal, c)
    novel, mask = forward_warp(coordinate_image(), depth, K, T, WarpConfig(splat=splat, inpaint="none"))
    # novel pixel -> source pixel: inverse of K (R + t n^T / c) K^-1
    Hmat = K @ (T[:3, :3] + np.outer(T[:3, 3], normal) / c) @ np.linalg.inv(K)
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    src = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(Hmat).T
    src = src[..., :2] / src[..., 2:]
    inside = np.all((src > 2) & (src < W - 2), axis=-1)
    assert inside.mean() > 0.5
    assert (~mask[inside]).mean() > 0.99  # everything seen is covered
    assert mask[~np.all((src > -2) & (src < W + 2), axis=-1)].all()  # never seen: a hole
    decoded = novel[..., :2].astype(float) / 3.0
    err = np.linalg.norm(decoded - src, axis=-1)[inside & ~mask]
    assert np.median(err) < 0.6 and np.percentile(err, 95) < 1.2


def test_wrong_pose_direction_fails_the_homography_check() -> None:
    """The plane check can fail: warping with the inverse pose lands pixels far from the homography."""
    normal, c, T = np.array([0.0, 0.0, 1.0]), 0.5, pose(10, 0, (0.03, 0, 0))
    novel, mask = forward_warp(coordinate_image(), plane_depth(normal, c), K, invert_rigid(T), NO_FILL)
    Hmat = K @ (T[:3, :3] + np.outer(T[:3, 3], normal) / c) @ np.linalg.inv(K)
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    src = np.stack([u, v, np.ones_like(u)], axis=-1) @ np.linalg.inv(Hmat).T
    err = np.linalg.norm(novel[..., :2] / 3.0 - src[..., :2] / src[..., 2:], axis=-1)[~mask]
    assert np.median(err) > 5


@pytest.mark.parametrize("splat", ["hard", "soft"])
@pytest.mark.parametrize("direction", [1, -1])
def test_zbuffer_keeps_the_near_surface_and_masks_disocclusions(splat: str, direction: int) -> None:
    image = np.zeros((H, W, 3), np.uint8)
    image[...] = (200, 0, 0)
    depth = np.full((H, W), 1.0)
    image[24:40, 24:40] = (0, 0, 200)  # a near square in front of a far wall, centred: mirror-symmetric
    depth[24:40, 24:40] = 0.5
    baseline = 0.1  # camera moves right: near moves left by f*b/z ~ 11 px, far by ~5.5 px
    T = pose(t=(-direction * baseline, 0, 0))
    novel, mask = forward_warp(image, depth, K, T, WarpConfig(splat=splat, inpaint="none"))
    if direction < 0:  # the camera moved left: check the mirror image against the same regions
        novel, mask = novel[:, ::-1], mask[:, ::-1]
    f = K[0, 0]
    near, far = f * baseline / 0.5, f * baseline / 1.0
    assert np.all(novel[26:38, int(np.ceil(24 - near)) + 1:int(40 - near) - 1] == (0, 0, 200))
    strip = mask[26:38, int(np.ceil(40 - near)) + 1:int(40 - far) - 1]
    assert strip.size and strip.all()  # the wall behind the square's trailing edge was never seen
    assert mask[:, W - int(far) + 1:].all()  # nor the wall beyond the border
    assert not mask[:, :10].any()


def test_cracks_are_closed_before_inpainting() -> None:
    """Moving towards a plane magnifies it: hard splatting leaves 1-pixel cracks, the closing fills them."""
    depth = np.full((H, W), 1.0)
    image = coordinate_image()
    T = pose(t=(0, 0, -0.25))
    _, raw = forward_warp(image, depth, K, T, WarpConfig(crack_kernel=0, inpaint="none"))
    _, closed = forward_warp(image, depth, K, T, NO_FILL)
    assert raw[4:-4, 4:-4].mean() > 0.05
    assert not closed[4:-4, 4:-4].any()


def test_holes_are_inpainted_and_masked() -> None:
    image = np.full((H, W, 3), 180, np.uint8)
    depth = np.full((H, W), 1.0)
    T = pose(t=(-0.1, 0, 0))
    blank, mask = forward_warp(image, depth, K, T, NO_FILL)
    assert mask.any() and np.all(blank[mask] == 0)
    for cfg in (WarpConfig(), WarpConfig(inpaint_scale=1), WarpConfig(inpaint="ns")):
        filled, mask2 = forward_warp(image, depth, K, T, cfg)
        assert np.array_equal(mask, mask2)
        assert np.abs(filled.astype(int) - 180).max() <= 4


@pytest.mark.parametrize("bad", [np.nan, 0.0, -1.0, np.inf])
def test_invalid_depth_pixels_become_masked_holes(bad: float) -> None:
    image = np.full((H, W, 3), 90, np.uint8)
    depth = np.full((H, W), 0.8)
    depth[20:30, 20:30] = bad
    novel, mask = forward_warp(image, depth, K, np.eye(4))
    assert mask[20:30, 20:30].all() and mask.sum() == 100
    assert np.abs(novel.astype(int) - 90).max() <= 2  # filled from the surroundings


@pytest.mark.parametrize("args, match", [
    ((np.zeros((H, W, 3), np.uint8), np.full((H, W), np.nan), K, np.eye(4)), "no finite positive"),
    ((np.zeros((H, W, 3), np.uint8), np.zeros((H, W)), K, np.eye(4)), "no finite positive"),
    ((np.zeros((H, W, 3), np.uint8), np.ones((H, W + 1)), K, np.eye(4)), "does not match"),
    ((np.zeros((H, W, 3), np.float32), np.ones((H, W)), K, np.eye(4)), "uint8"),
    ((np.zeros((H, W), np.uint8), np.ones((H, W)), K, np.eye(4)), "uint8"),
    ((np.zeros((H, W, 3), np.uint8), np.ones((H, W), np.int32), K, np.eye(4)), "float"),
    ((np.zeros((H, W, 3), np.uint8), np.ones((H, W)), np.eye(4), np.eye(4)), "3x3"),
    ((np.zeros((H, W, 3), np.uint8), np.ones((H, W)), -K, np.eye(4)), "3x3"),
    ((np.zeros((H, W, 3), np.uint8), np.ones((H, W)), K, 2 * np.eye(4)), "rigid"),
    ((np.zeros((H, W, 3), np.uint8), np.ones((H, W)), K, np.full((4, 4), np.nan)), "finite 4x4"),
])
def test_bad_inputs_raise_value_error(args: tuple, match: str) -> None:
    for backend in (make_backend("warp"), make_backend("blank")):
        with pytest.raises(ValueError, match=match) as info:
            backend(*args)
        assert isinstance(info.value, SynthesisInputError)


def test_warp_config_rejects_bad_values() -> None:
    for kwargs in ({"splat": "gauss"}, {"inpaint": "magic"}, {"inpaint_radius": 0}, {"inpaint_scale": 0},
                   {"min_coverage": 2.0}):
        with pytest.raises(ValueError):
            WarpConfig(**kwargs)


def test_registry_builtins_user_backends_and_errors() -> None:
    assert {"render", "warp", "blank"} <= set(available_backends())
    image, depth = np.full((H, W, 3), 7, np.uint8), np.ones((H, W))
    zeros, mask = make_backend("blank")(image, depth, K, np.eye(4))
    assert not zeros.any() and mask.all() and zeros.shape == image.shape
    soft = make_backend("warp", splat="soft")
    assert soft.config.splat == "soft"
    with pytest.raises(ValueError, match="unknown backend 'genwarp'.*blank"):
        make_backend("genwarp")
    with pytest.raises(ValueError, match="env="):
        make_backend("render")

    class Inverted:
        def __init__(self, level: int = 255) -> None:
            self.level = level

        def __call__(self, image, depth, K, rel_pose):
            return self.level - image, np.zeros(image.shape[:2], bool)

    register_backend("inverted", Inverted)
    try:
        assert "inverted" in available_backends()
        out, _ = make_backend("inverted", level=10)(image, depth, K, np.eye(4))
        assert np.all(out == 3)
        with pytest.raises(ValueError, match="already registered"):
            register_backend("inverted", Inverted)
        register_backend("inverted", lambda: Inverted(20), overwrite=True)
        assert np.all(make_backend("inverted")(image, depth, K, np.eye(4))[0] == 13)
    finally:
        unregister_backend("inverted")
    assert "inverted" not in available_backends()
    with pytest.raises(ValueError, match="callable"):
        register_backend("broken", 42)  # type: ignore[arg-type]


def test_distort_is_seeded_local_and_identity_when_off() -> None:
    rng = np.random.default_rng(0)
    image = (np.indices((H, W)).sum(axis=0)[..., None] * [2, 1, 3] % 256).astype(np.uint8)
    a = distort(image, np.random.default_rng(5))
    assert np.array_equal(a, distort(image, np.random.default_rng(5)))
    assert not np.array_equal(a, distort(image, np.random.default_rng(6)))
    diff = np.abs(a.astype(int) - image)
    assert 1.0 < diff.mean() < 60.0
    off = DistortionConfig(displacement_px=0, brightness=0, contrast=0, saturation=0, hue_deg=0, blur_prob=0,
                           noise_std=0)
    assert np.abs(distort(image, rng, off).astype(int) - image).max() <= 1
    geometric = DistortionConfig(displacement_px=3.0, brightness=0, contrast=0, saturation=0, hue_deg=0,
                                 blur_prob=0, noise_std=0)
    moved = distort(image, rng, geometric)
    assert np.abs(moved.astype(int) - image).mean() > 1.0  # pixels moved, colours kept
    assert abs(moved.mean() - image.mean()) < 10
    with pytest.raises(ValueError):
        distort(image.astype(np.float32), rng)
    with pytest.raises(ValueError):
        DistortionConfig(contrast=1.5)
