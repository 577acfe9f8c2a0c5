"""Synthesis backends by name, and the registry that lets users add their own.

Built in:

- ``render``: the simulator renders the novel camera (ground truth, an upper bound). It needs
  ``env``: anything with ``camera_info(name).cam_to_world`` and ``render_pose(cam_to_world,
  fovy_deg, width, height)`` in the simulator state that produced the image (the unwrapped
  :class:`nvs_envs.envs.DeskEnv`); the image and depth only give the size.
- ``warp``: depth-based forward warping + inpainting (:mod:`nvs_envs.nvs.warp`).
- ``fused``: ``warp`` of the wrist and the static RGB-D frames, z-buffered together, then
  inpainting (:mod:`nvs_envs.nvs.fused`); it is called with ``static=`` (``uses_static``).
- ``blank``: zeros, everything masked (the paper's "w/o NS").

A user backend (GenWarp, any model) is registered with a factory::

    register_backend("genwarp", lambda **kw: MyGenWarp(**kw))
    backend = make_backend("genwarp", checkpoint="...")

whose product follows :class:`nvs_envs.nvs.base.SynthesisBackend`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from nvs_envs.nvs.base import BlankBackend, SynthesisBackend, SynthesisInputError, check_inputs
from nvs_envs.nvs.fused import FusedBackend, FusedConfig
from nvs_envs.nvs.geometry import invert_rigid
from nvs_envs.nvs.warp import WarpBackend, WarpConfig


class RenderBackend:
    """Ground truth: render the novel camera in the simulator (mask all False)."""

    def __init__(self, env: Any, camera: str = "gripper") -> None:
        self.env = env
        self.camera = camera

    def __call__(self, image: np.ndarray, depth: np.ndarray, K: np.ndarray,
                 rel_pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        img, _, k, T = check_inputs(image, depth, K, rel_pose)
        h, w = img.shape[:2]
        if not (np.isclose(k[0, 0], k[1, 1]) and np.isclose(k[0, 2], w / 2) and np.isclose(k[1, 2], h / 2)
                and k[0, 1] == 0):
            raise SynthesisInputError("render needs square pixels and a centred principal point (MuJoCo cameras)")
        unwrapped = getattr(self.env, "unwrapped", self.env)
        source = unwrapped.camera_info(self.camera).cam_to_world
        fovy = float(np.rad2deg(2.0 * np.arctan(h / (2.0 * k[1, 1]))))
        rgb, _ = unwrapped.render_pose(source @ invert_rigid(T), fovy, w, h)
        return rgb, np.zeros((h, w), dtype=bool)


@dataclass(frozen=True)
class _Entry:
    factory: Callable[..., SynthesisBackend]
    needs_env: bool


def _warp_factory(config: WarpConfig | None = None, **fields: Any) -> WarpBackend:
    """``make_backend("warp", splat="soft")`` or ``make_backend("warp", config=WarpConfig(...))``."""
    if config is not None and fields:
        raise ValueError("give either a WarpConfig or its fields, not both")
    return WarpBackend(config if config is not None else WarpConfig(**fields))


def _fused_factory(config: FusedConfig | None = None, **fields: Any) -> FusedBackend:
    """``make_backend("fused", occlusion_margin=0.1)`` or ``make_backend("fused", config=FusedConfig(...))``."""
    if config is not None and fields:
        raise ValueError("give either a FusedConfig or its fields, not both")
    return FusedBackend(config if config is not None else FusedConfig(**fields))


_REGISTRY: dict[str, _Entry] = {
    "render": _Entry(RenderBackend, needs_env=True),
    "warp": _Entry(_warp_factory, needs_env=False),
    "fused": _Entry(_fused_factory, needs_env=False),
    "blank": _Entry(BlankBackend, needs_env=False),
}


def register_backend(name: str, factory: Callable[..., SynthesisBackend], *, needs_env: bool = False,
                     overwrite: bool = False) -> None:
    """Make ``factory(**kwargs)`` (``factory(env, **kwargs)`` if ``needs_env``) available as ``name``."""
    if not isinstance(name, str) or not name:
        raise ValueError("a backend name must be a non-empty string")
    if not callable(factory):
        raise ValueError(f"factory of backend {name!r} must be callable")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"backend {name!r} is already registered; pass overwrite=True to replace it")
    _REGISTRY[name] = _Entry(factory, needs_env)


def unregister_backend(name: str) -> None:
    """Remove a registered backend (built-ins included)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(available_backends())}")
    del _REGISTRY[name]


def available_backends() -> tuple[str, ...]:
    """Names accepted by :func:`make_backend`."""
    return tuple(sorted(_REGISTRY))


def backend_needs_env(name: str) -> bool:
    """Whether backend ``name`` renders from the simulator and so needs ``env``."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown backend {name!r}; available: {', '.join(available_backends())}")
    return _REGISTRY[name].needs_env


def make_backend(name: str, env: Any = None, **kwargs: Any) -> SynthesisBackend:
    """Build backend ``name``; ``env`` is passed only to backends that need it."""
    if backend_needs_env(name):
        if env is None:
            raise ValueError(f"backend {name!r} renders from the simulator: pass env=")
        return _REGISTRY[name].factory(env, **kwargs)
    return _REGISTRY[name].factory(**kwargs)
