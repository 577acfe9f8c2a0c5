"""Language-annotated training windows over the dataset store (``nvs_envs.data``).

:class:`WindowDataset` reads once, in chunks and with a progress bar, the per-frame arrays a
model needs (images resized to the model's sizes by :func:`nvs_envs.images.resize_images`, as
the agent and the store do), the relative actions and robot states, and then serves random
windows from memory: a window of ``L`` consecutive frames inside one language annotation (a
shorter annotation is padded with its last frame and masked). Only the frames that some
annotation covers are loaded (windows never leave an annotation), optionally only those of
episodes in given scenes (CALVIN's D->D or ABC->D splits); ``index`` maps them back to
dataset frames. Models on cached VAE posteriors load their images later, encoded a chunk at a
time (:meth:`WindowDataset.load_frames`), so the images never sit in memory whole. Per frame
it also derives SPIL's meta-skill label (from the episode's actions) and whether
``rgb_novel`` is a real synthesis (a keyframe: not all zeros). Normalisation statistics of
actions and robot states are computed once and travel in the checkpoint.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from tqdm.auto import tqdm

from nvs_agents.models.base import LABELS
from nvs_agents.models.skills import SkillLabelConfig, label_episode
from nvs_agents.models.state import command_lag
from nvs_envs.images import resize_images
from nvs_envs.state import GRIPPER_ACTION
from nvs_envs.tasks.language import train_phrasings

IMAGE_KEYS = ("rgb_static", "rgb_gripper", "rgb_novel")


class Store(Protocol):
    """What this module reads of ``nvs_envs.data``'s dataset (see :mod:`nvs_envs.data.store`)."""

    n_frames: int
    keys: tuple[str, ...]
    episodes: list[Any]  # .start, .stop, .scene
    annotations: list[Any]  # .start, .stop, .task, .phrasing, .episode

    def read(self, key: str, start: int, stop: int) -> np.ndarray: ...


def open_store(path: str | Path | Sequence[str | Path]) -> Store:
    """The dataset at ``path`` (or the datasets at several paths, read as one) opened read-only
    with the store's ``open_datasets`` (DatasetError if unreadable)."""
    try:
        from nvs_envs.data.store import open_datasets
    except ImportError as exc:
        raise RuntimeError(f"the dataset store nvs_envs.data.store is not available: {exc}") from exc
    return open_datasets([path] if isinstance(path, (str, Path)) else list(path))


