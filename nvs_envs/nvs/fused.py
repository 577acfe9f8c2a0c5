"""The ``fused`` backend: the novel wrist view from the wrist and the static RGB-D frames together.

The desk's static camera sees most of what the wrist view's disocclusions hide. Both frames
are forward-warped into the novel camera (vectorised; the static one in float32 through
OpenCV, as it has several times the wrist's pixels) and z-buffered together, per pixel:

- where a wrist point lands, the wrist's nearest point (``warp``'s hard z-buffer) wins, so
  where both views agree in depth, or the static surface lies behind, the pixel is the wrist's;
- where no wrist point lands, the static's nearest point fills it;
- where the static surface is the nearer one, it wins only if it is nearer by more than
  ``occlusion_margin`` (relative) all around the pixel: the farthest static depth over a
  ``(2 r + 1)``-pixel square (``r = max_footprint // 2``) against the nearest wrist depth over
  a 3 x 3 one. Together they reach ``r + 1`` pixels, as far as a static square can overshoot
  the silhouette of its surface. So only an occluder that the wrist never saw (outside its
  view) covers what it saw; a static square's overshoot, or a slit that the wrist sees
  through and the coarser static view does not resolve, leaves the wrist's pixels alone, and
  at the source pose the result is the wrist image.

A static point is splatted to a ``k x k`` square, ``k`` the size of one static pixel at the
target, ``ceil((f_novel / z_novel) * (z_static / f_static))`` clipped to ``[1, max_footprint]``
(foreshortening ignored; crack filling closes what that leaves): the desk's static camera is
4 m away, so near the wrist camera (on the gripper) its pixels are larger than the novel
camera's. What neither view covers is crack-filled and inpainted as in ``warp`` and is the mask.

Invalid depths (NaN, inf, <= 0) in either frame are not warped; either depth without any valid
pixel is a :class:`~nvs_envs.nvs.base.SynthesisInputError`, as for ``warp``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from nvs_envs.nvs.base import CameraView, SynthesisInputError, check_inputs
from nvs_envs.nvs.geometry import relative_pose, valid_depth_mask
from nvs_envs.nvs.warp import MIN_Z, WarpConfig, fill_holes, splat_hard, warp_points, zbuffer


@dataclass(frozen=True)
class FusedConfig:
    """Merging and hole-filling settings of the ``fused`` backend."""

    fill: WarpConfig = WarpConfig()  # crack filling and inpainting (hard splats only)
    occlusion_margin: float = 0.05  # the static overrides the wrist when nearer by this fraction of its depth
    max_footprint: int = 3  # largest side (pixels) of a static point's square splat

    def __post_init__(self) -> None:
        if self.fill.splat != "hard":
            raise ValueError("fused z-buffers hard splats: its fill config must have splat='hard'")
        if not 0 <= self.occlusion_margin < 1 or self.max_footprint < 1:
            raise ValueError(f"invalid FusedConfig {self}")


@functools.lru_cache(maxsize=4)
def _pixel_grid(h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """(h, w) float32 column and row coordinates of the pixel centres (read-only, cached)."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float32) + 0.5, np.arange(h, dtype=np.float32) + 0.5)
    u.flags.writeable = v.flags.writeable = False
    return u, v


