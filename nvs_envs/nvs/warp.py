"""The ``warp`` backend: single-image novel-view synthesis by depth-based forward warping.

Every source pixel with a valid depth is unprojected through its centre, moved into the
novel camera by ``rel_pose`` and splatted into the novel image (vectorised, no per-pixel
Python loop):

- ``hard``: to the pixel that contains its projection; a z-buffer keeps the nearest point;
- ``soft``: bilinearly to the four nearest pixel centres with GenWarp's softmax weights
  ``exp(T * (n - 1))``, ``n`` the inverse depth ``0.5 / z`` min-max normalised over the image
  (T = 10 as GenWarp), so nearer points dominate without a hard decision.

Pixels that receive nothing are holes. One-pixel cracks (the holes that a morphological
closing of the covered area removes) are filled with the mean of their covered neighbours;
the remaining holes (disocclusions, parts never seen) are filled by ``cv2.inpaint`` (Telea or
Navier-Stokes) and returned as the mask. By default the inpainting runs at half resolution
(covered pixels averaged down, the fill upsampled bilinearly into the holes): on the desk's
wrist views this is twice as fast as at full resolution and about 0.2 dB closer to the
rendered ground truth, since most holes are large and smooth fills suit them. The smeared
fill and the stretched texture are the "imperfect synthesized image" that the policy's
feature disentanglement is meant to absorb.

Depth clipped at the camera's far plane is warped as if the surface were there (the small
parallax of distant points makes this a mild error); NaN, inf and non-positive depths are
not warped at all.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from nvs_envs.nvs.base import check_inputs
from nvs_envs.nvs.geometry import valid_depth_mask

SPLATS = ("hard", "soft")
INPAINTS = {"telea": cv2.INPAINT_TELEA, "ns": cv2.INPAINT_NS, "none": None}
MIN_Z = 1e-3  # points closer than this to the novel camera's image plane are dropped (m)


@dataclass(frozen=True)
class WarpConfig:
    """Splatting and hole-filling settings of the ``warp`` backend."""

    splat: str = "hard"  # "hard" (nearest + z-buffer) or "soft" (GenWarp's softmax splat)
    temperature: float = 10.0  # soft: weight exp(T * (n - 1)) of normalised inverse depth n
    min_coverage: float = 0.1  # soft: a pixel whose bilinear weights sum below this is a hole
    crack_kernel: int = 3  # size of the closing that finds cracks; 0 or 1 disables crack filling
    inpaint: str = "telea"  # "telea", "ns" or "none" (holes stay black)
    inpaint_radius: float = 3.0  # pixels of the (downscaled) image
    inpaint_scale: int = 2  # inpaint at 1/scale resolution, then upsample into the holes (1: full)

    def __post_init__(self) -> None:
        if self.splat not in SPLATS:
            raise ValueError(f"unknown splat {self.splat!r}; valid: {', '.join(SPLATS)}")
        if self.inpaint not in INPAINTS:
            raise ValueError(f"unknown inpaint {self.inpaint!r}; valid: {', '.join(INPAINTS)}")
        if self.temperature < 0 or not 0 <= self.min_coverage <= 1 or self.crack_kernel < 0 \
                or self.inpaint_radius <= 0 or self.inpaint_scale < 1:
            raise ValueError(f"invalid WarpConfig {self}")


def warp_points(depth: np.ndarray, valid: np.ndarray, K: np.ndarray, T: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Source pixels -> novel-camera ``(u, v, z)`` of the points in front of it, and their
    flat source indices (per-coordinate 1-D arrays: faster than (N, 3) masking)."""
    h, w = depth.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    z = np.where(valid, depth, 1.0).ravel()
    rx = np.tile((np.arange(w) + 0.5 - cx) / fx, h) * z
    ry = np.repeat((np.arange(h) + 0.5 - cy) / fy, w) * z
    R, t = T[:3, :3], T[:3, 3]
    zn = R[2, 0] * rx + R[2, 1] * ry + R[2, 2] * z + t[2]
    keep = np.flatnonzero(valid.ravel() & (zn > MIN_Z))
    rx, ry, z, zn = rx[keep], ry[keep], z[keep], zn[keep]
    xn = R[0, 0] * rx + R[0, 1] * ry + R[0, 2] * z + t[0]
    yn = R[1, 0] * rx + R[1, 1] * ry + R[1, 2] * z + t[1]
    return fx * xn / zn + cx, fy * yn / zn + cy, zn, keep


