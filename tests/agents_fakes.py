"""Test helpers for nvs_agents: a tiny real-env dataset in the store's HDF5 layout, a fake sentence encoder.

The dataset is recorded from the desk env (wrapped with the novel-view wrapper, warp backend)
driven by a fixed smooth action pattern, so images, states and view pairs are real. It is
written by the dataset store (nvs_envs.data) when it is importable, else with h5py in its
layout and read back by :class:`H5Store`, a minimal reader with the store's API.
"""

from __future__ import annotations

import hashlib
import json
from collections import namedtuple
from pathlib import Path

import h5py
import numpy as np

Episode = namedtuple("Episode", "index start stop scene seed")
Annotation = namedtuple("Annotation", "start stop task phrasing episode")
FRAME_KEYS = ("rgb_static", "rgb_gripper", "rgb_novel", "novel_theta", "robot_obs", "scene_obs", "actions",
              "rel_actions", "clean_actions")


class FakeLanguage:
    """Deterministic 384-d unit vectors from a hash of the text: stands in for MiniLM in fast tests."""

    def encode(self, texts):
        out = []
        for t in texts:
            seed = int.from_bytes(hashlib.sha1(t.encode()).digest()[:8], "little")
            v = np.random.default_rng(seed).normal(size=384).astype(np.float32)
            out.append(v / np.linalg.norm(v))
        return np.stack(out) if out else np.zeros((0, 384), np.float32)

    def __call__(self, text):
        return self.encode([text])[0]


def scripted_actions(n: int, phase: float) -> np.ndarray:
    """A smooth pattern that moves, rotates and toggles the gripper: every meta-skill occurs."""
    t = np.arange(n)
    a = np.zeros((n, 7), np.float32)
    a[:, 0] = 0.6 * np.sin(0.15 * t + phase)
    a[:, 2] = 0.4 * np.cos(0.1 * t + phase)
    rot = (t // 8) % 3 == 1
    a[rot, 0] = 0.0
    a[rot, 2] = 0.0
    a[rot, 5] = 0.8
    a[:, 6] = np.where((t // 12) % 2 == 0, 1.0, -1.0)
    return a


def record_episodes(n_episodes: int = 2, length: int = 30, scene: str = "D", seed: int = 0):
    """(frames, annotations, episodes) recorded from the env: dict of (N, ...) arrays and lists."""
    import gymnasium as gym

    import nvs_envs  # noqa: F401 - registers the ids
    from nvs_envs.nvs import NovelViewObservation
    from nvs_envs.tasks import train_phrasings

    env = NovelViewObservation(gym.make("nvs_envs/Desk-v0", scene=scene).unwrapped, backend="warp", seed=seed)
    frames = {k: [] for k in FRAME_KEYS}
    anns, eps, start = [], [], 0
    for e in range(n_episodes):
        obs, info = env.reset(seed=seed + e)
        acts = scripted_actions(length, phase=float(e))
        for a in acts:
            for k in ("rgb_static", "rgb_gripper", "rgb_novel", "robot_obs", "scene_obs"):
                frames[k].append(obs[k])
            frames["novel_theta"].append(np.float32(info["novel_theta"]))
            frames["rel_actions"].append(a)
            frames["clean_actions"].append(np.concatenate([0.9 * a[:6], a[6:]]).astype(np.float32))  # DART's label
            obs, _, _, _, info = env.step(a)
            frames["actions"].append(np.concatenate([obs["robot_obs"][:6], a[6:]]).astype(np.float32))
        task = info["task"]
        anns.append(Annotation(start, start + length, task, train_phrasings(task)[0], e))
        eps.append(Episode(e, start, start + length, scene, seed + e))
        start += length
    env.close()
    return {k: np.stack(v) for k, v in frames.items()}, anns, eps


def write_h5(path: Path, frames, anns, eps) -> Path:
    """The store's layout, written directly with h5py."""
    with h5py.File(path, "w") as f:
        n = len(frames["rel_actions"])
        f.attrs.update(format="nvs-desk-play", version=1, fps=30, n_frames=n, n_episodes=len(eps),
                       n_annotations=len(anns), depth=False, novel=True,
                       config=json.dumps({"novel_angle": "adaptive"}))
        for k, v in frames.items():
            f.create_dataset(k, data=v, chunks=(min(32, n), *v.shape[1:]), compression="lzf")
        g = f.create_group("episodes")
        g["start"] = np.array([e.start for e in eps], np.int64)
        g["stop"] = np.array([e.stop for e in eps], np.int64)
        g["scene"] = np.array([e.scene.encode() for e in eps])
        g["seed"] = np.array([e.seed for e in eps], np.int64)
        g = f.create_group("lang")
        g["start"] = np.array([a.start for a in anns], np.int64)
        g["stop"] = np.array([a.stop for a in anns], np.int64)
        g["task"] = np.array([a.task.encode() for a in anns])
        g["phrasing"] = np.array([a.phrasing.encode() for a in anns])
        g["episode"] = np.array([a.episode for a in anns], np.int64)
    return path


class H5Store:
    """A minimal reader of the store layout (the real one is nvs_envs.data.open_dataset)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self._f = h5py.File(path, "r")
        self.n_frames = int(self._f.attrs["n_frames"])
        self.config = json.loads(self._f.attrs["config"])
        self.keys = tuple(k for k in FRAME_KEYS if k in self._f)
        e, a = self._f["episodes"], self._f["lang"]
        self.episodes = [Episode(i, int(s), int(t), sc.decode(), int(sd)) for i, (s, t, sc, sd) in
                         enumerate(zip(e["start"][:], e["stop"][:], e["scene"][:], e["seed"][:]))]
        self.annotations = [Annotation(int(s), int(t), tk.decode(), ph.decode(), int(ep)) for s, t, tk, ph, ep in
                            zip(a["start"][:], a["stop"][:], a["task"][:], a["phrasing"][:], a["episode"][:])]

    def read(self, key: str, start: int, stop: int) -> np.ndarray:
        return self._f[key][start:stop]

    def close(self) -> None:
        self._f.close()


def make_store(path: Path, n_episodes: int = 2, length: int = 30, seed: int = 0, clean: bool = True):
    """Record, write and open a tiny dataset: (store, path); ``clean``: with DART's clean actions.

    With the real store (nvs_envs.data.store) its DatasetWriter writes the file and
    open_dataset reads it; without it, h5py writes the same layout and H5Store reads it.
    """
    frames, anns, eps = record_episodes(n_episodes, length, seed=seed)
    if not clean:
        del frames["clean_actions"]
    try:
        from nvs_envs.data import DatasetWriter, open_dataset
    except ImportError:
        write_h5(path, frames, anns, eps)
        return H5Store(path), path
    with DatasetWriter(path, config={"novel_angle": "adaptive"}, depth=False, novel=True, clean=clean) as writer:
        for e in eps:
            local = [a._replace(start=a.start - e.start, stop=a.stop - e.start) for a in anns if a.episode == e.index]
            writer.append_episode({k: v[e.start:e.stop] for k, v in frames.items()}, local, e.scene, e.seed)
    return open_dataset(path), path
