"""Adaptive novel-viewpoint selection (NVSPolicy Sec. III-B).

The offset angle follows the mean depth ``d`` of the wrist image: ``theta = -w1 * d + w2``
degrees (w1 = 14, w2 = 39), clipped to ``theta_range`` (default [0, 45] deg), so a near scene
gets a larger angle (d = 0.3 m -> 34.8 deg, d = 1.0 m -> 25 deg). The paper does not say along
which axis theta is applied, so the direction (azimuth, elevation, or a random one of the two)
and the sign (+1, -1 or random) are parameters; a small seeded uniform perturbation of the
camera location (``jitter_deg`` on both angles, ``jitter_m`` on the radius) is added on top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nvs_envs.nvs.geometry import SphericalOffset, check_rigid, invert_rigid, orbit_pose, pivot_distance

DIRECTIONS = ("azimuth", "elevation", "random")
W1, W2 = 14.0, 39.0
THETA_RANGE = (0.0, 45.0)


def adaptive_theta(mean_depth: float, w1: float = W1, w2: float = W2,
                   theta_range: tuple[float, float] = THETA_RANGE) -> float:
    """The paper's adaptive angle ``clip(-w1 * d + w2, *theta_range)`` in degrees."""
    return float(np.clip(-w1 * mean_depth + w2, *theta_range))


@dataclass(frozen=True)
class ViewpointConfig:
    """How a novel viewpoint is chosen from the wrist camera and its depth."""

    angle: float | str = "adaptive"  # "adaptive" or a fixed angle in degrees, [0, 89]
    direction: str = "azimuth"  # "azimuth", "elevation" or "random" (one of the two per draw)
    sign: int | str = "random"  # +1, -1 or "random"
    w1: float = W1
    w2: float = W2
    theta_range: tuple[float, float] = THETA_RANGE  # clip range of the adaptive angle
    jitter_deg: float = 2.0  # uniform perturbation of azimuth and elevation, +- degrees
    jitter_m: float = 0.005  # uniform perturbation of the radius, +- metres

    def __post_init__(self) -> None:
        if isinstance(self.angle, str):
            if self.angle != "adaptive":
                raise ValueError(f"angle must be 'adaptive' or degrees, got {self.angle!r}")
        elif not (np.isfinite(self.angle) and 0.0 <= self.angle <= 89.0):
            raise ValueError(f"a fixed angle must lie in [0, 89] degrees, got {self.angle}")
        if self.direction not in DIRECTIONS:
            raise ValueError(f"unknown direction {self.direction!r}; valid: {', '.join(DIRECTIONS)}")
        if self.sign not in (1, -1, "random"):
            raise ValueError(f"sign must be +1, -1 or 'random', got {self.sign!r}")
        lo, hi = self.theta_range
        if not 0.0 <= lo <= hi <= 89.0:
            raise ValueError(f"theta_range must satisfy 0 <= lo <= hi <= 89, got {self.theta_range}")
        if self.jitter_deg < 0 or self.jitter_m < 0:
            raise ValueError("jitter_deg and jitter_m must be >= 0")


@dataclass(frozen=True)
class Viewpoint:
    """A chosen novel camera: its angle, spherical offset and poses."""

    theta_deg: float  # nominal offset angle before the jitter
    offset: SphericalOffset  # the actual offset, jitter included
    pivot_distance: float  # metres from the source camera to the pivot
    cam_to_world: np.ndarray  # novel camera pose (OpenCV axes)
    relative_pose: np.ndarray  # novel_from_source


def choose_theta(mean_depth: float, config: ViewpointConfig) -> float:
    """Nominal offset angle in degrees: adaptive in the mean depth, or the fixed angle."""
    if config.angle == "adaptive":
        return adaptive_theta(mean_depth, config.w1, config.w2, config.theta_range)
    return float(config.angle)


def select_viewpoint(depth: np.ndarray, source_cam_to_world: np.ndarray, rng: np.random.Generator,
                     config: ViewpointConfig = ViewpointConfig()) -> Viewpoint:
    """Pick the novel camera for a source camera pose and its depth image.

    Draws from ``rng`` in a fixed order (direction, sign, jitter) whatever the config, so
    that the same seed gives the same stream for every angle setting.
    """
    source = check_rigid(source_cam_to_world, "source_cam_to_world")
    d = pivot_distance(depth)
    theta = choose_theta(d, config)
    pick_elevation = rng.random() < 0.5
    random_sign = 1.0 if rng.random() < 0.5 else -1.0
    jitter = rng.uniform(-1.0, 1.0, size=3) * np.array([config.jitter_deg, config.jitter_deg, config.jitter_m])
    sign = random_sign if config.sign == "random" else float(config.sign)
    elevation = config.direction == "elevation" or (config.direction == "random" and pick_elevation)
    azi, ele = (0.0, sign * theta) if elevation else (sign * theta, 0.0)
    offset = SphericalOffset(azi + jitter[0], ele + jitter[1], float(jitter[2]))
    local = orbit_pose(d, offset)  # source_from_novel; its inverse is exact for a zero offset
    pose = source @ local
    return Viewpoint(theta, offset, d, pose, invert_rigid(local))