def splat_hard(u: np.ndarray, v: np.ndarray, z: np.ndarray, src: np.ndarray, image: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray]:
    """Nearest-pixel splat with a z-buffer -> (H, W, 3) float32 image, (H, W) depth (inf: uncovered)."""
    h, w = image.shape[:2]
    inside = np.flatnonzero((u >= 0) & (u < w) & (v >= 0) & (v < h))
    lin = v[inside].astype(np.intp) * w + u[inside].astype(np.intp)  # truncation = floor here
    return zbuffer(lin, z[inside], src[inside], image, h, w)


def zbuffer(lin: np.ndarray, z: np.ndarray, src: np.ndarray, image: np.ndarray, h: int, w: int
            ) -> tuple[np.ndarray, np.ndarray]:
    """Keep the nearest of the points splatted to flat pixel indices ``lin`` (depth ``z``, colour
    ``image``'s flat pixel ``src``) -> (h, w, 3) float32 image (zero where empty) and (h, w)
    depth buffer of ``z``'s dtype (inf where empty)."""
    zbuf = np.full(h * w, np.inf, z.dtype)  # one dtype: minimum.at is several times slower when casting
    np.minimum.at(zbuf, lin, z)
    winners = z <= zbuf[lin]  # the nearest point of each pixel (ties: equal depth, any of them)
    target, colors = lin[winners], np.take(image.reshape(-1, 3), src[winners], axis=0)
    out = np.zeros((h * w, 3), np.float32)
    for c in range(3):  # per channel: numpy scatters and gathers whole rows several times slower
        out[target, c] = colors[:, c]
    return out.reshape(h, w, 3), zbuf.reshape(h, w)


def _splat_soft(u: np.ndarray, v: np.ndarray, z: np.ndarray, src: np.ndarray, image: np.ndarray,
                temperature: float, min_coverage: float) -> tuple[np.ndarray, np.ndarray]:
    """Bilinear softmax splat (GenWarp) -> (H, W, 3) float32 image, (H, W) covered."""
    h, w = image.shape[:2]
    x, y = u - 0.5, v - 0.5  # continuous pixel index
    near = np.flatnonzero((x > -1) & (x < w) & (y > -1) & (y < h))
    x, y, z, src = x[near], y[near], z[near], src[near]
    inv = 0.5 / z
    inv = (inv - inv.min()) / (inv.max() - inv.min() + 1e-6)
    importance = np.exp(temperature * (inv - 1.0))
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = x - x0, y - y0
    x0, y0 = x0.astype(np.intp), y0.astype(np.intp)
    dump = h * w  # bin of the corners that fall outside the image
    lin = np.concatenate([np.where((x0 + dx >= 0) & (x0 + dx < w) & (y0 + dy >= 0) & (y0 + dy < h),
                                   (y0 + dy) * w + x0 + dx, dump) for dy in (0, 1) for dx in (0, 1)])
    bil = np.concatenate([(1 - fx) * (1 - fy), fx * (1 - fy), (1 - fx) * fy, fx * fy])
    weight = bil * np.tile(importance, 4)
    colors = np.tile(image.reshape(-1, 3)[src], (4, 1))
    n = dump + 1
    coverage = np.bincount(lin, bil, n)[:-1]
    total = np.bincount(lin, weight, n)[:-1]
    acc = np.stack([np.bincount(lin, weight * colors[:, c], n)[:-1] for c in range(3)], axis=1)
    covered = (coverage >= min_coverage) & (total > 0)
    out = np.zeros((h * w, 3), np.float32)
    out[covered] = acc[covered] / total[covered, None]
    return out.reshape(h, w, 3), covered.reshape(h, w)