def _project(depth: np.ndarray, K: np.ndarray, T: np.ndarray, K_novel: np.ndarray, h: int, w: int, margin: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixels of a frame -> novel ``(u, v)``, inverse depths in the novel camera and in the frame,
    and flat source indices of the points in front of the novel camera that land within
    ``margin`` pixels of its (h, w) image.

    In float32 through OpenCV (the static frame has several times the wrist's pixels): the
    input ``(u, v, 1/z)`` per pixel maps through one 4 x 4 matrix to ``(u', v', 1/z')``.
    """
    A = K_novel @ T[:3, :3] @ np.linalg.inv(K)  # novel homogeneous pixel = z * A [u, v, 1] + b
    b = K_novel @ T[:3, 3]
    M = np.zeros((4, 4))
    M[[0, 1, 3], 0], M[[0, 1, 3], 1], M[[0, 1, 3], 2], M[[0, 1, 3], 3] = A[:, 0], A[:, 1], b, A[:, 2]
    M[2, 2] = 1.0
    inv = np.full(depth.shape, np.nan, np.float32)  # NaN fails the range test below, and so does 1/inf = 0
    np.divide(1.0, depth, out=inv, where=depth > 0)
    out = cv2.perspectiveTransform(cv2.merge([*_pixel_grid(*depth.shape), inv]), M)
    lo, hi = (-margin, -margin, float(np.finfo(np.float32).tiny)), (w + margin, h + margin, 1.0 / MIN_Z)
    keep = np.flatnonzero(cv2.inRange(out, lo, hi).astype(bool))  # numpy finds a bool's nonzeros much faster
    u, v, inv_novel = np.take(out.reshape(-1, 3), keep, axis=0).T.copy()  # contiguous columns
    return u, v, inv_novel, inv.ravel()[keep], keep


def _footprint_splat(u: np.ndarray, v: np.ndarray, side: np.ndarray, pad: int, width: int
                     ) -> tuple[np.ndarray, np.ndarray | None]:
    """Flat indices into a canvas ``width`` pixels wide, the image with ``pad`` pixels around it,
    of the ``side x side`` squares centred on ``(u, v)`` (image pixels), and the point index of
    each (None: the points in order).

    Every square holds the pixel that contains its point; the few points with ``side > 1`` add
    the rest of their square. ``pad`` keeps every square on the canvas: no bounds tests.
    """
    x = (u + pad).astype(np.int32)  # positive: truncation is floor
    y = (v + pad).astype(np.int32)
    lin = y * width + x
    big = np.flatnonzero(side > 1)
    if not big.size:
        return lin, None
    s = side[big, None, None]
    offsets = np.arange(int(s.max()))
    dx, dy = offsets[None, None, :], offsets[None, :, None]
    keep = np.broadcast_to((dx < s) & (dy < s), (len(big), len(offsets), len(offsets)))
    x0 = np.floor(u[big, None, None] + (pad + 0.5 * (1 - s))).astype(np.int32)
    y0 = np.floor(v[big, None, None] + (pad + 0.5 * (1 - s))).astype(np.int32)
    square = np.broadcast_to((y0 + dy) * width + x0 + dx, keep.shape)[keep]
    return (np.concatenate([lin, square]),
            np.concatenate([np.arange(len(u)), np.broadcast_to(big[:, None, None], keep.shape)[keep]]))


def fused_warp(image: np.ndarray, depth: np.ndarray, K: np.ndarray, rel_pose: np.ndarray, static: CameraView,
               config: FusedConfig = FusedConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Warp the wrist frame and the ``static`` frame to the camera ``rel_pose`` (novel_from_source)
    and merge them (see the module docstring).

    Returns the novel image (H, W, 3) uint8 at the wrist's size and intrinsics ``K``, and the
    hole mask (H, W) bool (True: neither view covers the pixel; inpainted).
    """
    img, dep, k, T = check_inputs(image, depth, K, rel_pose)
    if not isinstance(static, CameraView):
        raise SynthesisInputError(f"fused needs the static camera's frame as static=CameraView(...), got {static!r}")
    try:
        s_img, _, s_k, s_T = check_inputs(static.image, static.depth, static.K, static.rel_pose)
    except SynthesisInputError as err:
        raise SynthesisInputError(f"static view: {err}") from None
    h, w = img.shape[:2]
    wrist, wrist_z = splat_hard(*warp_points(dep, valid_depth_mask(dep), k, T), img)

    kmax = config.max_footprint
    su, sv, s_inv, s_src_inv, s_src = _project(np.asarray(static.depth), s_k, s_T, k, h, w, kmax / 2)
    scale = np.float32(max(k[0, 0] / s_k[0, 0], k[1, 1] / s_k[1, 1]))  # novel pixels per static pixel at equal depth
    side = np.clip(np.ceil(scale * s_inv / s_src_inv), 1, kmax).astype(np.int32)
    pad = kmax + 1  # the squares of the points within kmax / 2 of the image stay within this
    s_lin, point = _footprint_splat(su, sv, side, pad, w + 2 * pad)
    sz = 1.0 / s_inv
    if point is not None:
        sz, s_src = sz[point], s_src[point]
    canvas, canvas_z = zbuffer(s_lin, sz, s_src, s_img, h + 2 * pad, w + 2 * pad)
    reach = 2 * (kmax // 2) + 1  # with the wrist's 3 x 3: a splat's overshoot past a silhouette
    farthest = cv2.dilate(canvas_z, np.ones((reach, reach), np.uint8))[pad:pad + h, pad:pad + w]
    static_img, static_z = canvas[pad:pad + h, pad:pad + w], canvas_z[pad:pad + h, pad:pad + w]

    has_wrist, has_static = np.isfinite(wrist_z), np.isfinite(static_z)
    nearest = cv2.erode(wrist_z.astype(np.float32), np.ones((3, 3), np.uint8), borderType=cv2.BORDER_REPLICATE)
    occludes = has_wrist & (farthest < (1.0 - config.occlusion_margin) * nearest)
    use_static = (has_static & ~has_wrist) | occludes
    out = np.where(use_static[..., None], static_img, wrist)
    return fill_holes(out, has_wrist | has_static, config.fill)


class FusedBackend:
    """:func:`fused_warp` with a fixed :class:`FusedConfig`, as a synthesis backend that reads the
    static camera (``uses_static``)."""

    uses_static = True

    def __init__(self, config: FusedConfig = FusedConfig()) -> None:
        self.config = config

    def __call__(self, image: np.ndarray, depth: np.ndarray, K: np.ndarray, rel_pose: np.ndarray, *,
                 static: CameraView) -> tuple[np.ndarray, np.ndarray]:
        return fused_warp(image, depth, K, rel_pose, static, self.config)


def static_view(env: Any, novel_cam_to_world: np.ndarray, observation: dict[str, Any] | None = None) -> CameraView:
    """The env's static camera frame now, posed relative to the novel camera ``novel_cam_to_world``.

    The image and depth come from ``observation`` (``rgb_static`` / ``depth_static``, obs_mode
    ``rgbd``) when it has them, else from one RGB-D render of the static camera. ``env`` is a
    desk env, wrapped or not; intrinsics and pose are its ``camera_info("static")``.
    """
    unwrapped = getattr(env, "unwrapped", env)
    obs = observation or {}
    if "depth_static" in obs:
        rgb, depth = obs["rgb_static"], obs["depth_static"]
    else:
        rgb, depth = unwrapped.render_named("static", depth=True)
    cam = unwrapped.camera_info("static")
    return CameraView(rgb, depth, cam.K, relative_pose(cam.cam_to_world, novel_cam_to_world))
