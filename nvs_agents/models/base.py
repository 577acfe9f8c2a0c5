"""The interface every policy model of this package implements, for the trainer and the agent.

Training sees windows: a batch holds per-frame arrays (B, L, ...) named by
:meth:`PolicyModel.frame_keys` (images as uint8 (B, L, H, W, 3), or packed VAE posteriors
``lat_*`` when :attr:`PolicyModel.uses_latents`), plus ``actions`` (B, L, 7), ``skill`` (B, L)
int64 labels, ``keyframe`` (B, L) bool (rgb_novel is a real synthesis), ``mask`` (B, L) bool
(valid steps) and ``lang`` (B, 384).

Acting sees one frame at a time: :meth:`step_features` turns it into a feature vector once,
the agent keeps the last :attr:`context` of them, and :meth:`act` maps that history and the
instruction embedding to a 7-D relative action (:meth:`act_batch`: the same for several envs
at once). ``memory`` is per-episode model state that
the agent clears on reset (e.g. HULC's plan).
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
from torch import nn


LABELS = ("clean", "executed")  # the action a model imitates: the expert's (DART) or the one sent


def check_idle_action(idle_action: float) -> None:
    """ValueError unless ``idle_action``, the largest clean arm action that counts as the expert
    idling (see ``nvs_agents.training.data.idle_steps``), lies in [0, 1)."""
    if not 0.0 <= idle_action < 1.0:
        raise ValueError(f"idle_action must be in [0, 1), got {idle_action}")


class PolicyModel(nn.Module):
    """Base class: subclasses set ``name``, ``version``, ``config_class`` and the methods below."""

    name: ClassVar[str]
    version: ClassVar[int]
    config_class: ClassVar[type]
    uses_latents: bool = False
    uses_state: bool = False  # trains on state samples (StateDataset), not image windows

    def __init__(self, config: Any) -> None:
        super().__init__()
        self.config = config

    @property
    def context(self) -> int:
        """How many frames of history :meth:`act` reads (and the training window length)."""
        return int(self.config.window)

    def frame_keys(self) -> tuple[str, ...]:
        """Dataset image keys the model reads per frame (``rgb_static``, ``rgb_gripper``, ``rgb_novel``)."""
        raise NotImplementedError

    def inference_keys(self) -> tuple[str, ...]:
        """Image keys :meth:`step_features` reads from an observation (default: those of training)."""
        return self.frame_keys()

    def step_input_keys(self) -> tuple[str, ...]:
        """Step inputs (``robot_obs``, ``prev_action``, ``lag``, ``t``) each frame also carries, in
        training windows and from the agent (default: none)."""
        return ()

    def fit_step_inputs(self, inputs: dict[str, Any]) -> None:
        """Fit the step inputs' normalisation to every training frame's (a fresh run, before training)."""

    def image_sizes(self) -> dict[str, int]:
        """Square side each image key is resized to before it reaches the model."""
        raise NotImplementedError

    def loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
             ) -> dict[str, torch.Tensor]:
        """Training losses of a window batch; ``loss`` is the total to minimise."""
        raise NotImplementedError

    def step_features(self, frame: dict[str, torch.Tensor]) -> torch.Tensor:
        """The frames of B envs (images (B, H, W, 3) uint8, vectors (B, D)) -> (B, F) features kept in
        their histories."""
        raise NotImplementedError

    def act(self, history: torch.Tensor, lang: torch.Tensor, memory: dict[str, Any]) -> torch.Tensor:
        """History (1, k, F), instruction (1, 384) -> action (7,) in [-1, 1]."""
        raise NotImplementedError

    def act_batch(self, history: torch.Tensor, lang: torch.Tensor, memories: list[dict[str, Any]]) -> torch.Tensor:
        """Histories (B, k, F) of B envs, their instructions (B, 384) and memories -> actions (B, 7).

        This default calls :meth:`act` row by row; models without per-episode state override it
        with one forward pass."""
        return torch.stack([self.act(history[i:i + 1], lang[i:i + 1], m) for i, m in enumerate(memories)])


def transformer_stack(d_model: int, heads: int, layers: int, ffn: int, dropout: float) -> nn.TransformerEncoder:
    """A stack of pre-norm self-attention layers, batch first (causal when called with a causal mask)."""
    layer = nn.TransformerEncoderLayer(d_model, heads, ffn, dropout, batch_first=True, norm_first=True)
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)
