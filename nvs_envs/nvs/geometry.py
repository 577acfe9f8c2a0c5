"""Camera geometry of novel-view synthesis: the local spherical frame around a pivot, rigid
transforms, projection and rotation angles.

Conventions (as :mod:`nvs_envs.cameras`): poses are camera-to-world 4x4 matrices in OpenCV
axes (x right, y down, z forward); pixel ``(i, j)`` (row, column) has its centre at
``(u, v) = (j + 0.5, i + 0.5)``; depth is metric z along the optical axis. A *relative pose*
is always ``novel_from_source``: it maps points in the source camera's frame to the novel
camera's frame (``inv(novel_cam_to_world) @ source_cam_to_world``), as GenWarp's
``rel_view_mtx``.

The local spherical frame (GenWarp's): the pivot lies on the source camera's optical axis at
distance ``d`` (the mean depth of the source image). The source camera sits at azimuth 0,
elevation 0, radius ``d``. A novel camera at ``(azimuth, elevation, d + radius_delta)`` looks
at the pivot with its "up" as close as possible to the source camera's. Positive azimuth moves
the camera to its right (source +x), positive elevation moves it up (source -y). The pose is
built in the source camera's frame and then mapped to the world, so a zero offset returns the
source pose bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nvs_envs.rotations import rotation_angle

MAX_ELEVATION_DEG = 89.0  # beyond this the look-at "up" degenerates (camera above the pivot)


@dataclass(frozen=True)
class SphericalOffset:
    """A camera position on the local sphere around the pivot, relative to the source camera."""

    azimuth_deg: float = 0.0  # + moves the camera to its right
    elevation_deg: float = 0.0  # + moves the camera up
    radius_delta: float = 0.0  # metres added to the pivot distance


def valid_depth_mask(depth: np.ndarray) -> np.ndarray:
    """Pixels whose depth is usable: finite and strictly positive."""
    d = np.asarray(depth)
    return np.isfinite(d) & (d > 0)


def pivot_distance(depth: np.ndarray) -> float:
    """Mean depth of an image (GenWarp's pivot distance), over its valid pixels only.

    NaN, inf and non-positive pixels are ignored (documented fallback); an image without any
    valid pixel raises ValueError.
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"depth must be a 2-D (H, W) array, got shape {d.shape}")
    valid = valid_depth_mask(d)
    if not valid.any():
        raise ValueError("depth has no finite positive pixel: cannot place the pivot")
    return float(d[valid].mean())


def check_rigid(T: np.ndarray, name: str = "pose") -> np.ndarray:
    """``T`` as float64 if it is a finite rigid 4x4 transform, else ValueError."""
    arr = np.asarray(T, dtype=np.float64)
    if arr.shape != (4, 4) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite 4x4 matrix, got shape {arr.shape}")
    R = arr[:3, :3]
    if not (np.allclose(arr[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-6)
            and np.linalg.det(R) > 0):
        raise ValueError(f"{name} must be rigid: [R t; 0 0 0 1] with R a rotation")
    return arr


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform ``[R t; 0 1]`` (exact transpose, no general inverse)."""
    R, t = T[:3, :3], T[:3, 3]
    out = np.eye(4)
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ t
    return out


def look_at(eye: np.ndarray, target: np.ndarray, down_hint: np.ndarray) -> np.ndarray:
    """Camera-to-parent 4x4 (OpenCV axes) at ``eye`` looking at ``target``.

    The camera's y axis (down) is ``down_hint`` projected onto the image plane: the closest
    "up" to the hint that keeps the target on the optical axis.
    """
    eye = np.asarray(eye, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - eye
    z = z / np.linalg.norm(z)
    x = np.cross(down_hint, z)
    norm = np.linalg.norm(x)
    if norm < 1e-9:
        raise ValueError("look_at: the view direction is parallel to the up hint")
    x = x / norm
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = x, y, z, eye
    return pose


def orbit_pose(pivot_dist: float, offset: SphericalOffset) -> np.ndarray:
    """Novel camera pose in the source camera's frame (``source_from_novel``)."""
    radius = pivot_dist + offset.radius_delta
    if not (np.isfinite(pivot_dist) and pivot_dist > 0):
        raise ValueError(f"pivot distance must be finite and > 0, got {pivot_dist}")
    if not radius > 0:
        raise ValueError(f"radius pivot_dist + radius_delta must be > 0, got {radius}")
    if abs(offset.elevation_deg) > MAX_ELEVATION_DEG:
        raise ValueError(f"|elevation| must be <= {MAX_ELEVATION_DEG} deg, got {offset.elevation_deg}")
    azi, ele = np.deg2rad(offset.azimuth_deg), np.deg2rad(offset.elevation_deg)
    pivot = np.array([0.0, 0.0, pivot_dist])
    eye = pivot + radius * np.array([np.cos(ele) * np.sin(azi), -np.sin(ele), -np.cos(ele) * np.cos(azi)])
    return look_at(eye, pivot, np.array([0.0, 1.0, 0.0]))


def novel_camera_pose(source_cam_to_world: np.ndarray, pivot_dist: float, offset: SphericalOffset) -> np.ndarray:
    """World pose (camera-to-world) of the novel camera at ``offset`` around the pivot."""
    return np.asarray(source_cam_to_world, dtype=np.float64) @ orbit_pose(pivot_dist, offset)


def relative_pose(source_cam_to_world: np.ndarray, novel_cam_to_world: np.ndarray) -> np.ndarray:
    """``novel_from_source``: maps source-camera points into the novel camera's frame."""
    return invert_rigid(np.asarray(novel_cam_to_world, dtype=np.float64)) @ np.asarray(source_cam_to_world,
                                                                                        dtype=np.float64)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle (degrees) of the rotation taking ``R_a`` to ``R_b``."""
    return float(np.rad2deg(rotation_angle(np.asarray(R_a).T @ np.asarray(R_b))))


def project(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) camera-frame points -> (N, 2) continuous pixel coordinates ``(u, v)``."""
    p = np.asarray(points_cam, dtype=np.float64)
    uvw = p @ np.asarray(K, dtype=np.float64).T
    return uvw[:, :2] / uvw[:, 2:3]

