"""Trained models as agents of the evaluation runner's protocol: ``reset()`` and ``act(obs) -> action``.

``load_agent(path, env)`` is what ``nvs-eval --agent <checkpoint>`` calls, through
:data:`CHECKPOINTS`, the checkpoint format this package names under the entry-point group
``nvs_desk.checkpoints``. The agent embeds
``obs["instruction"]`` through the language cache, resizes the images exactly as training
did, turns each frame into the model's features once and keeps a rolling buffer of the last
``context`` of them (T = 15 for NVSPolicy). A new instruction starts a new buffer, as
training windows never cross annotations; ``reset()`` clears everything. For a model that
reads step inputs it also tracks, per env, the action it sent last, their sum since the
instruction (the command lag), the steps since it and, where the model reads it, the scene then,
as the training samples carry them.

The w/o PD variant encodes the synthesized view: ``obs["rgb_novel"]`` when the env is wrapped
with :class:`nvs_envs.nvs.NovelViewObservation`, otherwise the agent synthesizes it itself
with such a wrapper over ``env`` (keyframes, the angle and backend settings of training, or
the backend given to ``load_agent``: ``warp`` or ``fused``).

``agent.batched(envs)`` is the same model acting for several envs with one forward pass per
step (``nvs-eval --batch``); its actions match the one-env agent's up to float rounding.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nvs_agents.models import MODELS, PolicyModel
from nvs_agents.models.state import command_lag
from nvs_agents.training.checkpoint import build_model, load_checkpoint
from nvs_agents.training.data import Stats
from nvs_agents.training.trainer import resolve_device
from nvs_envs.images import resize_images


@dataclass
class _Slot:
    """What the agent remembers of one env: its frames' features, the model's episode state, the
    instruction and its embedding, and w/o PD's own synthesis of that env's novel view."""

    env: Any
    history: deque[torch.Tensor]
    memory: dict[str, Any] = field(default_factory=dict)
    instruction: str | None = None
    lang: torch.Tensor | None = None
    nvs: Any = None
    # the step inputs' state since the instruction: the last action sent, their sum, the first pose and
    # scene, the steps
    prev: np.ndarray = field(default_factory=lambda: np.zeros(7, np.float32))
    commanded: np.ndarray = field(default_factory=lambda: np.zeros(6, np.float32))
    start_pose: np.ndarray | None = None
    start_scene: np.ndarray | None = None
    t: int = 0

    def clear(self) -> None:
        self.history.clear()
        self.memory.clear()
        self.prev, self.commanded, self.t = np.zeros(7, np.float32), np.zeros(6, np.float32), 0
        self.start_pose = self.start_scene = None

    def sent(self, action: np.ndarray) -> None:
        """Account for the action sent this step."""
        self.prev = action.astype(np.float32)
        self.commanded = self.commanded + self.prev[:6]
        self.t += 1


class BatchPolicyAgent:
    """A model, its stats and a language encoder acting for several envs at once (the evaluation's
    ``BatchAgent``): slot ``i`` is env ``i``, each step's frames of all slots go through
    :meth:`~nvs_agents.models.PolicyModel.step_features` together, and the slots whose histories
    are equally long through one :meth:`~nvs_agents.models.PolicyModel.act_batch`."""

    def __init__(self, model: PolicyModel, stats: Stats, language: Any, envs: Sequence[Any] = (None,),
                 device: str | None = None, variant: str = "", novel_backend: str | None = None) -> None:
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.stats = stats
        self.language = language
        self.variant = variant or model.name
        self.keys = model.inference_keys()
        self.step_keys = model.step_input_keys()
        self.sizes = model.image_sizes()
        self.novel_backend = novel_backend or getattr(model.config, "novel_backend", None)  # w/o PD's synthesis
        self.slots = [_Slot(env, deque(maxlen=model.context)) for env in envs]

    def seed(self, slot: int, seed: int) -> None:
        """Re-seed ``slot``'s own random stream (the runner calls this per chain); only w/o PD draws."""
        s = self.slots[slot]
        if "rgb_novel" in self.keys and s.env is not None:
            from nvs_envs.nvs import NovelViewObservation

            s.nvs = NovelViewObservation(s.env, backend=self.novel_backend, angle=self.model.config.novel_angle,
                                         seed=seed)

    def reset(self, slot: int) -> None:
        """Forget ``slot``'s buffer, the model's episode state and the instruction."""
        s = self.slots[slot]
        s.clear()
        s.instruction = None
        if s.nvs is not None and s.nvs.keyframes is not None:
            s.nvs.keyframes.reset()

    def _frame(self, s: _Slot, obs: Mapping[str, Any]) -> dict[str, np.ndarray]:
        if "rgb_novel" in self.keys and "rgb_novel" not in obs:
            if s.nvs is None:
                raise ValueError(f"{self.variant} needs obs['rgb_novel']: wrap the env with "
                                 "nvs_envs.nvs.NovelViewObservation or pass env to load_agent")
            obs = s.nvs.observation(dict(obs))
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise ValueError(f"observation lacks {missing} (has {sorted(obs)})"
                             + ("; use obs_mode 'rgb' or 'rgbd'" if set(missing) & set(self.sizes) else ""))

        def array(key: str) -> np.ndarray:  # images resized as in training, state vectors as float32
            value = np.asarray(obs[key])
            return resize_images(value, self.sizes[key]) if key in self.sizes else value.astype(np.float32)

        frame = {k: array(k) for k in self.keys}
        if self.step_keys:
            if "robot_obs" not in obs:
                raise ValueError(f"{self.variant} reads the robot's state: the observation lacks 'robot_obs' "
                                 f"(has {sorted(obs)})")
            robot_obs = np.asarray(obs["robot_obs"], np.float32)
            start = robot_obs[:6] if s.start_pose is None else s.start_pose
            inputs = {"robot_obs": robot_obs, "prev_action": s.prev, "t": np.int64(s.t),
                      "lag": command_lag(s.commanded, robot_obs[:6], start)}
            if "start_scene" in self.step_keys:  # scene_obs is then an inference key, checked above
                if s.start_scene is None:
                    s.start_scene = frame["scene_obs"]
                inputs["start_scene"] = s.start_scene
            frame.update({k: inputs[k] for k in self.step_keys})
            s.start_pose = start
        return frame

    def _instruct(self, s: _Slot, obs: Mapping[str, Any]) -> None:
        """A new instruction starts a new buffer (training windows never cross annotations)."""
        if "instruction" not in obs:
            raise ValueError(f"observation lacks 'instruction' (has {sorted(obs)})")
        text = str(obs["instruction"])
        if text != s.instruction:
            s.clear()
            s.instruction = text
            s.lang = torch.from_numpy(np.asarray(self.language(text), np.float32)).to(self.device)

    def act_batch(self, slots: Sequence[int], obs: Sequence[Mapping[str, Any]]) -> list[np.ndarray | Exception]:
        """One (7,) float32 relative action in [-1, 1] per slot's observation, or the exception that
        slot's observation raised (the runner fails that slot's chain alone)."""
        results: list[Any] = [None] * len(slots)
        ready: list[tuple[int, _Slot, dict[str, np.ndarray]]] = []
        for row, (i, o) in enumerate(zip(slots, obs)):
            s = self.slots[i]
            try:
                self._instruct(s, o)
                ready.append((row, s, self._frame(s, o)))
            except Exception as exc:  # noqa: BLE001 - a bad observation fails its own slot
                results[row] = exc
        if ready:
            actions = self._forward([s for _, s, _ in ready], [f for _, _, f in ready])
            for (row, _, _), action in zip(ready, actions):
                results[row] = action
        return results

    def _forward(self, chosen: list[_Slot], frames: list[dict[str, np.ndarray]]) -> np.ndarray:
        """The actions of the slots ``chosen`` for their ``frames``: one feature pass for all, one
        policy pass per history length."""
        out = np.empty((len(chosen), 7), np.float32)
        with torch.no_grad():
            batch = {k: torch.from_numpy(np.stack([f[k] for f in frames])).to(self.device) for k in frames[0]}
            for s, feature in zip(chosen, self.model.step_features(batch)):
                s.history.append(feature)
            by_length: dict[int, list[int]] = {}
            for row, s in enumerate(chosen):
                by_length.setdefault(len(s.history), []).append(row)
            for rows in by_length.values():
                history = torch.stack([torch.stack(list(chosen[r].history)) for r in rows])
                lang = torch.stack([chosen[r].lang for r in rows])  # type: ignore[misc]
                actions = self.model.act_batch(history, lang, [chosen[r].memory for r in rows])
                out[rows] = actions.cpu().numpy().astype(np.float32)
        out = np.clip(out, -1.0, 1.0)
        for s, action in zip(chosen, out):
            s.sent(action)
        return out