def _fill_cracks(img: np.ndarray, covered: np.ndarray, kernel: int) -> np.ndarray:
    """Fill the holes that a closing removes with the mean of their covered neighbours (in place,
    ``img`` is zero where uncovered); returns the new covered mask."""
    cov = covered.view(np.uint8)
    closed = cv2.morphologyEx(cov, cv2.MORPH_CLOSE, np.ones((kernel, kernel), np.uint8))
    cracks = closed.view(bool) & ~covered
    if not cracks.any():
        return covered
    num = cv2.boxFilter(img, cv2.CV_32F, (kernel, kernel), normalize=False)
    den = cv2.boxFilter(cov, cv2.CV_32F, (kernel, kernel), normalize=False)
    img[cracks] = num[cracks] / den[cracks, None]  # den > 0: a closed pixel has a covered neighbour
    return covered | cracks


def forward_warp(image: np.ndarray, depth: np.ndarray, K: np.ndarray, rel_pose: np.ndarray,
                 config: WarpConfig = WarpConfig()) -> tuple[np.ndarray, np.ndarray]:
    """Warp ``image`` with its ``depth`` to the camera ``rel_pose`` (novel_from_source).

    Returns the novel image (H, W, 3) uint8 and the hole mask (H, W) bool (True: inpainted).
    Pixels with invalid depth (NaN, inf, <= 0) are not splatted: they become holes if nothing
    else lands there.
    """
    img, dep, k, T = check_inputs(image, depth, K, rel_pose)
    u, v, z, src = warp_points(dep, valid_depth_mask(dep), k, T)
    if config.splat == "hard":
        out, zbuf = splat_hard(u, v, z, src, img)
        covered = np.isfinite(zbuf)
    else:
        out, covered = _splat_soft(u, v, z, src, img, config.temperature, config.min_coverage)
    return fill_holes(out, covered, config)


def fill_holes(out: np.ndarray, covered: np.ndarray, config: WarpConfig) -> tuple[np.ndarray, np.ndarray]:
    """Splatted float image (zero where not ``covered``) -> uint8 image with its cracks closed and
    the remaining holes inpainted per ``config``, and the hole mask (True: inpainted)."""
    if config.crack_kernel > 1:
        covered = _fill_cracks(out, covered, config.crack_kernel)
    novel = np.clip(out + 0.5, 0, 255).astype(np.uint8)
    holes = ~covered
    flag = INPAINTS[config.inpaint]
    if flag is not None and holes.any():
        _inpaint(novel, out, covered, flag, config.inpaint_radius, config.inpaint_scale)
    return novel, holes


def _inpaint(novel: np.ndarray, out: np.ndarray, covered: np.ndarray, flag: int, radius: float, scale: int) -> None:
    """Fill the holes of ``novel`` in place with ``cv2.inpaint`` at 1/``scale`` resolution.

    ``out`` is the float image, zero where not covered: averaging it down with the coverage
    gives the small image's colours, and a small pixel is a hole when less than half covered.
    """
    holes = ~covered
    if scale == 1:
        novel[...] = cv2.inpaint(novel, holes.view(np.uint8), radius, flag)
        return
    h, w = covered.shape
    size = (-(-w // scale), -(-h // scale))
    cov = covered.astype(np.float32)
    den = cv2.resize(cov, size, interpolation=cv2.INTER_AREA)
    num = cv2.resize(out, size, interpolation=cv2.INTER_AREA)
    small = np.clip(num / np.maximum(den, 1e-6)[..., None] + 0.5, 0, 255).astype(np.uint8)
    filled = cv2.inpaint(small, (den < 0.5).view(np.uint8), radius, flag)
    novel[holes] = cv2.resize(filled, (w, h), interpolation=cv2.INTER_LINEAR)[holes]


class WarpBackend:
    """:func:`forward_warp` with a fixed :class:`WarpConfig`, as a synthesis backend."""

    def __init__(self, config: WarpConfig = WarpConfig()) -> None:
        self.config = config

    def __call__(self, image: np.ndarray, depth: np.ndarray, K: np.ndarray,
                 rel_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return forward_warp(image, depth, K, rel_pose, self.config)
