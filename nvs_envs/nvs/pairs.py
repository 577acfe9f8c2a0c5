"""Training pairs for the cycle-consistent VAE (NVSPolicy Sec. III-C).

A pair is one simulator state seen from the wrist camera and from a novel camera near it
(chosen by :func:`nvs_envs.nvs.viewpoint.select_viewpoint`, rendered by the simulator or
synthesized by a backend), each then corrupted independently by :func:`distort` so that the
encoder learns to ignore the kind of artifacts a synthesized view has. The distortions, all drawn from the caller's
``np.random.Generator``:

- local geometry: a smooth random displacement field (Gaussian displacements on a coarse
  ``grid x grid`` lattice, std ``displacement_px`` pixels, bicubically upsampled) applied with
  ``cv2.remap``: wobbly edges and locally stretched texture, as in warped/generated images;
- appearance: brightness (additive), contrast (around the image mean), saturation, a hue
  rotation about the grey axis, an optional Gaussian blur, and Gaussian pixel noise.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from nvs_envs.nvs.backends import make_backend
from nvs_envs.nvs.base import SynthesisBackend, check_outputs, uses_static
from nvs_envs.nvs.fused import static_view
from nvs_envs.nvs.viewpoint import Viewpoint, ViewpointConfig, select_viewpoint


@dataclass(frozen=True)
class DistortionConfig:
    """Strength of the random distortions of :func:`distort` (all zero: identity)."""

    displacement_px: float = 1.5  # std of the coarse displacement field, pixels
    grid: int = 5  # coarse lattice cells per side (smaller: smoother distortion)
    brightness: float = 0.1  # additive, uniform +- this fraction of 255
    contrast: float = 0.15  # factor uniform in 1 +- this
    saturation: float = 0.2  # factor uniform in 1 +- this
    hue_deg: float = 6.0  # rotation about the grey axis, uniform +- degrees
    blur_prob: float = 0.3  # probability of a Gaussian blur
    blur_sigma: tuple[float, float] = (0.3, 1.0)  # its sigma range, pixels
    noise_std: float = 3.0  # Gaussian pixel noise, grey levels

    def __post_init__(self) -> None:
        values = (self.displacement_px, self.brightness, self.contrast, self.saturation, self.hue_deg,
                  self.noise_std, *self.blur_sigma)
        if min(values) < 0 or self.grid < 1 or not 0 <= self.blur_prob <= 1 or self.contrast >= 1 \
                or self.saturation >= 1 or self.blur_sigma[0] > self.blur_sigma[1]:
            raise ValueError(f"invalid DistortionConfig {self}")


@dataclass(frozen=True)
class ViewPair:
    """One state from two cameras: clean renders, their distorted versions and the novel viewpoint."""

    wrist: np.ndarray  # distorted wrist image (H, W, 3) uint8
    novel: np.ndarray  # distorted novel image (H, W, 3) uint8
    wrist_clean: np.ndarray
    novel_clean: np.ndarray
    viewpoint: Viewpoint


def _hue_matrix(angle_deg: float) -> np.ndarray:
    """RGB rotation by ``angle_deg`` about the grey axis (1, 1, 1)/sqrt(3) (Rodrigues)."""
    a = np.deg2rad(angle_deg)
    k = np.full(3, 1 / np.sqrt(3))
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(a) * kx + (1 - np.cos(a)) * (kx @ kx)


def distort(image: np.ndarray, rng: np.random.Generator, config: DistortionConfig = DistortionConfig()
            ) -> np.ndarray:
    """A randomly distorted copy of a (H, W, 3) uint8 image (see the module docstring).

    Draws from ``rng`` in a fixed order and amount, whatever the config, so one seed gives
    one stream.
    """
    img = np.asarray(image)
    if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"image must be (H, W, 3) uint8, got {img.shape} {img.dtype}")
    h, w = img.shape[:2]
    c = config
    coarse = rng.normal(0.0, 1.0, (c.grid + 1, c.grid + 1, 2)).astype(np.float32) * c.displacement_px
    brightness, contrast, saturation, hue = rng.uniform(-1.0, 1.0, 4) * [c.brightness * 255, c.contrast,
                                                                         c.saturation, c.hue_deg]
    blur = rng.random() < c.blur_prob
    sigma = rng.uniform(*c.blur_sigma)
    noise = rng.normal(0.0, 1.0, img.shape).astype(np.float32) * c.noise_std

    field = cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC)
    map_x = np.arange(w, dtype=np.float32)[None, :] + field[..., 0]
    map_y = np.arange(h, dtype=np.float32)[:, None] + field[..., 1]
    out = cv2.remap(img, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT).astype(np.float32)
    mean = out.mean()
    out = (out - mean) * (1.0 + contrast) + mean + brightness
    grey = out.mean(axis=2, keepdims=True)
    out = grey + (out - grey) * (1.0 + saturation)
    out = out @ _hue_matrix(hue).T.astype(np.float32)
    if blur and sigma > 0:
        out = cv2.GaussianBlur(out, (0, 0), sigma)
    return np.clip(out + noise + 0.5, 0, 255).astype(np.uint8)


def make_view_pair(env: Any, rng: np.random.Generator, viewpoint: ViewpointConfig = ViewpointConfig(),
                   distortion: DistortionConfig = DistortionConfig(),
                   backend: str | SynthesisBackend | None = None) -> ViewPair:
    """Render the env's current state from the wrist camera and a novel camera, then distort both.

    ``env`` is a desk env (wrapped or not): its unwrapped env gives ``render_named``,
    ``camera_info`` and ``render_pose``. The state is not changed. With ``backend`` (a
    registered name such as ``"warp"`` or ``"fused"``, or a backend) the novel image is that
    backend's synthesis from the wrist frame (and the static one, for a backend that reads it)
    instead of the simulator's render; the random stream is the same either way.
    """
    unwrapped = getattr(env, "unwrapped", env)
    wrist, depth = unwrapped.render_named("gripper", depth=True)
    info = unwrapped.camera_info("gripper")
    vp = select_viewpoint(depth, info.cam_to_world, rng, viewpoint)
    if backend is None:
        novel, _ = unwrapped.render_pose(vp.cam_to_world, info.fovy, info.width, info.height)
    else:
        synthesize = make_backend(backend, env=unwrapped) if isinstance(backend, str) else backend
        extra = {"static": static_view(unwrapped, vp.cam_to_world)} if uses_static(synthesize) else {}
        novel, _ = check_outputs(*synthesize(wrist, depth, info.K, vp.relative_pose, **extra), wrist.shape[:2])
    return ViewPair(distort(wrist, rng, distortion), distort(novel, rng, distortion), wrist, novel, vp)