class PolicyAgent:
    """One env's agent (``reset()`` / ``act(obs)``): a :class:`BatchPolicyAgent` of one slot, which
    :meth:`batched` widens to several envs sharing the model."""

    def __init__(self, model: PolicyModel, stats: Stats, language: Any, env: Any = None,
                 device: str | None = None, seed: int = 0, variant: str = "",
                 novel_backend: str | None = None) -> None:
        self._batch = BatchPolicyAgent(model, stats, language, [env], device, variant, novel_backend)
        self.model, self.stats, self.language = self._batch.model, stats, language
        self.variant, self.novel_backend = self._batch.variant, self._batch.novel_backend
        self.seed(seed)

    @property
    def history(self) -> tuple[torch.Tensor, ...]:
        """The features of the frames the next action reads (at most the model's context)."""
        return tuple(self._batch.slots[0].history)

    @property
    def memory(self) -> dict[str, Any]:
        """The model's episode state (e.g. HULC's plan and its step count)."""
        return self._batch.slots[0].memory

    @property
    def novel_view(self) -> Any:
        """The agent's own novel-view wrapper over its env (w/o PD without ``obs['rgb_novel']``), or None."""
        return self._batch.slots[0].nvs

    def seed(self, seed: int) -> None:
        """Re-seed the agent's own random stream (the runner calls this per chain); only w/o PD draws."""
        self._batch.seed(0, seed)

    def reset(self) -> None:
        """Forget the buffer, the model's episode state and the instruction."""
        self._batch.reset(0)

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        """The (7,) float32 relative action in [-1, 1] for one observation."""
        action = self._batch.act_batch([0], [obs])[0]
        if isinstance(action, Exception):
            raise action
        return action

    def batched(self, envs: Sequence[Any]) -> BatchPolicyAgent:
        """An agent of the same model for ``envs``, one slot each, acting with one forward pass per step."""
        b = self._batch
        return BatchPolicyAgent(b.model, b.stats, b.language, envs, str(b.device), b.variant, b.novel_backend)


