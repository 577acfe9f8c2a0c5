"""Keyframe selection (NVSPolicy Sec. III-E): synthesize only when the wrist view has changed.

The first frame after :meth:`KeyframeSelector.reset` is a keyframe. A later frame is one when
the wrist camera's viewpoint change since the last keyframe exceeds a threshold: the rotation
angle between the two camera orientations and/or the distance between the two camera centres.
The paper gives no numbers; the defaults (10 deg, 4 cm) are about three steps of CALVIN's
fastest relative action (0.05 rad, 0.02 m per step).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from nvs_envs.nvs.geometry import check_rigid, rotation_angle_deg

RULES = ("any", "all")


@dataclass(frozen=True)
class KeyframeConfig:
    """Thresholds of the viewpoint change that starts a new keyframe."""

    rotation_deg: float | None = 10.0  # None: rotation is not a criterion
    translation_m: float | None = 0.04  # None: translation is not a criterion
    rule: str = "any"  # "any": one criterion above its threshold suffices; "all": every one must be

    def __post_init__(self) -> None:
        if self.rotation_deg is None and self.translation_m is None:
            raise ValueError("KeyframeConfig needs at least one of rotation_deg and translation_m")
        for value in (self.rotation_deg, self.translation_m):
            if value is not None and not value >= 0:
                raise ValueError(f"keyframe thresholds must be >= 0, got {value}")
        if self.rule not in RULES:
            raise ValueError(f"unknown rule {self.rule!r}; valid: {', '.join(RULES)}")


class KeyframeSelector:
    """Decides, frame by frame, whether the current wrist pose starts a new keyframe."""

    def __init__(self, config: KeyframeConfig = KeyframeConfig()) -> None:
        self.config = config
        self._last: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the last keyframe: the next frame is a keyframe (start of an episode)."""
        self._last = None

    def change(self, cam_to_world: np.ndarray) -> tuple[float, float]:
        """Rotation (deg) and translation (m) of ``cam_to_world`` since the last keyframe."""
        if self._last is None:
            return float("inf"), float("inf")
        pose = check_rigid(cam_to_world, "cam_to_world")
        return (rotation_angle_deg(self._last[:3, :3], pose[:3, :3]),
                float(np.linalg.norm(pose[:3, 3] - self._last[:3, 3])))

    def __call__(self, cam_to_world: np.ndarray) -> bool:
        """True if this frame is a keyframe; a keyframe becomes the new reference."""
        rot, trans = self.change(cam_to_world)
        cfg = self.config
        tests = [value > limit for value, limit in ((rot, cfg.rotation_deg), (trans, cfg.translation_m))
                 if limit is not None]
        key = any(tests) if cfg.rule == "any" else all(tests)
        if key:
            self._last = check_rigid(cam_to_world, "cam_to_world").copy()
        return key
