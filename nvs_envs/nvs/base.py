"""The synthesis-backend interface and the checks every backend applies to its inputs.

A backend is any callable ``(image, depth, K, rel_pose) -> (novel_image, hole_mask)``:

- ``image``: (H, W, 3) uint8, top row first: the source (wrist) view;
- ``depth``: (H, W) float metres along the optical axis, same H, W. NaN, inf and values <= 0
  mark pixels without depth; a backend must not use them (``warp`` treats them as holes) but
  at least one pixel must be valid;
- ``K``: 3x3 pinhole intrinsics shared by the source and the novel camera;
- ``rel_pose``: 4x4 rigid ``novel_from_source`` (see :mod:`nvs_envs.nvs.geometry`).

It returns the novel view, (H, W, 3) uint8, and a (H, W) bool mask that is True where the
pixel is not observed in the source image (filled by inpainting, or blank).

A backend whose ``uses_static`` attribute is True (``fused``) also reads the desk's static
camera: it is called with the keyword ``static``, a :class:`CameraView` of the same instant
posed relative to the same novel camera. Callers (the wrapper, the view pairs, the benchmarks)
gather that frame only for such backends (:func:`uses_static`), so a plain four-argument
callable stays a valid backend.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from nvs_envs.errors import NvsEnvsError
from nvs_envs.nvs.geometry import check_rigid, valid_depth_mask


class SynthesisInputError(NvsEnvsError, ValueError):
    """An image, depth map, intrinsics or pose does not fit the synthesis interface."""


class SynthesisBackend(Protocol):
    """What :func:`nvs_envs.nvs.make_backend` returns and a user-registered factory must build."""

    def __call__(self, image: np.ndarray, depth: np.ndarray, K: np.ndarray,
                 rel_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        ...


@dataclass(frozen=True, eq=False)
class CameraView:
    """One more calibrated RGB-D frame of the scene, from a camera other than the source."""

    image: np.ndarray  # (h, w, 3) uint8, any size
    depth: np.ndarray  # (h, w) float metres along its optical axis; NaN, inf, <= 0: no depth
    K: np.ndarray  # its own 3x3 pinhole intrinsics
    rel_pose: np.ndarray  # 4x4 novel_from_view


def uses_static(backend: Any) -> bool:
    """Whether ``backend`` is to be called with ``static=`` (see the module docstring)."""
    return bool(getattr(backend, "uses_static", False))


def check_inputs(image: np.ndarray, depth: np.ndarray, K: np.ndarray, rel_pose: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Validated copies-or-views of the four inputs (uint8, float64, float64, float64).

    Raises :class:`SynthesisInputError` (a ValueError) with what is wrong.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise SynthesisInputError(f"image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    dep = np.asarray(depth)
    if dep.dtype.kind != "f":
        raise SynthesisInputError(f"depth must be a float array in metres, got dtype {dep.dtype}")
    if dep.shape != img.shape[:2]:
        raise SynthesisInputError(f"depth shape {dep.shape} does not match image shape {img.shape[:2]}")
    if not valid_depth_mask(dep).any():
        raise SynthesisInputError("depth has no finite positive pixel")
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0 \
            or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
        raise SynthesisInputError(f"K must be a finite 3x3 pinhole matrix with positive focal lengths, got {k}")
    try:
        pose = check_rigid(rel_pose, "rel_pose")
    except ValueError as err:
        raise SynthesisInputError(str(err)) from None
    return img, dep.astype(np.float64, copy=False), k, pose


def check_outputs(novel: np.ndarray, mask: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """A backend's result as (uint8 image, bool mask) of ``shape``, else SynthesisInputError.

    Used on user-supplied backends, whose output the wrapper cannot trust.
    """
    novel, mask = np.asarray(novel), np.asarray(mask)
    if novel.dtype != np.uint8 or novel.shape != (*shape, 3):
        raise SynthesisInputError(f"backend image must be {(*shape, 3)} uint8, got {novel.shape} {novel.dtype}")
    if mask.shape != shape:
        raise SynthesisInputError(f"backend mask must have shape {shape}, got {mask.shape}")
    return novel, mask.astype(bool, copy=False)


class BlankBackend:
    """Zeros with every pixel masked: the paper's "w/o NS" ablation."""

    def __call__(self, image: np.ndarray, depth: np.ndarray, K: np.ndarray,
                 rel_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        img, _, _, _ = check_inputs(image, depth, K, rel_pose)
        return np.zeros_like(img), np.ones(img.shape[:2], dtype=bool)
