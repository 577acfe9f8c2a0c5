"""Reading a LeRobotDataset v3.0 folder into a play dataset (see :mod:`nvs_envs.data.lerobot`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping, Sequence
from itertools import pairwise
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from nvs_envs.cameras import GRIPPER, STATIC
from nvs_envs.data.lerobot.layout import (
    INFO_PATH,
    NVS,
    REQUIRED,
    TASKS_PATH,
    VECTORS,
    VIDEOS,
    pa,
    pc,
    pq,
)
from nvs_envs.data.store import (
    Annotation,
    DatasetError,
    check_image_size,
    frame_spec,
)
from nvs_envs.data.writer import DatasetWriter
from nvs_envs.scene.variants import SCENES


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from None


def _read_parquets(root: Path, folder: str) -> pa.Table:
    paths = sorted((root / folder).glob("*/*.parquet"))
    if not paths:
        raise DatasetError(f"{root}: no {folder}/chunk-*/file-*.parquet")
    try:
        return pa.concat_tables([_read_table(p) for p in paths], promote_options="permissive")
    except pa.ArrowException as exc:
        raise DatasetError(f"{root}: the {folder} files do not fit together ({exc})") from None


def _read_table(path: Path) -> pa.Table:
    try:
        return pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: cannot read ({exc})") from None


def _task_strings(path: Path) -> list[str]:
    """The task strings by task_index: the pandas index (LeRobot's layout) or a ``task`` column."""
    table = _read_table(path)
    meta = json.loads((table.schema.metadata or {}).get(b"pandas", b"{}"))
    names = [c for c in meta.get("index_columns", []) if isinstance(c, str)] + ["task"]
    column = next((c for c in names if c in table.column_names), None)
    if column is None or "task_index" not in table.column_names:
        raise DatasetError(f"{path}: no task strings (expected task_index and the task as index or 'task' column)")
    order = np.argsort(table["task_index"].to_numpy())
    return [table[column][int(i)].as_py() for i in order]


def _vectors(table: pa.Table, name: str, width: int) -> np.ndarray:
    col = table[name].combine_chunks()
    values = col.flatten() if isinstance(col.type, (pa.ListType, pa.FixedSizeListType, pa.LargeListType)) else col
    return np.asarray(values.to_numpy(zero_copy_only=False), np.float32).reshape(len(table), width)


class _VideoReader:
    """Frames of one camera's MP4 files, read forward (a file reopens only to go back)."""

    def __init__(self, root: Path, template: str, key: str) -> None:
        self.root, self.template, self.key = root, template, key
        self._path: Path | None = None
        self._frames: Iterator[bytes] | None = None
        self._size = (0, 0)
        self._pos = 0

    def read(self, chunk: int, file: int, first: int, n: int) -> np.ndarray:
        """Frames [first, first + n) of the (chunk, file) video, as (n, H, W, 3) uint8."""
        import imageio_ffmpeg

        path = self.root / self.template.format(video_key=self.key, chunk_index=chunk, file_index=file)
        if path != self._path or first < self._pos:
            if not path.exists():
                raise DatasetError(f"{path}: no such video")
            self.close()
            self._frames = imageio_ffmpeg.read_frames(str(path), pix_fmt="rgb24")
            self._size = next(self._frames)["size"]
            self._path, self._pos = path, 0
        width, height = self._size
        out = []
        for raw in self._frames:
            if self._pos >= first:
                out.append(np.frombuffer(raw, np.uint8).reshape(height, width, 3))
            self._pos += 1
            if len(out) == n:
                return np.stack(out)
        raise DatasetError(f"{path}: ends at frame {self._pos}, the episode needs frames {first}..{first + n - 1}")

    def close(self) -> None:
        if self._frames is not None:
            self._frames.close()
            self._frames = None


def _image_size(shapes: Mapping[str, tuple[int, ...]], where: Path) -> int | None:
    """The store's image_size for camera frames of these (H, W, 3) shapes; DatasetError if none fits."""
    native = {"rgb_static": (STATIC.height, STATIC.width, 3), "rgb_gripper": (GRIPPER.height, GRIPPER.width, 3),
              "rgb_novel": (GRIPPER.height, GRIPPER.width, 3)}
    if all(tuple(s) == native[k] for k, s in shapes.items()):
        return None
    sides = {tuple(s) for s in shapes.values()}
    if len(sides) == 1:
        height, width, channels = next(iter(sides))
        if height == width and channels == 3:
            try:
                check_image_size(height, False)
            except ValueError as exc:
                raise DatasetError(f"{where}: {exc}") from None
            return height
    raise DatasetError(f"{where}: camera frames of shapes {dict(shapes)} are neither the cameras' own "
                       "(static 200 x 200, gripper 84 x 84) nor one square side for all")


def import_lerobot(src_dir: str | os.PathLike, out: str | os.PathLike, *, scene: str | None = None,
                   compression: str = "lzf", progress: bool = True) -> Path:
    """Read a LeRobotDataset v3.0 folder into a dataset file ``out``.

    ``scene`` is the scene of episodes without an ``nvs/scene`` column. Rerunning into the same
    ``out`` continues an interrupted import.
    """
    root = Path(src_dir)
    info = _read_json(root / INFO_PATH)
    version = str(info.get("codebase_version", ""))
    if not version.startswith("v3."):
        raise DatasetError(f"{root}: LeRobot dataset version {version or '<none>'}; this reads v3.x "
                           "(convert older ones with lerobot's convert_dataset_v21_to_v30)")
    if scene is not None and scene.upper() not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; valid scenes: {', '.join(SCENES)}")
    features = info.get("features", {})
    for key, name in VECTORS.items():
        want = list(frame_spec(key)[0])
        if name in features and list(features[name]["shape"]) != want:
            raise DatasetError(f"{root}: feature {name} has shape {features[name]['shape']}, {key} needs {want}")
    missing = [VECTORS[k] for k in REQUIRED if VECTORS[k] not in features]
    if missing:
        raise DatasetError(f"{root}: not a dataset of this desk: no {', '.join(missing)} "
                           f"(needs {', '.join(VECTORS[k] for k in REQUIRED)})")
    cams = {k: v for k, v in VIDEOS.items() if v in features and features[v]["dtype"] == "video"}
    novel = "rgb_novel" in cams and "novel_theta" in features
    cams = {k: v for k, v in cams.items() if k != "rgb_novel" or novel}
    images = "rgb_static" in cams and "rgb_gripper" in cams
    cams = cams if images else {}
    image_size = _image_size({k: tuple(features[v]["shape"]) for k, v in cams.items()}, root) if images else None
    clean = VECTORS["clean_actions"] in features
    tasks = _task_strings(root / TASKS_PATH)
    eps = _read_parquets(root, "meta/episodes").sort_by("episode_index").to_pylist()
    fps = int(info["fps"])
    config = {"source": "lerobot", "lerobot_dir": str(root.resolve()), "default_scene": scene}
    readers = {k: _VideoReader(root, info["video_path"], v) for k, v in cams.items()}
    data_file: tuple[int, int] | None = None
    table: pa.Table | None = None
    try:
        with DatasetWriter(out, config, novel=novel, images=images, clean=clean, compression=compression,
                           image_size=image_size) as writer, \
                tqdm(total=len(eps), initial=writer.n_episodes, unit="ep", desc=f"import {root}",
                     disable=not progress) as bar:
            for row in eps[writer.n_episodes:]:
                where = (int(row["data/chunk_index"]), int(row["data/file_index"]))
                path = root / info["data_path"].format(chunk_index=where[0], file_index=where[1])
                if where != data_file:
                    table, data_file = _read_table(path), where
                rows = table.filter(pc.equal(table["episode_index"], row["episode_index"]))
                rows = rows.sort_by("frame_index")
                if len(rows) != row["length"]:
                    raise DatasetError(f"{root}: episode {row['episode_index']} has {len(rows)} frames in "
                                       f"{path.name}, its metadata says {row['length']}")
                frames = _episode_frames(rows, row, readers, fps, clean, novel)
                writer.append_episode(frames, _episode_annotations(row, rows, tasks),
                                      _episode_scene(row, scene, root),
                                      -1 if row.get(NVS + "seed") is None else int(row[NVS + "seed"]),
                                      None if row.get(NVS + "start_state") is None
                                      else np.asarray(row[NVS + "start_state"]))
                bar.update(1)
    finally:
        for r in readers.values():
            r.close()
    return Path(out)


def _episode_frames(rows: pa.Table, row: Mapping[str, Any], readers: Mapping[str, _VideoReader], fps: int,
                    clean: bool, novel: bool) -> dict[str, np.ndarray]:
    frames = {k: _vectors(rows, VECTORS[k], frame_spec(k)[0][0]) for k in REQUIRED}
    if VECTORS["actions"] in rows.column_names:
        frames["actions"] = _vectors(rows, VECTORS["actions"], 7)
    else:  # CALVIN's absolute action: the TCP pose after the step, and the sent gripper command
        pose = np.concatenate([frames["robot_obs"][1:, :6], frames["robot_obs"][-1:, :6]])
        frames["actions"] = np.concatenate([pose, frames["rel_actions"][:, 6:]], axis=1)
    if clean:
        frames["clean_actions"] = _vectors(rows, VECTORS["clean_actions"], 7)
    if novel:
        frames["novel_theta"] = _vectors(rows, "novel_theta", 1)[:, 0]
    timestamps = rows["timestamp"].to_numpy()
    for key, reader in readers.items():
        prefix = f"videos/{reader.key}/"
        first = round((row[prefix + "from_timestamp"] + float(timestamps[0])) * fps)
        frames[key] = reader.read(int(row[prefix + "chunk_index"]), int(row[prefix + "file_index"]), first,
                                  len(rows))
    return frames


def _episode_annotations(row: Mapping[str, Any], rows: pa.Table, tasks: Sequence[str]) -> list[Annotation]:
    """Our annotations of an episode: the nvs/ columns, else one per run of a task."""
    if row.get(NVS + "ann_start") is not None:
        return [Annotation(int(a), int(b), str(t), str(p)) for a, b, t, p in
                zip(row[NVS + "ann_start"], row[NVS + "ann_stop"], row[NVS + "ann_task"], row[NVS + "ann_phrasing"])]
    index = rows["task_index"].to_numpy()
    cuts = [0, *(np.flatnonzero(np.diff(index)) + 1).tolist(), len(index)]
    return [Annotation(a, b, tasks[index[a]], tasks[index[a]]) for a, b in pairwise(cuts)]


def _episode_scene(row: Mapping[str, Any], default: str | None, where: Path) -> str:
    if row.get(NVS + "scene"):
        return str(row[NVS + "scene"])
    if default is None:
        raise DatasetError(f"{where}: episode {row['episode_index']} has no nvs/scene; pass a scene")
    return default.upper()
