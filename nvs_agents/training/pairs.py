"""Two-view pairs of one scene state for the cycle-consistent VAE, rendered from dataset states.

Each pair takes a random dataset frame, resets a state-only desk env of that frame's scene to
its (robot_obs, scene_obs), and renders the state from a real camera and from a novel camera
near it (:func:`nvs_envs.nvs.select_viewpoint`): the wrist camera through
:func:`nvs_envs.nvs.make_view_pair`, and, since the policy encodes the static view with the
same encoder, the static camera the same way. Pairs are kept clean (resized to the model
size); :func:`distorted_batch` applies fresh random distortions (:func:`nvs_envs.nvs.distort`)
every time a pair is drawn, to mimic synthesis artifacts.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from tqdm.auto import tqdm

from nvs_agents.training.data import WindowDataset
from nvs_envs.images import resize_images


def _static_pair(env: Any, rng: np.random.Generator, viewpoint: Any) -> tuple[np.ndarray, np.ndarray]:
    from nvs_envs.nvs import select_viewpoint

    image, depth = env.render_named("static", depth=True)
    info = env.camera_info("static")
    vp = select_viewpoint(depth, info.cam_to_world, rng, viewpoint)
    novel, _ = env.render_pose(vp.cam_to_world, info.fovy, info.width, info.height, far=info.far)
    return image, novel


def collect_view_pairs(data: WindowDataset, store: Any, n_pairs: int, rng: np.random.Generator, size: int,
                       angle: float | str = "adaptive", static_fraction: float = 0.5,
                       progress: bool = True, backend: str | None = None) -> np.ndarray:
    """(n_pairs, 2, size, size, 3) uint8 clean view pairs (see the module docstring).

    ``backend`` (``"warp"``, ``"fused"``, ...) synthesizes the wrist pairs' novel views instead
    of rendering them (:func:`nvs_envs.nvs.make_view_pair`); the static pairs stay rendered.
    """
    from nvs_envs.envs.desk_env import DeskEnv
    from nvs_envs.nvs import ViewpointConfig, make_view_pair

    if n_pairs < 2:
        raise ValueError(f"n_pairs must be >= 2, got {n_pairs}")
    viewpoint = ViewpointConfig(angle=angle)
    scene_obs = store.read("scene_obs", 0, int(store.n_frames))[data.index]
    envs: dict[str, DeskEnv] = {}
    out = np.empty((n_pairs, 2, size, size, 3), np.uint8)
    try:
        for i in tqdm(range(n_pairs), desc="render view pairs", disable=not progress, leave=False):
            t = int(rng.integers(data.n_frames))
            scene = data.episode_scene[t] or "D"
            env = envs.get(scene) or envs.setdefault(scene, DeskEnv(scene=scene, obs_mode="state"))
            # a task is named only to skip the env's draw of a feasible one: mid-grasp frames can
            # have none, and only the rendered state matters here
            env.reset(options={"robot_obs": data.robot_obs[t], "scene_obs": scene_obs[t], "task": "turn_on_led"})
            if rng.random() < static_fraction:
                a, b = _static_pair(env, rng, viewpoint)
            else:
                pair = make_view_pair(env, rng, viewpoint, backend=backend)
                a, b = pair.wrist_clean, pair.novel_clean
            out[i, 0], out[i, 1] = resize_images(a, size), resize_images(b, size)
    finally:
        for env in envs.values():
            env.close()
    return out


def distorted_batch(pairs: np.ndarray, rng: np.random.Generator, batch_size: int) -> tuple[np.ndarray, np.ndarray]:
    """A batch (x1, x2) of freshly distorted views of random pairs, in random order within each pair."""
    from nvs_envs.nvs import distort

    which = rng.integers(len(pairs), size=batch_size)
    flip = rng.random(batch_size) < 0.5
    x1 = np.stack([distort(pairs[w, int(f)], rng) for w, f in zip(which, flip)])
    x2 = np.stack([distort(pairs[w, 1 - int(f)], rng) for w, f in zip(which, flip)])
    return x1, x2