def load_agent(path: str | Path, env: Any = None, *, language: Any = None, device: str | None = None,
               seed: int = 0, novel_backend: str | None = None) -> PolicyAgent:
    """The agent of a checkpoint written by ``nvs-train`` (CheckpointError for another file or version).

    ``novel_backend`` replaces the checkpoint's synthesis backend of w/o PD (``warp``, ``fused``).
    """
    payload = load_checkpoint(path)
    if language is None:
        from nvs_agents.language import shared_encoder

        language = shared_encoder()
    return PolicyAgent(build_model(payload), Stats.from_dict(payload["stats"]), language, env, device, seed,
                       payload.get("variant", ""), novel_backend)


def checkpoint_obs_mode(path: str | Path) -> str:
    """The observation mode the agent of a checkpoint reads: ``state`` for a model of state, else ``rgb``."""
    return "state" if MODELS[load_checkpoint(path)["model"]].uses_state else "rgb"


@dataclass(frozen=True)
class CheckpointFormat:
    """What the evaluation needs of a checkpoint format: an agent, and the observations it reads."""

    load: Callable[[str, Any], PolicyAgent]
    obs_mode: Callable[[str], str]


CHECKPOINTS = CheckpointFormat(load=load_agent, obs_mode=checkpoint_obs_mode)