def read_actions(store: Store, label: str, drop_idle: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """All of ``store``'s executed actions, the labels a model imitates (``label``, one of
    :data:`LABELS`) and, where ``drop_idle`` needs them to find the expert's idle steps, its clean
    actions (else None), each (n_frames, 7) float32; ValueError where the dataset lacks them."""
    if label not in LABELS:
        raise ValueError(f"unknown label {label!r}; valid: {', '.join(LABELS)}")
    has_clean = "clean_actions" in store.keys
    if label == "clean" and not has_clean:
        raise ValueError("the dataset has no clean_actions (collected before they were recorded, or with "
                         "--no-clean-actions): train with label 'executed' (--set label=executed) or collect "
                         "again")
    if drop_idle and not has_clean:
        raise ValueError("drop_idle finds the expert's idle steps in its clean_actions, which the dataset does not "
                         "have: collect again with them, or train with --set drop_idle=false")
    n = int(store.n_frames)
    executed = store.read("rel_actions", 0, n).astype(np.float32)
    clean = store.read("clean_actions", 0, n).astype(np.float32) if label == "clean" or drop_idle else None
    return executed, (clean if label == "clean" else executed), (clean if drop_idle else None)


def idle_steps(clean: np.ndarray, robot_obs: np.ndarray, idle_action: float = 0.0) -> np.ndarray:
    """Which steps the expert idles: no dimension of its clean arm action exceeds ``idle_action``
    (0: it holds its target; about 0.15: also its small corrections while the hand settles at a
    move's end) and its gripper command is the one in effect (robot_obs' last
    gripper action). The state does not show when such a wait ends, so a policy cloning those
    steps learns a chance of moving on that its most likely action never takes: it stays.
    OpenVLA likewise filters no-op actions out of its LIBERO fine-tuning data."""
    still = np.abs(clean[:, :6]).max(-1) <= idle_action
    return still & (np.sign(clean[:, 6]) == np.sign(robot_obs[:, GRIPPER_ACTION]))


@dataclass(frozen=True)
class Stats:
    """Normalisation statistics of the relative actions and the robot state."""

    action_mean: np.ndarray
    action_std: np.ndarray
    action_min: np.ndarray
    action_max: np.ndarray
    robot_obs_mean: np.ndarray
    robot_obs_std: np.ndarray

    @classmethod
    def compute(cls, actions: np.ndarray, robot_obs: np.ndarray) -> Stats:
        """Statistics over all frames (std floored at 1e-6)."""
        return cls(actions.mean(0), np.maximum(actions.std(0), 1e-6), actions.min(0), actions.max(0),
                   robot_obs.mean(0), np.maximum(robot_obs.std(0), 1e-6))

    def to_dict(self) -> dict[str, list[float]]:
        return {k: [float(x) for x in getattr(self, k)] for k in self.__dataclass_fields__}

    @classmethod
    def from_dict(cls, data: dict[str, Sequence[float]]) -> Stats:
        return cls(**{k: np.asarray(data[k], np.float32) for k in cls.__dataclass_fields__})


class WindowDataset:
    """Random language-annotated windows, from memory (see the module docstring).

    Args:
        store: an open dataset (``open_store``).
        frame_keys: image keys to load (subset of rgb_static, rgb_gripper, rgb_novel).
        sizes: square side per image key.
        window: frames per window.
        lang_embed: embeds phrasings -> (n, 384), e.g. ``LanguageEncoder.encode``.
        stats: reuse these statistics (a resumed run) instead of computing them.
        scenes: train only on the annotations of episodes in these scenes (default: all).
        defer_images: load no images now; :meth:`load_frames` reads them later (e.g. encoded).
        label: the ``actions`` imitated: ``clean`` (the expert's, without its DART noise) or
            ``executed`` (the ones sent, which the step inputs always are).
        resample_phrasing: draw each window's instruction from all of its task's training
            paraphrases instead of the annotation's own.
        action_chunk: with n > 1, batches also hold each frame's labels of its next n steps
            (``action_chunks`` (B, L, n, 7), ``chunk_mask`` (B, L, n): within the annotation).
        drop_idle: batches' ``label_mask`` (B, L), where a frame's action label counts, also leaves
            out the frames where the expert idles (:func:`idle_steps` at ``idle_action``); they
            stay inputs and stay in the chunks of the frames before them.
    """

    def __init__(self, store: Store, frame_keys: Sequence[str], sizes: dict[str, int], window: int,
                 lang_embed: Any, stats: Stats | None = None, skills: SkillLabelConfig = SkillLabelConfig(),
                 chunk: int = 512, progress: bool = True, scenes: Sequence[str] | None = None,
                 defer_images: bool = False, label: str = "executed", resample_phrasing: bool = False,
                 action_chunk: int = 1, drop_idle: bool = False, idle_action: float = 0.0) -> None:
        unknown = [k for k in frame_keys if k not in IMAGE_KEYS]
        if unknown:
            raise ValueError(f"unknown image keys {unknown}; valid: {', '.join(IMAGE_KEYS)}")
        missing = [k for k in (*frame_keys, "rel_actions", "robot_obs") if k not in store.keys]
        if missing:
            hint = " (collect with the novel-view wrapper on, or train nvspolicy_no_ns)" if "rgb_novel" in missing \
                else ""
            raise ValueError(f"the dataset has no {missing}{hint}; it has {list(store.keys)}")
        if window < 1 or action_chunk < 1:
            raise ValueError(f"window and action_chunk must be >= 1, got {window} and {action_chunk}")
        stored = getattr(store, "image_size", None)
        small = {k: sizes[k] for k in frame_keys if stored is not None and sizes[k] > stored}
        if small:
            raise ValueError(f"the dataset stores its images at {stored} x {stored}, smaller than the model's inputs "
                             f"{small}: render it again at that size (nvs-collect render --image-size)")
        executed, actions, clean = read_actions(store, label, drop_idle)
        self.window, self.action_chunk = window, action_chunk
        n = int(store.n_frames)
        robot_obs = store.read("robot_obs", 0, n).astype(np.float32)
        skill = np.zeros(n, np.int64)
        scene_of = np.empty(n, dtype=object)
        for ep in store.episodes:  # labels need whole episodes, so they come before any selection
            sl = slice(int(ep.start), int(ep.stop))
            skill[sl] = label_episode(actions[sl], robot_obs[sl, 3:6], skills)
            scene_of[sl] = _text(ep.scene)
        anns, self.scenes = select_annotations(store, scenes)
        runs = _merge_ranges([(int(a.start), int(a.stop)) for a in anns])
        self.index = np.concatenate([np.arange(a, b) for a, b in runs])
        self.actions, self.robot_obs = actions[self.index], robot_obs[self.index]  # labels, states
        self.executed = executed[self.index]  # what was sent: the previous action and the command lag
        self.idle = np.zeros(len(self.index), bool)
        if clean is not None:
            self.idle = idle_steps(clean[self.index], self.robot_obs, idle_action)
        self._sent = np.concatenate([np.zeros((1, 6)), np.cumsum(self.executed[:, :6], axis=0, dtype=np.float64)])
        self.skill, self.episode_scene = skill[self.index], scene_of[self.index]
        self.stats = stats if stats is not None else Stats.compute(self.actions, self.robot_obs)
        self.frames: dict[str, np.ndarray] = {}
        self.keyframe = np.zeros(len(self.index), bool)
        self._store, self._sizes, self._progress, self._chunk = store, dict(sizes), progress, chunk
        if not defer_images:
            for key in frame_keys:
                self.load_frames(key)
        local = np.searchsorted(self.index, [int(a.start) for a in anns])
        self.bounds = np.stack([local, local + [int(a.stop) - int(a.start) for a in anns]], 1).astype(np.int64)
        tasks = sorted({_text(a.task) for a in anns})
        self.task_of = np.array([tasks.index(_text(a.task)) for a in anns], np.int64)
        texts = [train_phrasings(t) if resample_phrasing else [] for t in tasks]
        own = [_text(a.phrasing) for a in anns]
        unique = sorted(set(own) | {p for ps in texts for p in ps})
        table = np.asarray(lang_embed(unique), np.float32)
        index = {p: i for i, p in enumerate(unique)}
        self.lang = table[[index[p] for p in own]]  # each annotation's own phrasing
        self._paraphrases = [table[[index[p] for p in ps]] for ps in texts] if resample_phrasing else None

    @property
    def n_frames(self) -> int:
        return len(self.actions)

    def load_frames(self, key: str, transform: Callable[[np.ndarray], np.ndarray] | None = None,
                    name: str | None = None) -> None:
        """Read image ``key`` of every frame from the store, a chunk at a time, resized to the model's
        size, and keep it as ``name`` (default ``key``); ``transform`` maps each chunk first (e.g.
        to VAE posteriors), so that only its output is ever held for the whole data set."""
        values, keyframe = self.read_frames(key, transform)
        self.frames[name or key] = values
        if key == "rgb_novel":
            self.keyframe = keyframe

    def read_frames(self, key: str, transform: Callable[[np.ndarray], np.ndarray] | None = None,
                    rows: slice = slice(None)) -> tuple[np.ndarray, np.ndarray]:
        """Image ``key`` of the loaded frames ``rows`` (as :meth:`load_frames` reads them, without
        keeping them) and whether each is not all zeros (for ``rgb_novel``: a real synthesis)."""
        frames = self.index[rows]
        cut = np.flatnonzero(np.diff(frames) != 1) + 1  # contiguous runs of dataset frames, in chunks
        pieces = [(int(run[i]), int(run[min(i + self._chunk, len(run)) - 1]) + 1)
                  for run in np.split(frames, cut) if len(run) for i in range(0, len(run), self._chunk)]
        if not pieces:
            raise ValueError("no frames to load")
        size, out, at = self._sizes[key], None, 0
        keyframe = np.zeros(len(frames), bool)
        for a, b in tqdm(pieces, desc=f"load {key}", disable=not self._progress, leave=False):
            images = resize_images(self._store.read(key, a, b), size)
            keyframe[at:at + b - a] = images.reshape(b - a, -1).max(1) > 0
            values = images if transform is None else np.asarray(transform(images))
            if out is None:
                out = np.empty((len(frames), *values.shape[1:]), values.dtype)
            out[at:at + b - a] = values
            at += b - a
        assert out is not None
        return out, keyframe

    def put_frames(self, name: str, values: np.ndarray, keyframe: np.ndarray | None = None) -> None:
        """Keep ``values`` (one row per frame, e.g. posteriors :meth:`load_frames` made earlier) as
        ``name``; ``keyframe`` is the per-frame flag that loading ``rgb_novel`` sets."""
        if len(values) != self.n_frames or (keyframe is not None and keyframe.shape != (self.n_frames,)):
            raise ValueError(f"{name}: {len(values)} rows for {self.n_frames} frames")
        self.frames[name] = values
        if keyframe is not None:
            self.keyframe = keyframe.astype(bool)

    def nbytes(self) -> int:
        """Memory held by the loaded frame arrays."""
        return int(sum(a.nbytes for a in self.frames.values()))

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, np.ndarray]:
        """A batch of windows as NumPy arrays (see nvs_agents.models.base for the keys)."""
        which = rng.integers(len(self.bounds), size=batch_size)
        start, stop = self.bounds[which, 0], self.bounds[which, 1]
        offset = np.floor(rng.random(batch_size) * np.maximum(stop - start - self.window + 1, 1)).astype(np.int64)
        steps = start[:, None] + offset[:, None] + np.arange(self.window)[None]
        mask = steps < stop[:, None]
        idx = np.minimum(steps, stop[:, None] - 1)
        batch = {k: v[idx] for k, v in self.frames.items()}
        if self._paraphrases is None:
            lang = self.lang[which]
        else:  # each window's instruction drawn from all of its task's training paraphrases
            lang = np.stack([self._paraphrases[t][int(rng.integers(len(self._paraphrases[t])))]
                             for t in self.task_of[which]])
        batch.update(actions=self.actions[idx], skill=self.skill[idx], keyframe=self.keyframe[idx], mask=mask,
                     label_mask=mask & ~self.idle[idx], lang=lang, **self.step_inputs(idx, start))
        if self.action_chunk > 1:
            ahead = steps[..., None] + np.arange(self.action_chunk)
            batch["action_chunks"] = self.actions[np.minimum(ahead, stop[:, None, None] - 1)]
            batch["chunk_mask"] = ahead < stop[:, None, None]
        return batch

    def step_inputs(self, idx: np.ndarray, start: np.ndarray) -> dict[str, np.ndarray]:
        """What the agent knows at frames ``idx`` (B, L) of annotations starting at ``start`` (B,):
        ``robot_obs``, the action sent at the step before (``prev_action``, zeros at the first), the
        ``lag`` of the hand behind the actions sent since the start and the steps ``t`` since it."""
        return self._inputs(idx, np.broadcast_to(start[:, None], idx.shape))

    def all_step_inputs(self) -> dict[str, np.ndarray]:
        """:meth:`step_inputs` of every frame of every annotation (to fit a model's normalisation)."""
        idx = np.concatenate([np.arange(a, b) for a, b in self.bounds])
        return self._inputs(idx, np.concatenate([np.full(b - a, a) for a, b in self.bounds]))

    def _inputs(self, idx: np.ndarray, first: np.ndarray) -> dict[str, np.ndarray]:
        t = idx - first
        prev = np.where((t > 0)[..., None], self.executed[np.maximum(idx - 1, 0)], 0.0).astype(np.float32)
        commanded = (self._sent[idx] - self._sent[first]).astype(np.float32)
        lag = command_lag(commanded, self.robot_obs[idx, :6], self.robot_obs[first, :6])
        return {"robot_obs": self.robot_obs[idx], "prev_action": prev, "lag": lag, "t": t.astype(np.int64)}


