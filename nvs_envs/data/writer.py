"""Writing the play-data store: a file created, or reopened to append, one whole episode at a time.

The layout and its crash-safety rules are described in :mod:`nvs_envs.data.store`, which reads
what this module writes.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from nvs_envs.data.store import (
    COMPRESSIONS, EPISODE_FIELDS, FORMAT, FPS, FRAME_SPECS, GZIP_LEVEL, IMAGE_CHUNK, LANG_FIELDS, RGB_KEYS, STR_DTYPE,
    VECTOR_CHUNK, VERSION, Annotation, DatasetError, canonical_config, check_image_size, committed, frame_keys,
    frame_spec, open_h5, stored_image_size,
)
from nvs_envs.images import resize_images
from nvs_envs.provenance import versions
from nvs_envs.scene.variants import SCENES


def _no_evictions(f: h5py.File) -> None:
    """Make HDF5 write metadata only when flushed (see the module docstring)."""
    cfg = f.id.get_mdc_config()
    cfg.incr_mode = 0  # H5C_incr__off
    cfg.flash_incr_mode = 0  # H5C_flash_incr__off
    cfg.decr_mode = 0  # H5C_decr__off
    cfg.evictions_enabled = False
    f.id.set_mdc_config(cfg)


class DatasetWriter:
    """Creates a dataset file, or reopens one to append (truncating uncommitted rows).

    ``config`` (JSON-serialisable) describes how the data was made; reopening needs the same
    config, depth and novel flags and image size, or raises DatasetError saying what differs.
    With ``image_size`` the RGB images are stored resized to that square side (by
    :func:`nvs_envs.images.resize_images`, as a model of that input size resizes them itself).
    """

    def __init__(self, path: str | os.PathLike, config: Mapping[str, Any], depth: bool = False,
                 novel: bool = False, *, images: bool = True, clean: bool = False, compression: str = "lzf",
                 image_size: int | None = None) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f"unknown compression {compression!r}; valid: {', '.join(COMPRESSIONS)}")
        check_image_size(image_size, depth)
        self.image_size = image_size
        self.path = Path(path)
        self.config_json = canonical_config(config)
        self.keys = frame_keys(depth, novel, images=images, clean=clean)
        if self.path.exists():
            self._file = self._reopen()
        else:
            self._file = self._create(compression)
        _no_evictions(self._file)

    # ------------------------------------------------------------ setup
    def _create(self, compression: str) -> h5py.File:
        tmp = self.path.with_name(self.path.name + ".creating")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with h5py.File(tmp, "w", fs_strategy="none") as f:
            f.attrs.update(format=FORMAT, version=VERSION, fps=FPS, n_frames=0, n_episodes=0, n_annotations=0,
                           config=self.config_json, versions=json.dumps(versions()), depth="depth_static" in self.keys,
                           novel="rgb_novel" in self.keys, images="rgb_static" in self.keys,
                           clean="clean_actions" in self.keys, compression=compression,
                           image_size=self.image_size or 0)
            comp = {} if compression == "none" else {"compression": compression}
            if compression == "gzip":
                comp["compression_opts"] = GZIP_LEVEL
            for key in self.keys:
                shape, dtype = frame_spec(key, self.image_size)
                chunk = IMAGE_CHUNK if len(shape) >= 2 else VECTOR_CHUNK
                f.create_dataset(key, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype,
                                 chunks=(chunk, *shape), shuffle=bool(comp) and dtype.kind == "f", **comp)
            for name, fields in (("episodes", EPISODE_FIELDS), ("lang", LANG_FIELDS)):
                g = f.create_group(name)
                for field in fields:
                    dtype = STR_DTYPE if field in ("scene", "task", "phrasing") else np.int64
                    g.create_dataset(field, shape=(0,), maxshape=(None,), dtype=dtype, chunks=(1024,))
        os.replace(tmp, self.path)  # a killed creation leaves only the .creating file
        self.n_frames = self.n_episodes = self.n_annotations = 0
        return h5py.File(self.path, "r+")

    def _reopen(self) -> h5py.File:
        f = open_h5(self.path, "r+")
        try:
            self.n_frames, self.n_episodes, self.n_annotations, keys = committed(f, self.path)
            stored = str(f.attrs["config"])
            if stored != self.config_json:
                raise DatasetError(f"{self.path}: the file was collected with another config "
                                   f"({_config_diff(json.loads(stored), json.loads(self.config_json))}); "
                                   "use the same options to resume, or another --out path")
            if keys != self.keys:
                raise DatasetError(f"{self.path}: the file has frame keys {keys}, the writer was asked for "
                                   f"{self.keys} (image / clean-action / depth / novel-view flags differ)")
            stored_size = stored_image_size(f)
            if stored_size != self.image_size:
                raise DatasetError(f"{self.path}: the file stores images at side {stored_size or 'native'}, "
                                   f"the writer was asked for {self.image_size or 'native'}")
            self._truncate(f)
        except Exception:
            f.close()
            raise
        return f

    def _truncate(self, f: h5py.File) -> None:
        """Drop rows past the committed counts (a killed writer's partial episode)."""
        for key in self.keys:
            if f[key].shape[0] != self.n_frames:
                f[key].resize(self.n_frames, axis=0)
        for name, fields, n in (("episodes", EPISODE_FIELDS + ("start_state",), self.n_episodes),
                                ("lang", LANG_FIELDS, self.n_annotations)):
            for field in fields:
                ds = f[name].get(field)
                if ds is not None and ds.shape[0] != n:
                    ds.resize(n, axis=0)
        f.flush()

    # ------------------------------------------------------------ append
    def append_episode(self, frames: Mapping[str, np.ndarray], annotations: Iterable[Any] = (),
                       scene: str = "D", seed: int = -1, start_state: np.ndarray | None = None) -> int:
        """Append one whole episode and commit it; returns its index.

        ``frames`` holds every key of this file (T frames each; RGB images at the cameras' size or
        already at the file's image size); ``annotations`` are objects or
        mappings with start, stop (episode-local, half-open), task and phrasing; ``start_state``
        is an optional float vector (the packed simulator state of frame 0).
        """
        arrays = self._check_frames(frames)
        n_steps = len(arrays["robot_obs"])
        labels = [_annotation(a, n_steps) for a in annotations]
        if scene not in SCENES:
            raise ValueError(f"unknown scene {scene!r}; valid scenes: {', '.join(SCENES)}")
        f, n0, e = self._file, self.n_frames, self.n_episodes
        for key, arr in arrays.items():
            f[key].resize(n0 + n_steps, axis=0)
            f[key][n0:] = arr
        self._append_rows(f["episodes"], e, {"start": [n0], "stop": [n0 + n_steps], "scene": [scene],
                                             "seed": [int(seed)]})
        self._write_start_state(f["episodes"], e, start_state)
        if labels:
            self._append_rows(f["lang"], self.n_annotations, {
                "start": [n0 + a.start for a in labels], "stop": [n0 + a.stop for a in labels],
                "task": [a.task for a in labels], "phrasing": [a.phrasing for a in labels],
                "episode": [e] * len(labels)})
        f.flush()  # the rows are on disk before the counts that commit them
        f.attrs["n_frames"] = n0 + n_steps
        f.attrs["n_episodes"] = e + 1
        f.attrs["n_annotations"] = self.n_annotations + len(labels)
        f.flush()
        self.n_frames, self.n_episodes = n0 + n_steps, e + 1
        self.n_annotations += len(labels)
        return e

    def task_counts(self) -> Counter[str]:
        """Committed annotations per task."""
        return Counter(t.decode() for t in self._file["lang/task"][:self.n_annotations])

    def _check_frames(self, frames: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        missing = [k for k in self.keys if k not in frames]
        extra = [k for k in frames if k not in self.keys]
        if missing or extra:
            raise ValueError(f"episode frames must have exactly the keys {self.keys}; "
                             f"missing {missing}, unexpected {extra}")
        out: dict[str, np.ndarray] = {}
        n = None
        for key in self.keys:
            shape, dtype = frame_spec(key, self.image_size)
            arr = np.asarray(frames[key])
            if self.image_size is not None and key in RGB_KEYS and arr.shape[1:] == FRAME_SPECS[key][0]:
                arr = resize_images(arr, self.image_size)
            if arr.ndim != len(shape) + 1 or arr.shape[1:] != shape:
                raise ValueError(f"frames[{key!r}] must have shape (T, {', '.join(map(str, shape))}), got {arr.shape}")
            if dtype.kind == "u" and arr.dtype != dtype:
                raise ValueError(f"frames[{key!r}] must be {dtype}, got {arr.dtype}")
            if n is None:
                n = len(arr)
            if len(arr) != n:
                raise ValueError(f"frames[{key!r}] has {len(arr)} frames, frames[{self.keys[0]!r}] has {n}")
            out[key] = arr.astype(dtype, copy=False)
        if not n:
            raise ValueError("an episode needs at least one frame")
        return out

    @staticmethod
    def _append_rows(group: h5py.Group, n: int, rows: Mapping[str, Sequence[Any]]) -> None:
        for field, values in rows.items():
            ds = group[field]
            ds.resize(n + len(values), axis=0)
            ds[n:] = np.array(values, dtype=object) if ds.dtype == STR_DTYPE else np.asarray(values, dtype=ds.dtype)

    def _write_start_state(self, group: h5py.Group, e: int, state: np.ndarray | None) -> None:
        ds = group.get("start_state")
        if state is None:
            if ds is not None:
                ds.resize(e + 1, axis=0)
                ds[e] = np.nan
            return
        vec = np.asarray(state, dtype=np.float64).ravel()
        if ds is None:
            ds = group.create_dataset("start_state", shape=(e, len(vec)), maxshape=(None, len(vec)),
                                      dtype=np.float64, chunks=(64, len(vec)), fillvalue=np.nan)
        elif ds.shape[1] != len(vec):
            raise ValueError(f"start_state has {len(vec)} values; this file stores {ds.shape[1]}")
        ds.resize(e + 1, axis=0)
        ds[e] = vec

    # ------------------------------------------------------------ lifetime
    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> DatasetWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _annotation(a: Any, n_steps: int) -> Annotation:
    """An Annotation from an object or mapping with start, stop, task, phrasing; checked against T."""
    get = a.get if isinstance(a, Mapping) else lambda k: getattr(a, k)
    try:
        ann = Annotation(int(get("start")), int(get("stop")), str(get("task")), str(get("phrasing")))
    except (AttributeError, KeyError) as exc:
        raise ValueError(f"an annotation needs start, stop, task and phrasing; got {a!r} ({exc})") from None
    if not 0 <= ann.start < ann.stop <= n_steps:
        raise ValueError(f"annotation frames [{ann.start}, {ann.stop}) outside the episode's [0, {n_steps})")
    return ann


def _config_diff(stored: Mapping[str, Any], wanted: Mapping[str, Any]) -> str:
    keys = sorted(set(stored) | set(wanted))
    diffs = [f"{k}: file {stored.get(k, '<absent>')!r} vs now {wanted.get(k, '<absent>')!r}"
             for k in keys if stored.get(k) != wanted.get(k)]
    return "; ".join(diffs)
