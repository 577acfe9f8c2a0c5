"""Camera images for a state-only dataset, rendered by replaying its episodes.

A state-only collection (``nvs-collect --state-only``) runs several times faster and stores
about 270 bytes a step; the image models need the cameras. Every episode of such a file
holds its full start state (see :mod:`nvs_envs.data.replay`), so resetting to it and sending
the recorded actions reproduces the recorded states exactly, and rendering them gives the
images the collection would have recorded. :func:`render_dataset` writes a new file with the
same episodes, annotations, states and actions plus the images, optionally resized to one
square side (``image_size``, e.g. the models' 84: a fraction of the bytes, and the same
input the models would make of the full render). The state and image policies then learn
from exactly the same demonstrations.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nvs_envs.data.collector import NOVEL_BACKEND, _env, check_novel_backend, novel_backend_entry, sized_frames
from nvs_envs.data.replay import unpack_state
from nvs_envs.data.store import CLEAN_KEYS, DatasetError, PlayDataset, check_image_size, open_dataset
from nvs_envs.data.writer import DatasetWriter
from nvs_envs.pool import Backend, WorkerSpec, make_pool
from nvs_envs.provenance import package_version

STATE_TOLERANCE = 1e-5  # largest |replayed - recorded| state entry accepted (an exact replay gives 0)


@dataclass(frozen=True)
class RenderConfig:
    """What to render for every frame; stored in the output file and checked on resume."""

    image_size: int | None = 84  # square side of the stored RGB images (None: as rendered)
    novel_view: bool = False  # also rgb_novel / novel_theta (NovelViewObservation)
    depth: bool = False  # also depth_static / depth_gripper (only with image_size None)
    novel_backend: str = NOVEL_BACKEND  # the synthesis backend of the novel views ("fused", any registered)

    def __post_init__(self) -> None:
        check_image_size(self.image_size, self.depth)
        check_novel_backend(self.novel_backend, self.novel_view)


def render_episode(src: PlayDataset, episode: int, config: RenderConfig) -> dict[str, np.ndarray]:
    """The frames of ``episode`` with images: replayed from its start state and checked against the record."""
    ep = src.episodes[episode]
    packed = src.start_state(episode)
    if packed is None:
        raise DatasetError(f"{src.path}: episode {episode} has no start state (imported or older data), so its "
                           "states cannot be replayed exactly to render them")
    record = src.window(ep.start, ep.stop)
    env = _env(ep.scene, config.depth, config.novel_backend if config.novel_view else None, True)
    obs, info = env.reset(options={"sim_state": unpack_state(packed)})
    image_keys = [k for k in ("rgb_static", "rgb_gripper", "depth_static", "depth_gripper", "rgb_novel")
                  if k in obs]
    images: dict[str, list[np.ndarray]] = {k: [] for k in image_keys}
    thetas: list[np.float32] = []
    for t in range(len(ep)):
        error = max(float(np.abs(obs[k] - record[k][t]).max()) for k in ("robot_obs", "scene_obs"))
        if error > STATE_TOLERANCE:
            raise DatasetError(f"{src.path}: episode {episode} does not replay: at frame {t} its state is "
                               f"{error:.2g} off the record (another mujoco or a changed desk?)")
        for k in image_keys:
            images[k].append(obs[k])
        if config.novel_view:
            thetas.append(np.float32(info["novel_theta"]))
        obs, _, _, _, info = env.step(record["rel_actions"][t])
    frames = {k: v for k, v in record.items()}
    frames.update({k: np.stack(v) for k, v in images.items()})
    if config.novel_view:
        frames["novel_theta"] = np.asarray(thetas, np.float32)
    return sized_frames(frames, config.image_size)


class RenderWorker:
    """Renders episodes by index of one source file, opened once."""

    def __init__(self, path: str, config: RenderConfig) -> None:
        self.source, self.config = open_dataset(path), config

    def __call__(self, episode: int) -> dict[str, np.ndarray]:
        return render_episode(self.source, episode, self.config)

    def close(self) -> None:
        self.source.close()


@dataclass
class RenderSummary:
    """What a render run added and what the output holds now."""

    path: str
    new_episodes: int
    n_episodes: int
    n_frames: int


def render_dataset(src: str | os.PathLike, out: str | os.PathLike, config: RenderConfig = RenderConfig(), *,
                   episodes: int | None = None, workers: int = 1, compression: str = "lzf",
                   progress: bool = True, backend: Backend = Backend()) -> RenderSummary:
    """Write ``out``: the first ``episodes`` episodes of ``src`` (all by default) with images.

    Resumable: an existing ``out`` made from the same source and config continues after its
    last episode. Episodes render in ``workers`` spawned processes (1: in this one) or Ray
    actors (``backend``) and are written in order, so the file is the same whatever the workers.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    episode_pool = make_pool(WorkerSpec(RenderWorker, (os.fspath(src), config)), workers, backend,
                             in_process=workers == 1, label=lambda index: f"episode {index}")
    source = open_dataset(src)
    if "rgb_static" in source.keys:
        raise ValueError(f"{src} already has camera images")
    total = source.n_episodes if episodes is None else episodes
    if not 0 < total <= source.n_episodes:
        raise ValueError(f"episodes must be from 1 to the source's {source.n_episodes}, got {episodes}")
    file_config = {**source.config, "images": True, "image_size": config.image_size, "depth": config.depth,
                   "novel_view": config.novel_view, "mujoco": package_version("mujoco"),
                   "rendered_from": {"source": Path(src).name, "frames": source.n_frames,
                                     "mujoco": source.config.get("mujoco")},
                   **novel_backend_entry(config.novel_view, config.novel_backend)}
    writer = DatasetWriter(out, file_config, depth=config.depth, novel=config.novel_view, images=True,
                           clean=all(k in source.keys for k in CLEAN_KEYS), compression=compression,
                           image_size=config.image_size)
    start = writer.n_episodes
    bar = tqdm(total=total, initial=min(start, total), desc=f"render {os.fspath(out)}", unit="ep",
               disable=not progress, dynamic_ncols=True)

    def write(index: int, frames: dict[str, np.ndarray]) -> None:
        ep = source.episodes[index]
        anns = [a for a in source.annotations if a.episode == index]
        local = [{"start": a.start - ep.start, "stop": a.stop - ep.start, "task": a.task, "phrasing": a.phrasing}
                 for a in anns]
        writer.append_episode(frames, local, ep.scene, ep.seed, source.start_state(index))
        bar.update(1)
        bar.set_postfix_str(f"{writer.n_frames} frames")

    try:
        for index, frames in zip(range(start, total), episode_pool.map_ordered(range(start, total))):
            write(index, frames)
    finally:
        episode_pool.close()
        bar.close()
        summary = RenderSummary(os.fspath(out), writer.n_episodes - start, writer.n_episodes, writer.n_frames)
        writer.close()
        source.close()
    return summary
