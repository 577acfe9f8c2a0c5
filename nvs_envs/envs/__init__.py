"""Gymnasium environments of the desk."""

from nvs_envs.envs.desk_env import CameraInfo, DeskEnv

__all__ = ["CameraInfo", "DeskEnv"]
