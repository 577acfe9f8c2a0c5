"""Training samples of the state policy: one annotated step, its inputs and its next ``chunk`` labels.

Every frame inside a language annotation is a sample: its robot_obs and scene_obs, the
scene_obs at the annotation's first step, the action executed at the step before (zeros at
the annotation's first step, as the agent starts each instruction), the command lag since the
annotation began and the steps since then, with the next ``chunk`` action labels of the same
annotation (masked past its end). The label is the expert's clean action where the dataset
has it (``clean_actions``: DART, the noise executed but not imitated), else the executed one.
Each sample's instruction is drawn afresh from all of its task's training paraphrases, or is
the annotation's own phrasing. With ``drop_idle`` the expert's idle steps (:func:`idle_steps`)
are not samples; they stay in other samples' labels.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from nvs_agents.models.state import command_lag
from nvs_agents.training.data import Store, _text, idle_steps, read_actions, select_annotations
from nvs_envs.tasks.language import train_phrasings


class StateDataset:
    """Annotated steps of a dataset, in memory (see the module docstring)."""

    def __init__(self, store: Store, lang_embed: Callable[[Sequence[str]], np.ndarray], chunk: int,
                 label: str = "clean", resample_phrasing: bool = True, scenes: Sequence[str] | None = None,
                 drop_idle: bool = False, idle_action: float = 0.0) -> None:
        missing = [k for k in ("robot_obs", "scene_obs", "rel_actions") if k not in store.keys]
        if missing:
            raise ValueError(f"the dataset has no {missing}; it has {list(store.keys)}")
        executed, labels, clean = read_actions(store, label, drop_idle)
        n = int(store.n_frames)
        anns, self.scenes = select_annotations(store, scenes)
        self.chunk = chunk
        robot_obs = store.read("robot_obs", 0, n).astype(np.float32)
        scene_obs = store.read("scene_obs", 0, n).astype(np.float32)
        frames = np.concatenate([np.arange(int(a.start), int(a.stop)) for a in anns])
        starts = np.concatenate([np.full(int(a.stop) - int(a.start), int(a.start)) for a in anns])
        stops = np.concatenate([np.full(int(a.stop) - int(a.start), int(a.stop)) for a in anns])
        self.robot_obs, self.scene_obs, self.start_scene = robot_obs[frames], scene_obs[frames], scene_obs[starts]
        self.t = (frames - starts).astype(np.int64)
        self.prev_action = np.where((self.t > 0)[:, None], executed[np.maximum(frames - 1, 0)], 0.0).astype(np.float32)
        self.lag = np.concatenate([_lags(executed[int(a.start):int(a.stop)], robot_obs[int(a.start):int(a.stop)])
                                   for a in anns])
        steps = frames[:, None] + np.arange(chunk)[None]
        self.mask = steps < stops[:, None]
        self.targets = labels[np.minimum(steps, stops[:, None] - 1)]
        self.actions, self.index = executed[frames], frames
        tasks = sorted({_text(a.task) for a in anns})
        self.task_ids = np.concatenate([np.full(int(a.stop) - int(a.start), tasks.index(_text(a.task))) for a in anns])
        if resample_phrasing:
            texts = [train_phrasings(t) for t in tasks]
        else:  # each annotation's own phrasing, as its only one
            texts = [[] for _ in tasks]
            for a in anns:
                own = texts[tasks.index(_text(a.task))]
                if _text(a.phrasing) not in own:
                    own.append(_text(a.phrasing))
            self.ann_text = np.concatenate([np.full(int(a.stop) - int(a.start),
                                                    texts[tasks.index(_text(a.task))].index(_text(a.phrasing)))
                                            for a in anns])
        unique = sorted({p for ps in texts for p in ps})
        table = np.asarray(lang_embed(unique), np.float32)
        self._phrasings = [table[[unique.index(p) for p in ps]] for ps in texts]
        self.resample_phrasing = resample_phrasing
        self.bounds = np.array([[int(a.start), int(a.stop)] for a in anns])  # for the run's metadata
        self.n_idle = 0
        if clean is not None:
            keep = ~idle_steps(clean[frames], self.robot_obs, idle_action)
            self.n_idle = int((~keep).sum())
            for name in ("robot_obs", "scene_obs", "start_scene", "t", "prev_action", "lag", "mask", "targets",
                         "actions", "index", "task_ids", *(() if resample_phrasing else ("ann_text",))):
                setattr(self, name, getattr(self, name)[keep])

    @property
    def n_frames(self) -> int:
        return len(self.t)

    def all_inputs(self) -> dict[str, np.ndarray]:
        """Every sample's raw inputs (to fit the model's normalisation)."""
        return {"robot_obs": self.robot_obs, "scene_obs": self.scene_obs, "start_scene": self.start_scene,
                "prev_action": self.prev_action, "lag": self.lag, "t": self.t}

    def sample(self, rng: np.random.Generator, batch_size: int) -> dict[str, Any]:
        """A batch: raw inputs, ``lang`` (B, 384), ``actions`` (B, chunk, 7) labels and their ``mask``."""
        which = rng.integers(self.n_frames, size=batch_size)
        if self.resample_phrasing:
            choice = [int(rng.integers(len(self._phrasings[t]))) for t in self.task_ids[which]]
        else:
            choice = self.ann_text[which]
        lang = np.stack([self._phrasings[t][c] for t, c in zip(self.task_ids[which], choice)])
        return {"robot_obs": self.robot_obs[which], "scene_obs": self.scene_obs[which],
                "start_scene": self.start_scene[which],
                "prev_action": self.prev_action[which], "lag": self.lag[which], "t": self.t[which], "lang": lang,
                "actions": self.targets[which], "mask": self.mask[which]}


def _lags(executed: np.ndarray, robot_obs: np.ndarray) -> np.ndarray:
    """The command lag (:func:`~nvs_agents.models.state.command_lag`) at each step of one annotation."""
    commanded = np.concatenate([np.zeros((1, 6), np.float32), np.cumsum(executed[:-1, :6], axis=0)])
    return command_lag(commanded, robot_obs[:, :6], robot_obs[0, :6])
