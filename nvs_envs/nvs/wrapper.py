"""``NovelViewObservation``: adds a synthesized novel wrist view to a desk env's observations.

On each keyframe (see :mod:`nvs_envs.nvs.keyframes`) the wrapper reads the wrist image and
its depth, picks a novel viewpoint (:mod:`nvs_envs.nvs.viewpoint`) and runs a synthesis
backend (:mod:`nvs_envs.nvs.backends`). It adds two keys to the Dict observation:

- ``rgb_novel``: (H, W, 3) uint8, the wrist camera's size;
- ``novel_mask``: (H, W) uint8, 1 where the pixel was not observed in the wrist image (filled by
  inpainting for ``warp``; everything for ``blank`` and for blank non-keyframes), else 0.

Non-keyframes get a blank image (zeros, mask all 1: the paper) or, with
``non_keyframe="last"``, the last keyframe's synthesis. ``info`` gains ``novel_keyframe``
(bool), ``novel_theta`` (deg), ``novel_offset`` (azimuth deg, elevation deg, radius delta m),
``novel_pivot_depth`` (m) and ``novel_pose`` (4x4 camera-to-world, OpenCV axes) of the
viewpoint of the last keyframe, which on a keyframe is the current one.

The wrist depth comes from ``depth_gripper`` in ``obs_mode="rgbd"`` and otherwise from one
extra ``render_named("gripper", depth=True)`` per keyframe; a backend that reads the static
camera (``fused``) gets ``rgb_static`` / ``depth_static`` the same way (one extra static RGB-D
render per keyframe outside ``rgbd``). The base observation is not changed. The wrapper's
random stream is re-seeded from ``reset(seed=...)`` (mixed with a constant so that it
differs from the env's own stream), or from ``seed`` at construction.
Renderers belong to the env and are made lazily, so the wrapped env pickles and runs in
vector envs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from nvs_envs.nvs.backends import make_backend
from nvs_envs.nvs.base import SynthesisBackend, check_outputs, uses_static
from nvs_envs.nvs.fused import static_view
from nvs_envs.nvs.keyframes import KeyframeConfig, KeyframeSelector
from nvs_envs.nvs.viewpoint import Viewpoint, ViewpointConfig, select_viewpoint

NON_KEYFRAME = ("blank", "last")
_SEED_SALT = 0x6E7673  # "nvs": keeps the wrapper's stream apart from the env's for one seed


class NovelViewObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds ``rgb_novel`` and ``novel_mask`` to the observation (see the module docstring).

    Args:
        env: a desk env (any id of the suite, any obs_mode) with a Dict observation space.
        backend: a registered backend name (``"warp"``, ``"fused"``, ``"render"``, ``"blank"``, ...)
            or a backend callable ``(image, depth, K, rel_pose) -> (image, mask)`` (see
            :mod:`nvs_envs.nvs.base` for one that reads the static camera too).
        angle: ``"adaptive"`` or a fixed offset angle in degrees (overrides ``viewpoint.angle``).
        keyframes: True (default thresholds), False (synthesize every frame) or a KeyframeConfig.
        viewpoint: direction, sign, jitter and adaptive-angle parameters.
        non_keyframe: ``"blank"`` or ``"last"``.
        backend_kwargs: keyword arguments of the backend factory (e.g. ``{"splat": "soft"}``).
        seed: seed of the wrapper's generator until a ``reset(seed=...)``.
    """

    def __init__(self, env: gym.Env, backend: str | SynthesisBackend = "warp", angle: float | str = "adaptive",
                 keyframes: bool | KeyframeConfig = True, *, viewpoint: ViewpointConfig = ViewpointConfig(),
                 non_keyframe: str = "blank", backend_kwargs: dict[str, Any] | None = None,
                 seed: int | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, backend=backend, angle=angle, keyframes=keyframes, viewpoint=viewpoint,
            non_keyframe=non_keyframe, backend_kwargs=backend_kwargs, seed=seed)
        gym.ObservationWrapper.__init__(self, env)
        if not isinstance(env.observation_space, spaces.Dict):
            raise ValueError("NovelViewObservation needs a Dict observation space")
        if non_keyframe not in NON_KEYFRAME:
            raise ValueError(f"unknown non_keyframe {non_keyframe!r}; valid: {', '.join(NON_KEYFRAME)}")
        if isinstance(backend, str):
            self.backend = make_backend(backend, env=env.unwrapped, **(backend_kwargs or {}))
        elif callable(backend):
            if backend_kwargs:
                raise ValueError("backend_kwargs apply to a backend given by name only")
            self.backend = backend
        else:
            raise ValueError(f"backend must be a registered name or a callable, got {backend!r}")
        self.viewpoint = dataclasses.replace(viewpoint, angle=angle)
        if keyframes is True:
            keyframes = KeyframeConfig()
        self.keyframes = KeyframeSelector(keyframes) if keyframes else None
        self.non_keyframe = non_keyframe
        self._rng = np.random.default_rng(None if seed is None else [seed, _SEED_SALT])
        cam = env.unwrapped.camera_info("gripper")
        self._shape = (cam.height, cam.width)
        self.observation_space = spaces.Dict({
            **env.observation_space.spaces,
            "rgb_novel": spaces.Box(0, 255, (*self._shape, 3), np.uint8),
            "novel_mask": spaces.Box(0, 1, self._shape, np.uint8),
        })
        self._last: tuple[np.ndarray, np.ndarray, Viewpoint] | None = None
        self._keyframe = False

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[dict[str, Any], dict[str, Any]]:
        if seed is not None:
            self._rng = np.random.default_rng([seed, _SEED_SALT])
        if self.keyframes is not None:
            self.keyframes.reset()
        self._last = None
        obs, info = self.env.reset(seed=seed, options=options)
        return self.observation(obs), self._add_info(info)

    def step(self, action: Any) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self.observation(obs), reward, terminated, truncated, self._add_info(info)

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        """The observation with ``rgb_novel`` and ``novel_mask`` added (synthesizing on keyframes)."""
        unwrapped = self.env.unwrapped
        cam = unwrapped.camera_info("gripper")
        key = self.keyframes(cam.cam_to_world) if self.keyframes is not None else True
        self._keyframe = key or self._last is None
        if self._keyframe:
            if "depth_gripper" in observation:
                rgb, depth = observation["rgb_gripper"], observation["depth_gripper"]
            else:
                rendered, depth = unwrapped.render_named("gripper", depth=True)
                rgb = observation.get("rgb_gripper", rendered)
            vp = select_viewpoint(depth, cam.cam_to_world, self._rng, self.viewpoint)
            extra = {"static": static_view(unwrapped, vp.cam_to_world, observation)} if uses_static(self.backend) \
                else {}
            novel, mask = check_outputs(*self.backend(rgb, depth, cam.K, vp.relative_pose, **extra), self._shape)
            self._last = (novel, mask.astype(np.uint8), vp)
        out = dict(observation)
        if self._keyframe or self.non_keyframe == "last":
            out["rgb_novel"], out["novel_mask"] = self._last[0].copy(), self._last[1].copy()
        else:
            out["rgb_novel"] = np.zeros((*self._shape, 3), np.uint8)
            out["novel_mask"] = np.ones(self._shape, np.uint8)
        return out

    def _add_info(self, info: dict[str, Any]) -> dict[str, Any]:
        vp = self._last[2]
        o = vp.offset
        return {**info, "novel_keyframe": self._keyframe, "novel_theta": vp.theta_deg,
                "novel_offset": np.array([o.azimuth_deg, o.elevation_deg, o.radius_delta]),
                "novel_pivot_depth": vp.pivot_distance, "novel_pose": vp.cam_to_world.copy()}
