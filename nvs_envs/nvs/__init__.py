"""Adaptive novel-view synthesis for the wrist camera (NVSPolicy Sec. III-B, III-E).

- :mod:`~nvs_envs.nvs.geometry`: the local spherical frame around the pivot, rigid transforms;
- :mod:`~nvs_envs.nvs.viewpoint`: the adaptive angle and the seeded viewpoint choice;
- :mod:`~nvs_envs.nvs.keyframes`: when the wrist view changed enough to synthesize again;
- :mod:`~nvs_envs.nvs.backends`: ``render`` / ``warp`` / ``fused`` / ``blank`` and a registry for more;
- :mod:`~nvs_envs.nvs.wrapper`: :class:`NovelViewObservation`, the Gymnasium wrapper;
- :mod:`~nvs_envs.nvs.pairs`: two-view training pairs with random distortions for the VAE.
"""

from nvs_envs.nvs.backends import (
    RenderBackend, available_backends, backend_needs_env, make_backend, register_backend, unregister_backend,
)
from nvs_envs.nvs.base import BlankBackend, CameraView, SynthesisBackend, SynthesisInputError, uses_static
from nvs_envs.nvs.fused import FusedBackend, FusedConfig, fused_warp, static_view
from nvs_envs.nvs.geometry import (
    SphericalOffset, invert_rigid, novel_camera_pose, orbit_pose, pivot_distance, relative_pose,
)
from nvs_envs.nvs.keyframes import KeyframeConfig, KeyframeSelector
from nvs_envs.nvs.pairs import DistortionConfig, ViewPair, distort, make_view_pair
from nvs_envs.nvs.viewpoint import Viewpoint, ViewpointConfig, adaptive_theta, select_viewpoint
from nvs_envs.nvs.warp import WarpBackend, WarpConfig, forward_warp
from nvs_envs.nvs.wrapper import NovelViewObservation

__all__ = [
    "BlankBackend", "CameraView", "DistortionConfig", "FusedBackend", "FusedConfig", "KeyframeConfig",
    "KeyframeSelector", "NovelViewObservation", "RenderBackend", "SphericalOffset", "SynthesisBackend",
    "SynthesisInputError", "ViewPair", "Viewpoint", "ViewpointConfig", "WarpBackend", "WarpConfig", "adaptive_theta",
    "available_backends", "backend_needs_env", "distort", "forward_warp", "fused_warp", "invert_rigid",
    "make_backend", "make_view_pair", "novel_camera_pose", "orbit_pose", "pivot_distance", "register_backend",
    "relative_pose", "select_viewpoint", "static_view", "unregister_backend", "uses_static",
]
