"""Play-data collection throughput and storage cost (printed, not asserted).

    python benchmarks/collect_speed.py --episodes 4 --workers 1,2

For each worker count: wall-clock steps/s of ``collect`` (experts + both cameras + writing),
steps/s per worker, bytes per step of the file (and per dataset), and the time to read a
random 64-frame window of every per-frame dataset with a cold chunk cache. First, in this
process after a warm-up, the steady-state steps/s of one worker (env + expert + both cameras)
and of the writer.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import h5py
import numpy as np

from nvs_envs.data import open_dataset
from nvs_envs.data.collector import CollectConfig, collect, collect_episode, file_config
from nvs_envs.data.store import COMPRESSIONS
from nvs_envs.data.writer import DatasetWriter


def window_read_ms(path: Path, n: int = 40, length: int = 64, seed: int = 0) -> float:
    """Mean milliseconds to read a random window of every per-frame dataset (no chunk cache)."""
    with open_dataset(path) as ds:
        keys = ds.keys
        total = ds.n_frames
    if total <= length:
        return float("nan")
    starts = np.random.default_rng(seed).integers(0, total - length, n)
    with h5py.File(path, "r", rdcc_nbytes=0) as f:
        t = time.perf_counter()
        for s in starts:
            for k in keys:
                f[k][s:s + length]
        return (time.perf_counter() - t) / n * 1e3


def storage(path: Path) -> tuple[float, dict[str, float]]:
    """File bytes per step and stored bytes per step of each per-frame dataset."""
    with open_dataset(path) as ds:
        keys, n = ds.keys, ds.n_frames
    with h5py.File(path, "r") as f:
        per_key = {k: f[k].id.get_storage_size() / n for k in keys}
    return path.stat().st_size / n, per_key


def per_step_split(config: CollectConfig, episodes: int, compression: str, out: Path) -> None:
    """One process: time of env + expert + rendering per step, and of writing per step."""
    t_collect = t_write = 0.0
    steps = 0
    with DatasetWriter(out, file_config(config), depth=config.depth, novel=config.novel_view,
                       compression=compression) as w:
        for i in range(episodes):
            t = time.perf_counter()
            data = collect_episode(config, i)
            t_collect += time.perf_counter() - t
            t = time.perf_counter()
            w.append_episode(data.frames, data.annotations, data.scene, data.seed, data.start_state)
            t_write += time.perf_counter() - t
            steps += data.n_steps
    print(f"one process, {compression}: env+expert+cameras {steps / t_collect:7.1f} steps/s, "
          f"writer {steps / t_write:7.1f} steps/s ({steps} steps)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--workers", default="1,2", help="comma-separated worker counts")
    parser.add_argument("--scenes", default="A,B,C,D")
    parser.add_argument("--tasks-per-episode", type=int, default=4)
    parser.add_argument("--depth", action="store_true")
    parser.add_argument("--compression", choices=COMPRESSIONS, default="lzf")
    parser.add_argument("--all-compressions", action="store_true", help="split the per-step time for each compression")
    args = parser.parse_args()
    config = CollectConfig(scenes=tuple(args.scenes.split(",")), seed=0, depth=args.depth,
                           tasks_per_episode=args.tasks_per_episode)
    print(f"{os.cpu_count()} CPUs, MUJOCO_GL={os.environ['MUJOCO_GL']}, depth={args.depth}, "
          f"compression={args.compression}, {args.episodes} episodes over scenes {args.scenes}")
    with tempfile.TemporaryDirectory() as tmp:
        collect_episode(CollectConfig(scenes=config.scenes, depth=args.depth, tasks_per_episode=1,
                                      subtask_steps=5), 0)  # warm-up: envs, GL contexts, expert imports
        for compression in COMPRESSIONS if args.all_compressions else (args.compression,):
            per_step_split(config, args.episodes, compression, Path(tmp) / f"split_{compression}.h5")
        for workers in (int(w) for w in args.workers.split(",")):
            out = Path(tmp) / f"w{workers}.h5"
            t = time.perf_counter()
            s = collect(config, out, episodes=args.episodes, workers=workers, compression=args.compression,
                        progress=False)
            wall = time.perf_counter() - t
            file_bps, per_key = storage(out)
            print(f"collect, workers {workers}: {s.n_frames} steps in {wall:.1f} s = {s.n_frames / wall:.1f} steps/s "
                  f"({s.n_frames / wall / workers:.1f} per worker, process start-up included); subtask success "
                  f"{s.successes}/{s.attempts}")
            keys = ", ".join(f"{k} {v / 1e3:.1f}" for k, v in per_key.items())
            print(f"  {file_bps / 1e3:.1f} kB/step on disk ({keys} kB); "
                  f"random 64-frame window of all keys {window_read_ms(out):.1f} ms")


if __name__ == "__main__":
    main()
