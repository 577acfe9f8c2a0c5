"""Trained models as agents of the evaluation runner's protocol: ``reset()`` and ``act(obs) -> action``.

``load_agent(path, env)`` is what ``nvs-eval --agent <checkpoint>`` calls, through
:data:`CHECKPOINTS`, the checkpoint format this package names under the entry-point group
``nvs_desk.checkpoints``. The agent embeds
``obs["instruction"]`` through the language cache, resizes the images exactly as training
did, turns each frame into the model's features once and keeps a rolling buffer of the last
``context`` of them (T = 15 for NVSPolicy). A new instruction starts a new buffer, as
training windows never cross annotations; ``reset()`` clears everything.

The w/o PD variant encodes the synthesized view: ``obs["rgb_novel"]`` when the env is wrapped
with :class:`nvs_envs.nvs.NovelViewObservation`, otherwise the agent synthesizes it itself
with such a wrapper over ``env`` (keyframes, the angle and backend settings of training, or
the backend given to ``load_agent``: ``warp`` or ``fused``).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from nvs_agents.models import MODELS, PolicyModel
from nvs_agents.training.checkpoint import build_model, load_checkpoint
from nvs_agents.training.data import Stats
from nvs_agents.training.trainer import resolve_device
from nvs_envs.images import resize_images


class PolicyAgent:
    """A model, its stats and a language encoder behind ``reset()`` / ``act(obs)``."""

    def __init__(self, model: PolicyModel, stats: Stats, language: Any, env: Any = None,
                 device: str | None = None, seed: int = 0, variant: str = "",
                 novel_backend: str | None = None) -> None:
        self.device = resolve_device(device)
        self.model = model.to(self.device).eval()
        self.stats = stats
        self.language = language
        self.variant = variant or model.name
        self.keys = model.inference_keys()
        self.sizes = model.image_sizes()
        self._env = env
        self._nvs = None
        self.novel_backend = novel_backend or getattr(model.config, "novel_backend", None)  # w/o PD's synthesis
        self.seed(seed)
        self._history: deque[torch.Tensor] = deque(maxlen=model.context)
        self._memory: dict[str, Any] = {}
        self._instruction: str | None = None
        self._lang: torch.Tensor | None = None

    def seed(self, seed: int) -> None:
        """Re-seed the agent's own random stream (the runner calls this per chain); only w/o PD draws."""
        if "rgb_novel" in self.keys and self._env is not None:
            from nvs_envs.nvs import NovelViewObservation

            self._nvs = NovelViewObservation(self._env, backend=self.novel_backend,
                                             angle=self.model.config.novel_angle, seed=seed)

    def reset(self) -> None:
        """Forget the buffer, the model's episode state and the instruction."""
        self._history.clear()
        self._memory.clear()
        self._instruction = None
        if self._nvs is not None and self._nvs.keyframes is not None:
            self._nvs.keyframes.reset()

    def _frame(self, obs: dict[str, Any]) -> dict[str, torch.Tensor]:
        if "rgb_novel" in self.keys and "rgb_novel" not in obs:
            if self._nvs is None:
                raise ValueError(f"{self.variant} needs obs['rgb_novel']: wrap the env with "
                                 "nvs_envs.nvs.NovelViewObservation or pass env to load_agent")
            obs = self._nvs.observation(obs)
        missing = [k for k in self.keys if k not in obs]
        if missing:
            raise ValueError(f"observation lacks {missing} (has {sorted(obs)})"
                             + ("; use obs_mode 'rgb' or 'rgbd'" if set(missing) & set(self.sizes) else ""))

        def tensor(key: str) -> torch.Tensor:  # images resized as in training, state vectors as float32
            value = np.asarray(obs[key])
            value = resize_images(value, self.sizes[key]) if key in self.sizes else value.astype(np.float32)
            return torch.from_numpy(np.ascontiguousarray(value))[None].to(self.device)

        return {k: tensor(k) for k in self.keys}

    def act(self, obs: dict[str, Any]) -> np.ndarray:
        """The (7,) float32 relative action in [-1, 1] for one observation."""
        if "instruction" not in obs:
            raise ValueError(f"observation lacks 'instruction' (has {sorted(obs)})")
        text = str(obs["instruction"])
        if text != self._instruction:
            self._history.clear()
            self._memory.clear()
            self._instruction = text
            self._lang = torch.from_numpy(np.asarray(self.language(text), np.float32))[None].to(self.device)
        with torch.no_grad():
            self._history.append(self.model.step_features(self._frame(obs))[0])
            action = self.model.act(torch.stack(list(self._history))[None], self._lang, self._memory)
        return np.clip(action.cpu().numpy().astype(np.float32), -1.0, 1.0)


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
