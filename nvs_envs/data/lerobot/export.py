"""Writing a play dataset as a LeRobotDataset v3.0 folder (see :mod:`nvs_envs.data.lerobot`).
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from nvs_envs.data.lerobot.layout import (
    CHUNKS_SIZE,
    CODEBASE_VERSION,
    DATA_FILE_MB,
    DATA_PATH,
    DEFAULT_FEATURES,
    EPISODE_MODES,
    EPISODES_PATH,
    INFO_PATH,
    NAMES,
    NVS,
    PIX_FMT,
    QUANTILES,
    ROBOT_TYPE,
    SCALARS,
    STAT_FRAMES,
    STATS_PATH,
    TASKS_PATH,
    UNLABELLED_TASK,
    VECTORS,
    VIDEO_CODEC,
    VIDEO_FILE_MB,
    VIDEO_PATH,
    VIDEOS,
    pa,
    pq,
)
from nvs_envs.data.replay import pack_state, unpack_state
from nvs_envs.data.store import (
    Annotation,
    DatasetError,
    PlayDataset,
    frame_spec,
    open_dataset,
)


@dataclass(frozen=True)
class LeRobotExportConfig:
    """How :func:`export_lerobot` cuts episodes and encodes the videos."""

    episodes: str = "annotations"  # one LeRobot episode per annotation, or "whole": one per our episode
    unlabelled_task: str = UNLABELLED_TASK  # with "whole": the task of frames no annotation covers
    crf: int = 18  # H.264 constant rate factor (0 lossless ... 51; 18 is visually lossless)
    gop: int = 2  # frames between keyframes: LeRobot's choice, so a random frame decodes fast
    data_file_mb: float = DATA_FILE_MB
    video_file_mb: float = VIDEO_FILE_MB

    def __post_init__(self) -> None:
        if self.episodes not in EPISODE_MODES:
            raise ValueError(f"episodes must be one of {', '.join(EPISODE_MODES)}, got {self.episodes!r}")
        if not self.unlabelled_task:
            raise ValueError("unlabelled_task must be a non-empty string")
        if not 0 <= self.crf <= 51:
            raise ValueError(f"crf must be from 0 to 51, got {self.crf}")
        if self.gop < 1 or self.data_file_mb <= 0 or self.video_file_mb <= 0:
            raise ValueError("gop, data_file_mb and video_file_mb must be positive")


@dataclass(frozen=True)
class _Piece:
    """One LeRobot episode: frames [start, stop) of a source episode, their tasks and annotations."""

    source: int
    start: int
    stop: int
    tasks: list[str]  # one per frame
    annotations: list[Annotation]  # frames counted from ``start``


def _next_file(chunk: int, file: int) -> tuple[int, int]:
    return (chunk + 1, 0) if file == CHUNKS_SIZE - 1 else (chunk, file + 1)


class _ParquetFiles:
    """Appends tables to ``template`` files, starting the next file once one passes ``limit_mb``."""

    def __init__(self, root: Path, template: str, limit_mb: float) -> None:
        self.root, self.template, self.limit = root, template, limit_mb * 2**20
        self.chunk = self.file = 0
        self._writer: pq.ParquetWriter | None = None
        self._bytes = 0

    def rolls_over(self) -> bool:
        """Whether the next table starts a new file."""
        return self._writer is not None and self._bytes >= self.limit

    def write(self, table: pa.Table) -> tuple[int, int]:
        """Append ``table``; returns the (chunk, file) index it went to."""
        if self.rolls_over():
            self.close()
            self.chunk, self.file = _next_file(self.chunk, self.file)
        if self._writer is None:
            path = self.root / self.template.format(chunk_index=self.chunk, file_index=self.file)
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = pq.ParquetWriter(path, table.schema, compression="snappy")
            self._bytes = 0
        self._writer.write_table(table)
        self._bytes += table.nbytes
        return self.chunk, self.file

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class _VideoFiles:
    """One camera's MP4 files: episodes appended in turn to one ffmpeg stream, the next file once one
    passes ``video_file_mb`` on disk (ffmpeg's buffers lag the encoded size by well under 1 MB) or
    the data parquet moves on to its next file."""

    def __init__(self, root: Path, key: str, fps: int, config: LeRobotExportConfig) -> None:
        self.root, self.key, self.fps, self.config = root, key, fps, config
        self.chunk = self.file = 0
        self.frames = 0  # frames in the open file
        self._path: Path | None = None
        self._writer: Any = None

    def write(self, images: np.ndarray, new_file: bool = False) -> dict[str, Any]:
        """Append an episode's (T, H, W, 3) uint8 frames (to a new file with ``new_file``); returns its
        episodes-parquet video columns."""
        import imageio_ffmpeg

        if self._writer is not None and (new_file or self._path.stat().st_size >= self.config.video_file_mb * 2**20):
            self.close()
            self.chunk, self.file = _next_file(self.chunk, self.file)
        if self._writer is None:
            self._path = self.root / VIDEO_PATH.format(video_key=self.key, chunk_index=self.chunk,
                                                       file_index=self.file)
            self._path.parent.mkdir(parents=True, exist_ok=True)
            height, width = images.shape[1:3]
            self._writer = imageio_ffmpeg.write_frames(
                str(self._path), (width, height), fps=self.fps, codec=VIDEO_CODEC, pix_fmt_out=PIX_FMT,
                quality=None, macro_block_size=1, ffmpeg_log_level="error",
                output_params=["-crf", str(self.config.crf), "-g", str(self.config.gop)])
            self._writer.send(None)
            self.frames = 0
        for image in images:
            self._writer.send(np.ascontiguousarray(image))
        start, self.frames = self.frames, self.frames + len(images)
        prefix = f"videos/{self.key}/"
        return {prefix + "chunk_index": self.chunk, prefix + "file_index": self.file,
                prefix + "from_timestamp": start / self.fps, prefix + "to_timestamp": self.frames / self.fps}

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


def _stats(values: np.ndarray, image: bool) -> dict[str, np.ndarray]:
    """LeRobot's per-episode stats of a feature: per entry, or per channel in [0, 1] (shape (3, 1, 1))."""
    if image:
        frames = values[np.unique(np.linspace(0, len(values) - 1, STAT_FRAMES).round().astype(int))]
        flat = frames.reshape(-1, 3).astype(np.float64) / 255.0
        count, shape = len(frames), (3, 1, 1)
    else:
        flat = values.reshape(len(values), -1).astype(np.float64)
        count, shape = len(values), (flat.shape[1],)
    out = {"min": flat.min(0), "max": flat.max(0), "mean": flat.mean(0), "std": flat.std(0)}
    out.update({f"q{round(q * 100):02d}": np.quantile(flat, q, axis=0) for q in QUANTILES})
    out = {k: v.reshape(shape) for k, v in out.items()}
    out["count"] = np.array([count])
    return out


def _aggregate(stats: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Dataset stats from episode stats, as LeRobot's ``aggregate_feature_stats`` combines them."""
    counts = np.stack([s["count"] for s in stats]).astype(np.float64)
    total = counts.sum(0)
    means = np.stack([s["mean"] for s in stats])
    weights = counts.reshape(counts.shape + (1,) * (means.ndim - counts.ndim))
    mean = (means * weights).sum(0) / total
    var = ((np.stack([s["std"] for s in stats]) ** 2 + (means - mean) ** 2) * weights).sum(0) / total
    out = {"min": np.stack([s["min"] for s in stats]).min(0), "max": np.stack([s["max"] for s in stats]).max(0),
           "mean": mean, "std": np.sqrt(var), "count": total.astype(np.int64)}
    for q in (k for k in stats[0] if k.startswith("q")):
        out[q] = (np.stack([s[q] for s in stats]) * weights).sum(0) / total
    return out


def _pieces(ds: PlayDataset, config: LeRobotExportConfig) -> list[_Piece]:
    """The LeRobot episodes of ``ds`` under ``config.episodes``."""
    by_episode: dict[int, list[Annotation]] = {}
    for a in ds.annotations:
        by_episode.setdefault(a.episode, []).append(a)
    pieces = []
    for ep in ds.episodes:
        anns = by_episode.get(ep.index, [])
        if config.episodes == "annotations":
            pieces += [_Piece(ep.index, a.start - ep.start, a.stop - ep.start, [a.phrasing] * (a.stop - a.start),
                              [Annotation(0, a.stop - a.start, a.task, a.phrasing)]) for a in anns]
            continue
        tasks = [config.unlabelled_task] * len(ep)
        for a in sorted(anns, key=lambda a: a.start):  # the latest-starting annotation over a frame names its task
            tasks[a.start - ep.start:a.stop - ep.start] = [a.phrasing] * (a.stop - a.start)
        local = [Annotation(a.start - ep.start, a.stop - ep.start, a.task, a.phrasing) for a in anns]
        pieces.append(_Piece(ep.index, 0, len(ep), tasks, local))
    return pieces


class _StartStates:
    """Simulator states at frames inside episodes, replayed from the episodes' stored start states."""

    def __init__(self, ds: PlayDataset) -> None:
        self.ds = ds
        self._envs: dict[str, Any] = {}

    def at(self, episode: int, frames: Sequence[int]) -> dict[int, np.ndarray | None]:
        """Packed states of ``episode`` at local ``frames`` (None throughout without a start state)."""
        packed = self.ds.start_state(episode)
        if packed is None or not frames or max(frames) == 0:
            return {t: packed for t in frames}
        from nvs_envs.data.render import STATE_TOLERANCE

        ep = self.ds.episodes[episode]
        rec = self.ds.window(ep.start, ep.start + max(frames) + 1, ("robot_obs", "scene_obs", "rel_actions"))
        env = self._env(ep.scene)
        obs, _ = env.reset(options={"sim_state": unpack_state(packed)})
        wanted, last, out = set(frames), max(frames), {}
        for t in range(last + 1):
            error = max(float(np.abs(obs[k] - rec[k][t]).max()) for k in ("robot_obs", "scene_obs"))
            if error > STATE_TOLERANCE:
                raise DatasetError(f"{self.ds.path}: episode {episode} does not replay: at frame {t} its state is "
                                   f"{error:.2g} off the record (another mujoco or a changed desk?)")
            if t in wanted:
                out[t] = pack_state(env.unwrapped.get_state())
            if t < last:
                obs, *_ = env.step(rec["rel_actions"][t])
        return out

    def _env(self, scene: str) -> Any:
        if scene not in self._envs:
            from nvs_envs.envs.desk_env import DeskEnv

            self._envs[scene] = DeskEnv(scene=scene, obs_mode="state", language=False)
        return self._envs[scene]

    def close(self) -> None:
        for env in self._envs.values():
            env.close()
        self._envs.clear()


def _features(ds: PlayDataset, exported: Sequence[str]) -> dict[str, dict[str, Any]]:
    """info.json's features of the exported keys, then LeRobot's bookkeeping ones."""
    features: dict[str, dict[str, Any]] = {}
    for key in exported:
        shape, _ = frame_spec(key, ds.image_size)
        if key in VECTORS:
            features[VECTORS[key]] = {"dtype": "float32", "shape": list(shape), "names": list(NAMES[key])}
        elif key in SCALARS:
            features[SCALARS[key]] = {"dtype": "float32", "shape": [1], "names": None}
        else:
            height, width, channels = shape
            features[VIDEOS[key]] = {
                "dtype": "video", "shape": list(shape), "names": ["height", "width", "channels"],
                "info": {"video.height": height, "video.width": width, "video.codec": "h264",
                         "video.pix_fmt": PIX_FMT, "video.is_depth_map": False, "video.fps": ds.fps,
                         "video.channels": channels, "has_audio": False}}
    for name, dtype in DEFAULT_FEATURES.items():
        features[name] = {"dtype": dtype, "shape": [1], "names": None}
    for ft in features.values():
        if ft["dtype"] != "video":
            ft["fps"] = ds.fps
    return features


def _column(values: np.ndarray, dtype: str) -> pa.Array:
    """A parquet column: a plain one for one value a frame, else a fixed-size list (HF datasets' Sequence)."""
    arr = np.ascontiguousarray(values, dtype=dtype)
    if arr.ndim == 1:
        return pa.array(arr)
    return pa.FixedSizeListArray.from_arrays(pa.array(arr.reshape(-1)), arr.shape[1])


def _tasks_table(tasks: Sequence[str]) -> pa.Table:
    """meta/tasks.parquet as pandas writes LeRobot's DataFrame(task_index, index=task strings)."""
    index = "__index_level_0__"
    pandas_meta = {
        "index_columns": [index],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64",
                     "numpy_type": "int64", "metadata": None},
                    {"name": None, "field_name": index, "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    schema = pa.schema([("task_index", pa.int64()), (index, pa.string())],
                       metadata={"pandas": json.dumps(pandas_meta)})
    return pa.table({"task_index": np.arange(len(tasks), dtype=np.int64), index: list(tasks)}, schema=schema)


def _json_stats(stats: Mapping[str, Mapping[str, np.ndarray]]) -> dict[str, dict[str, list]]:
    return {k: {s: v.tolist() for s, v in st.items()} for k, st in stats.items()}


def export_lerobot(src: str | os.PathLike | PlayDataset, out_dir: str | os.PathLike,
                   config: LeRobotExportConfig = LeRobotExportConfig(), *, progress: bool = True) -> Path:
    """Write dataset ``src`` as a LeRobotDataset v3.0 folder ``out_dir`` (which must be empty or absent).

    Depth is left out; RGB images need even sides (LeRobot's yuv420p videos).
    """
    ds = src if isinstance(src, PlayDataset) else open_dataset(src)
    out = Path(out_dir)
    if out.exists() and any(out.iterdir()):
        raise ValueError(f"{out}: export folder is not empty")
    exported = [k for k in (*VECTORS, *SCALARS, *VIDEOS) if k in ds.keys]
    videos = [k for k in exported if k in VIDEOS]
    for key in videos:
        height, width = frame_spec(key, ds.image_size)[0][:2]
        if height % 2 or width % 2:
            raise ValueError(f"{ds.path}: {key} is {height} x {width}; LeRobot's {PIX_FMT} videos need even sides")
    pieces = _pieces(ds, config)
    if not pieces:
        raise ValueError(f"{ds.path}: nothing to export (no annotations; episodes='whole' exports unlabelled play)")
    features = _features(ds, exported)
    out.mkdir(parents=True, exist_ok=True)
    task_index: dict[str, int] = {}
    data = _ParquetFiles(out, DATA_PATH, config.data_file_mb)
    episodes = _ParquetFiles(out, EPISODES_PATH, config.data_file_mb)
    streams = {k: _VideoFiles(out, VIDEOS[k], ds.fps, config) for k in videos}
    states = _StartStates(ds)
    all_stats: list[dict[str, dict[str, np.ndarray]]] = []
    frame = 0
    try:
        with tqdm(total=sum(p.stop - p.start for p in pieces), unit="frame", desc=f"export {out}",
                  disable=not progress) as bar:
            for source in sorted({p.source for p in pieces}):
                mine = [(i, p) for i, p in enumerate(pieces) if p.source == source]
                ep = ds.episodes[source]
                window = ds.window(ep.start, ep.stop, exported)
                start_states = states.at(source, sorted({p.start for _, p in mine}))
                for e, piece in mine:
                    n = piece.stop - piece.start
                    frames = {k: v[piece.start:piece.stop] for k, v in window.items()}
                    tasks = [task_index.setdefault(t, len(task_index)) for t in piece.tasks]
                    columns = {VECTORS.get(k, SCALARS.get(k)): frames[k] for k in exported if k not in VIDEOS}
                    columns.update({"timestamp": np.arange(n) / ds.fps, "frame_index": np.arange(n),
                                    "episode_index": np.full(n, e), "index": frame + np.arange(n),
                                    "task_index": np.asarray(tasks)})
                    table = pa.table({name: _column(columns[name], ft["dtype"])
                                      for name, ft in features.items() if ft["dtype"] != "video"})
                    new_data_file = data.rolls_over()
                    chunk, file = data.write(table)
                    row: dict[str, Any] = {"episode_index": e, "tasks": list(dict.fromkeys(piece.tasks)),
                                           "length": n, "data/chunk_index": chunk, "data/file_index": file,
                                           "dataset_from_index": frame, "dataset_to_index": frame + n}
                    for key in videos:
                        row.update(streams[key].write(frames[key], new_data_file))
                    stats = {name: _stats(np.asarray(columns[name], features[name]["dtype"]), False)
                             for name in table.column_names}
                    stats.update({VIDEOS[k]: _stats(frames[k], True) for k in videos})
                    all_stats.append(stats)
                    row.update({f"stats/{name}/{s}": v.tolist() for name, st in stats.items() for s, v in st.items()})
                    state = start_states[piece.start]
                    row.update({NVS + "scene": ep.scene, NVS + "seed": ep.seed,
                                NVS + "start_state": None if state is None else state.tolist(),
                                NVS + "source_episode": source, NVS + "source_start": piece.start,
                                NVS + "ann_start": [a.start for a in piece.annotations],
                                NVS + "ann_stop": [a.stop for a in piece.annotations],
                                NVS + "ann_task": [a.task for a in piece.annotations],
                                NVS + "ann_phrasing": [a.phrasing for a in piece.annotations]})
                    row["meta/episodes/chunk_index"], row["meta/episodes/file_index"] = episodes.chunk, episodes.file
                    episodes.write(pa.Table.from_pylist([row], schema=_episode_schema(row)))
                    frame += n
                    bar.update(n)
    finally:
        data.close()
        episodes.close()
        for s in streams.values():
            s.close()
        states.close()
    pq.write_table(_tasks_table(list(task_index)), out / TASKS_PATH)
    stats = {name: _aggregate([s[name] for s in all_stats]) for name in all_stats[0]}
    (out / STATS_PATH).write_text(json.dumps(_json_stats(stats), indent=4))
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": ROBOT_TYPE, "total_episodes": len(pieces),
            "total_frames": frame, "total_tasks": len(task_index), "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": config.data_file_mb, "video_files_size_in_mb": config.video_file_mb,
            "fps": ds.fps, "splits": {"train": f"0:{len(pieces)}"}, "data_path": DATA_PATH,
            "video_path": VIDEO_PATH if videos else None, "features": features,
            "nvs_desk": {"episodes": config.episodes, "source": ds.path.name, "source_config": ds.config,
                         "versions": ds.versions}}
    (out / INFO_PATH).write_text(json.dumps(info, indent=4))
    return out


def _episode_schema(row: Mapping[str, Any]) -> pa.Schema:
    """The episodes parquet's columns: fixed types, so that every row (and file) has the same schema."""
    fields = []
    for name, value in row.items():
        if name in (NVS + "scene",):
            kind = pa.string()
        elif name == "tasks" or name in (NVS + "ann_task", NVS + "ann_phrasing"):
            kind = pa.list_(pa.string())
        elif name in (NVS + "ann_start", NVS + "ann_stop"):
            kind = pa.list_(pa.int64())
        elif name == NVS + "start_state":
            kind = pa.list_(pa.float64())
        elif name.startswith("stats/"):
            depth = np.ndim(value) - 1
            kind = pa.list_(pa.int64() if name.endswith("/count") else pa.float64())
            for _ in range(depth):
                kind = pa.list_(kind)
        elif name.endswith("_timestamp"):
            kind = pa.float64()
        else:
            kind = pa.int64()
        fields.append((name, kind))
    return pa.schema(fields)
