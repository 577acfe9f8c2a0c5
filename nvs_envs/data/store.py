"""The play-data store: one chunked, compressed HDF5 file, appended one whole episode at a time.

Why HDF5 (h5py) and not Zarr: a dataset is one file (easy to copy, checksum and hand over,
where a Zarr directory store is thousands of small files), h5py reads any frame window by
decompressing only the chunks it touches, h5py is already a dependency (Zarr would be one
more, with a format that changed between its major versions), and every HDF5 tool can
inspect the file.

Layout: per-frame datasets along axis 0 (images uint8, at the cameras' resolutions or, with
the ``image_size`` attr, resized to one square side; depth float32 metres, state and actions
float32), group ``episodes`` (start, stop,
scene, seed, and ``start_state``: the full simulator state of each episode's first frame, see
:mod:`nvs_envs.data.replay`), group ``lang`` (start, stop, task, phrasing, episode), and root
attrs with the committed counts ``n_frames``, ``n_episodes``, ``n_annotations``, the
collection ``config`` and the ``versions`` that made the file (JSON).
The format is documented for users in docs/dataset.md.

Chunking and compression were chosen by measurement (benchmarks/collect_speed.py on expert
play data; raw RGB + state is 141 kB/step): images and depth in chunks of 16 frames, vectors
in chunks of 256, LZF with byte-shuffle for floats. LZF stores RGB + state in 69 kB/step,
writes ~1300 steps/s on one core (the parent process compresses for all workers) and reads a
random 64-frame window of every key in ~35 ms; gzip-1 (``compression="gzip"``) stores 52
kB/step but writes ~700 steps/s and reads in ~45 ms. Chunks of 16 frames read a 64-frame
window ~20 % faster than chunks of 32 and ~40 % faster than 64 (less decompressed in vain).

Crash safety: an episode's rows are written first, then the committed counts in the root
attrs, each followed by a flush. The metadata cache never evicts (HDF5 writes metadata only at
those flushes) and freed file space is never reused, so the file on disk always describes the
last flush, whose data no later write overwrites; a writer killed mid-episode leaves rows past
the committed counts, which readers ignore and a resuming writer truncates.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nvs_envs.cameras import GRIPPER, STATIC
from nvs_envs.errors import NvsEnvsError
from nvs_envs.state import ROBOT_OBS_DIM, SCENE_OBS_DIM

FORMAT = "nvs-desk-play"
VERSION = 1
FPS = 30
IMAGE_CHUNK = 16  # frames per chunk of image and depth datasets (measured: see the module docstring)
VECTOR_CHUNK = 256  # frames per chunk of state and action datasets
COMPRESSIONS = ("lzf", "gzip", "none")
GZIP_LEVEL = 1

#: Per-frame datasets: name -> (shape of one frame, dtype).
FRAME_SPECS: dict[str, tuple[tuple[int, ...], np.dtype]] = {
    "rgb_static": ((STATIC.height, STATIC.width, 3), np.dtype(np.uint8)),
    "rgb_gripper": ((GRIPPER.height, GRIPPER.width, 3), np.dtype(np.uint8)),
    "depth_static": ((STATIC.height, STATIC.width), np.dtype(np.float32)),
    "depth_gripper": ((GRIPPER.height, GRIPPER.width), np.dtype(np.float32)),
    "rgb_novel": ((GRIPPER.height, GRIPPER.width, 3), np.dtype(np.uint8)),
    "novel_theta": ((), np.dtype(np.float32)),
    "robot_obs": ((ROBOT_OBS_DIM,), np.dtype(np.float32)),
    "scene_obs": ((SCENE_OBS_DIM,), np.dtype(np.float32)),
    "actions": ((7,), np.dtype(np.float32)),
    "rel_actions": ((7,), np.dtype(np.float32)),
    "clean_actions": ((7,), np.dtype(np.float32)),
}
IMAGE_KEYS = ("rgb_static", "rgb_gripper")
RGB_KEYS = ("rgb_static", "rgb_gripper", "rgb_novel")  # the keys a file's image_size applies to
MIN_IMAGE_SIZE = 16
STATE_KEYS = ("robot_obs", "scene_obs", "actions", "rel_actions")
CLEAN_KEYS = ("clean_actions",)  # the expert's relative action before its DART noise, as a label
DEPTH_KEYS = ("depth_static", "depth_gripper")
NOVEL_KEYS = ("rgb_novel", "novel_theta")
EPISODE_FIELDS = ("start", "stop", "scene", "seed")
LANG_FIELDS = ("start", "stop", "task", "phrasing", "episode")
STR_DTYPE = h5py.string_dtype("utf-8")


class DatasetError(NvsEnvsError, RuntimeError):
    """A dataset file is missing, corrupt, partial, foreign, or does not match the request."""


@dataclass(frozen=True)
class Episode:
    """One episode: frames [start, stop) of the file, its scene and the env seed of its reset."""

    index: int
    start: int
    stop: int
    scene: str
    seed: int

    def __len__(self) -> int:
        return self.stop - self.start


@dataclass(frozen=True)
class Annotation:
    """A language label of frames [start, stop): the task executed there and a phrasing of it.

    In :meth:`DatasetWriter.append_episode` start/stop count from the episode's first frame and
    ``episode`` is ignored; a reader returns file frame indices and the episode index.
    """

    start: int
    stop: int
    task: str
    phrasing: str
    episode: int = -1


def frame_spec(key: str, image_size: int | None = None) -> tuple[tuple[int, ...], np.dtype]:
    """Shape of one frame of ``key`` and its dtype in a file whose RGB images are stored at
    ``image_size`` x ``image_size`` (None: the cameras' own resolutions)."""
    shape, dtype = FRAME_SPECS[key]
    if image_size is not None and key in RGB_KEYS:
        shape = (image_size, image_size, 3)
    return shape, dtype


def check_image_size(image_size: int | None, depth: bool) -> None:
    """ValueError unless ``image_size`` is None or a side from MIN_IMAGE_SIZE up to the gripper
    camera's (no image is stored larger than rendered), without depth (depth is not resampled)."""
    if image_size is None:
        return
    largest = min(GRIPPER.height, GRIPPER.width)
    if not MIN_IMAGE_SIZE <= image_size <= largest:
        raise ValueError(f"image_size must be from {MIN_IMAGE_SIZE} to {largest} (the gripper camera's side), "
                         f"got {image_size}")
    if depth:
        raise ValueError("depth is stored at the cameras' resolutions only: drop depth or image_size")


def frame_keys(depth: bool, novel: bool, *, images: bool = True, clean: bool = False) -> tuple[str, ...]:
    """Names of the per-frame datasets of a file with or without camera images (depth and novel
    views need them) and the expert's clean actions."""
    if (depth or novel) and not images:
        raise ValueError("depth and novel views are recorded only with the camera images")
    return ((IMAGE_KEYS if images else ()) + STATE_KEYS + (CLEAN_KEYS if clean else ())
            + (DEPTH_KEYS if depth else ()) + (NOVEL_KEYS if novel else ()))


def stored_image_size(f: h5py.File) -> int | None:
    """The square side a file's RGB images are stored at (None: the cameras' own)."""
    return int(f.attrs.get("image_size", 0)) or None


def _file_keys(f: h5py.File) -> tuple[str, ...]:
    """The frame keys a file's flags name (files without the images / clean flags have images, no clean actions)."""
    return frame_keys(bool(f.attrs["depth"]), bool(f.attrs["novel"]), images=bool(f.attrs.get("images", True)),
                      clean=bool(f.attrs.get("clean", False)))


def canonical_config(config: Mapping[str, Any]) -> str:
    """The JSON text a config is stored and compared as (sorted keys)."""
    try:
        return json.dumps(config, sort_keys=True)
    except TypeError as exc:
        raise ValueError(f"the dataset config must be JSON-serialisable: {exc}") from None


def open_h5(path: Path, mode: str) -> h5py.File:
    """The HDF5 file at ``path`` (DatasetError, naming it, if it is missing or not HDF5)."""
    if not path.exists():
        raise DatasetError(f"{path}: no such dataset file")
    try:
        return h5py.File(path, mode)
    except (OSError, RuntimeError) as exc:
        raise DatasetError(f"{path}: cannot open as an HDF5 file ({exc}); the file is corrupt, truncated, "
                           "not a dataset, or open for writing by another process") from None


def committed(f: h5py.File, path: Path) -> tuple[int, int, int, tuple[str, ...]]:
    """Check that ``f`` is a play dataset whose committed part is complete; return its counts and keys."""
    fmt, version = f.attrs.get("format"), f.attrs.get("version")
    if fmt != FORMAT:
        raise DatasetError(f"{path}: not an {FORMAT} dataset (format attribute {fmt!r})")
    if version != VERSION:
        raise DatasetError(f"{path}: dataset version {version!r}; this code reads version {VERSION}")
    try:
        n_frames, n_eps, n_ann = (int(f.attrs[k]) for k in ("n_frames", "n_episodes", "n_annotations"))
        keys = _file_keys(f)
        short = [k for k in keys if f[k].shape[0] < n_frames]
        short += [f"episodes/{k}" for k in EPISODE_FIELDS if f["episodes"][k].shape[0] < n_eps]
        short += [f"lang/{k}" for k in LANG_FIELDS if f["lang"][k].shape[0] < n_ann]
        if short:
            raise DatasetError(f"{path}: corrupt dataset: {', '.join(short)} shorter than the committed counts")
        start = f["episodes/start"][:n_eps]
        stop = f["episodes/stop"][:n_eps]
    except (KeyError, OSError, RuntimeError) as exc:
        raise DatasetError(f"{path}: corrupt or partial dataset ({exc})") from None
    if n_eps and (start[0] != 0 or stop[-1] != n_frames or np.any(start[1:] != stop[:-1]) or np.any(stop <= start)):
        raise DatasetError(f"{path}: corrupt dataset: episode ranges do not tile the {n_frames} committed frames")
    if not n_eps and n_frames:
        raise DatasetError(f"{path}: corrupt dataset: {n_frames} committed frames but no episodes")
    return n_frames, n_eps, n_ann, keys


class PlayDataset:
    """Read-only view of a committed dataset file; reads only the frames asked for.

    The HDF5 handle opens lazily in each process, so the object can be passed to DataLoader
    workers (it pickles as its path and committed counts).
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        f = open_h5(self.path, "r")
        try:
            self.n_frames, self.n_episodes, self.n_annotations, self.keys = committed(f, self.path)
            self.config: dict[str, Any] = json.loads(f.attrs["config"])
            self.versions: dict[str, Any] | None = json.loads(f.attrs["versions"]) if "versions" in f.attrs else None
            self.fps = int(f.attrs["fps"])
            self.compression = str(f.attrs.get("compression", ""))
            self.image_size = stored_image_size(f)  # RGB images' stored side; None: the cameras' own
            self.episodes = self._read_episodes(f)
            self.annotations = self._read_annotations(f)
            st = f["episodes"].get("start_state")
            self._has_start_state = st is not None
        except Exception:
            f.close()
            raise
        self._file: h5py.File | None = f
        self._pid = os.getpid()
        self._ep_starts = np.array([e.start for e in self.episodes], dtype=np.int64)

    # ------------------------------------------------------------ metadata
    def _read_episodes(self, f: h5py.File) -> list[Episode]:
        n = self.n_episodes
        g = f["episodes"]
        start, stop, seed = g["start"][:n], g["stop"][:n], g["seed"][:n]
        scene = g["scene"][:n]
        return [Episode(i, int(start[i]), int(stop[i]), scene[i].decode(), int(seed[i])) for i in range(n)]

    def _read_annotations(self, f: h5py.File) -> list[Annotation]:
        n = self.n_annotations
        g = f["lang"]
        start, stop, ep = g["start"][:n], g["stop"][:n], g["episode"][:n]
        task, phrasing = g["task"][:n], g["phrasing"][:n]
        return [Annotation(int(start[i]), int(stop[i]), task[i].decode(), phrasing[i].decode(), int(ep[i]))
                for i in range(n)]

    @property
    def has_depth(self) -> bool:
        return "depth_static" in self.keys

    @property
    def has_novel(self) -> bool:
        return "rgb_novel" in self.keys

    def episode_of(self, frame: int) -> Episode:
        """The episode that holds file frame ``frame``."""
        if not 0 <= frame < self.n_frames:
            raise IndexError(f"frame {frame} outside [0, {self.n_frames})")
        return self.episodes[int(np.searchsorted(self._ep_starts, frame, side="right")) - 1]

    def start_state(self, episode: int) -> np.ndarray | None:
        """The packed simulator state of an episode's first frame (None when the file has none,
        e.g. imported data); unpack with :func:`nvs_envs.data.replay.unpack_state`."""
        if not 0 <= episode < self.n_episodes:
            raise IndexError(f"episode {episode} outside [0, {self.n_episodes})")
        if not self._has_start_state:
            return None
        row = self._h5["episodes/start_state"][episode]
        return None if np.isnan(row).all() else row

    # ------------------------------------------------------------ frames
    @property
    def _h5(self) -> h5py.File:
        if self._file is None or self._pid != os.getpid():
            self._file = open_h5(self.path, "r")  # a fresh handle per process (h5py handles do not fork)
            self._pid = os.getpid()
        return self._file

    def read(self, key: str, start: int, stop: int) -> np.ndarray:
        """Frames [start, stop) of per-frame dataset ``key``, without loading the rest."""
        if key not in self.keys:
            raise KeyError(f"unknown key {key!r}; this file has: {', '.join(self.keys)}")
        if not 0 <= start <= stop <= self.n_frames:
            raise IndexError(f"frame range [{start}, {stop}) outside the committed [0, {self.n_frames})")
        return self._h5[key][start:stop]

    def window(self, start: int, stop: int, keys: Iterable[str] | None = None) -> dict[str, np.ndarray]:
        """Frames [start, stop) of several per-frame datasets (all by default)."""
        return {k: self.read(k, start, stop) for k in (self.keys if keys is None else keys)}

    # ------------------------------------------------------------ lifetime
    def close(self) -> None:
        if self._file is not None and self._pid == os.getpid():
            self._file.close()
        self._file = None

    def __enter__(self) -> PlayDataset:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_file"] = None
        return state

    def __repr__(self) -> str:
        return (f"PlayDataset({str(self.path)!r}, {self.n_frames} frames, {self.n_episodes} episodes, "
                f"{self.n_annotations} annotations, keys={self.keys})")


def open_dataset(path: str | os.PathLike) -> PlayDataset:
    """Open a dataset read-only; DatasetError naming the file if it is missing, corrupt or foreign."""
    return PlayDataset(path)


class ConcatDataset:
    """Several datasets read as one, in the order given: frames, episodes and annotations of
    member ``i`` follow those of member ``i - 1`` (indices shifted by the frames and episodes
    before it), so that a model trains on data collected in several runs without copying them.

    Its keys are those every member has; ``members`` pairs each member with its first frame here.
    """

    def __init__(self, datasets: Sequence[PlayDataset]) -> None:
        if not datasets:
            raise ValueError("ConcatDataset needs at least one dataset")
        self.datasets = list(datasets)
        self.keys = tuple(k for k in self.datasets[0].keys if all(k in d.keys for d in self.datasets))
        firsts = np.cumsum([0] + [d.n_frames for d in self.datasets])
        self.members: list[tuple[PlayDataset, int]] = list(zip(self.datasets, (int(x) for x in firsts[:-1])))
        self.n_frames = int(firsts[-1])
        self.episodes: list[Episode] = []
        self.annotations: list[Annotation] = []
        for d, first in self.members:
            ep0 = len(self.episodes)
            self.episodes += [Episode(ep0 + e.index, e.start + first, e.stop + first, e.scene, e.seed)
                              for e in d.episodes]
            self.annotations += [Annotation(a.start + first, a.stop + first, a.task, a.phrasing, ep0 + a.episode)
                                 for a in d.annotations]
        self.n_episodes, self.n_annotations = len(self.episodes), len(self.annotations)
        sizes = [d.image_size for d in self.datasets]
        self.image_size = None if None in sizes else min(s for s in sizes if s is not None)
        self.configs = [d.config for d in self.datasets]
        self.versions = [d.versions for d in self.datasets]

    def read(self, key: str, start: int, stop: int) -> np.ndarray:
        """Frames [start, stop) of ``key``, from whichever members hold them."""
        if key not in self.keys:
            raise KeyError(f"unknown key {key!r}; every member has: {', '.join(self.keys)}")
        if not 0 <= start <= stop <= self.n_frames:
            raise IndexError(f"frame range [{start}, {stop}) outside [0, {self.n_frames})")
        parts = [d.read(key, max(start, first) - first, min(stop, first + d.n_frames) - first)
                 for d, first in self.members if start < first + d.n_frames and first < stop]
        if not parts:  # an empty range
            return self.datasets[0].read(key, 0, 0)
        return parts[0] if len(parts) == 1 else np.concatenate(parts)

    def close(self) -> None:
        for d in self.datasets:
            d.close()

    def __repr__(self) -> str:
        return (f"ConcatDataset({[str(d.path) for d in self.datasets]}, {self.n_frames} frames, "
                f"{self.n_episodes} episodes, {self.n_annotations} annotations, keys={self.keys})")


def open_datasets(paths: Sequence[str | os.PathLike]) -> PlayDataset | ConcatDataset:
    """One dataset opened as :func:`open_dataset` does, or several as one :class:`ConcatDataset`."""
    if not paths:
        raise ValueError("no dataset given")
    if len(paths) == 1:
        return open_dataset(paths[0])
    resolved = [Path(p).resolve() for p in paths]
    if len(set(resolved)) < len(resolved):
        raise ValueError(f"a dataset is given twice: {[str(p) for p in paths]}")
    return ConcatDataset([open_dataset(p) for p in paths])