def select_annotations(store: Store, scenes: Sequence[str] | None = None) -> tuple[list[Any], tuple[str, ...]]:
    """The non-empty annotations of episodes in ``scenes`` (all by default) and the scenes they
    come from; ValueError for a scene the dataset lacks or no annotation left."""
    starts = np.array([int(ep.start) for ep in store.episodes])
    ep_scenes = [_text(ep.scene) for ep in store.episodes]

    def scene_of(a: Any) -> str:
        return ep_scenes[int(np.searchsorted(starts, int(a.start), side="right")) - 1]

    anns = [a for a in store.annotations if int(a.stop) > int(a.start)]
    if scenes is not None:
        unknown = sorted(set(scenes) - set(ep_scenes))
        if unknown:
            raise ValueError(f"scenes {unknown} are not in the dataset; it has {sorted(set(ep_scenes))}")
        anns = [a for a in anns if scene_of(a) in set(scenes)]
    if not anns:
        raise ValueError("the dataset has no language annotations to train on")
    return anns, tuple(sorted({scene_of(a) for a in anns}))


def _text(value: Any) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _merge_ranges(ranges: list[tuple[int, int]]) -> list[tuple[int, int]]:
    """Sorted, disjoint [start, stop) runs covering the union of ``ranges``."""
    out: list[list[int]] = []
    for a, b in sorted(ranges):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def to_torch(batch: dict[str, np.ndarray], device: torch.device | str) -> dict[str, torch.Tensor]:
    """NumPy batch -> tensors on ``device`` (uint8 images stay uint8 until the model)."""
    return {k: torch.from_numpy(np.ascontiguousarray(v)).to(device) for k, v in batch.items()}
