"""GCBC: language-conditioned behaviour cloning, the simplest baseline (Lynch & Sermanet; CALVIN).

The current static and wrist images (HULC's plain encoders) and the instruction embedding go
through an MLP to the same logistic-mixture action head as the other models. No latent plan,
no memory: a training window is just 15 independent frames, so a batch costs what the other
models' batches cost. Like NVSPolicy (and unlike CALVIN's GCBC) it also reads the step inputs
(robot_obs, the time since the instruction and, as it sees one frame at a time like the state
policy, the command lag) and imitates the clean actions of a DART
collection; each is a config switch.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
from torch import nn

from nvs_agents.models.base import PolicyModel
from nvs_agents.models.encoders import ConvEncoder, ConvEncoderConfig
from nvs_agents.models.heads import ActionHead, MixtureConfig, masked_mean
from nvs_agents.models.step_inputs import StepInputFields


def _static() -> ConvEncoderConfig:
    return ConvEncoderConfig(image_size=84, pool="spatial_softmax")


@dataclass(frozen=True)
class GCBCConfig(StepInputFields):
    """Encoders, MLP and head of GCBC, and what its MLP also reads per step (StepInputFields)."""

    static: ConvEncoderConfig = field(default_factory=_static)
    gripper: ConvEncoderConfig = field(default_factory=ConvEncoderConfig)
    lang_dim: int = 384
    hidden: int = 512
    layers: int = 2
    dropout: float = 0.1
    window: int = 15  # frames per training sample (each predicted on its own): the others' budget
    mixture: MixtureConfig = field(default_factory=MixtureConfig)
    # one frame at a time, like the state policy, which gained from the lag (the windowed models do not
    # read it); the previous action stays off, as for every model: the state policy copied it too
    command_lag: bool = True


class PerceptionEncoder(nn.Module):
    """Static + wrist images -> concatenated features, shared by GCBC and HULC."""

    def __init__(self, static: ConvEncoderConfig, gripper: ConvEncoderConfig) -> None:
        super().__init__()
        self.static = ConvEncoder(static)
        self.gripper = ConvEncoder(gripper)
        self.out_dim = static.out_dim + gripper.out_dim

    def forward(self, frames: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([self.static(frames["rgb_static"]), self.gripper(frames["rgb_gripper"])], dim=-1)


class GCBC(PolicyModel):
    """Language-conditioned BC (see the module docstring)."""

    name: ClassVar[str] = "gcbc"
    version: ClassVar[int] = 2
    config_class: ClassVar[type] = GCBCConfig

    def __init__(self, config: GCBCConfig = GCBCConfig()) -> None:
        super().__init__(config)
        c = config
        self.perception = PerceptionEncoder(c.static, c.gripper)
        self.step_inputs = c.step_inputs()
        layers: list[nn.Module] = []
        width = self.perception.out_dim + self.step_inputs.dim + c.lang_dim
        for _ in range(c.layers):
            layers += [nn.Linear(width, c.hidden), nn.ReLU(), nn.Dropout(c.dropout)]
            width = c.hidden
        self.mlp = nn.Sequential(*layers)
        self.head = ActionHead(width, c.mixture)

    def frame_keys(self) -> tuple[str, ...]:
        return ("rgb_static", "rgb_gripper")

    def image_sizes(self) -> dict[str, int]:
        return {"rgb_static": self.config.static.image_size, "rgb_gripper": self.config.gripper.image_size}

    def step_input_keys(self) -> tuple[str, ...]:
        return self.step_inputs.keys

    def fit_step_inputs(self, inputs: dict[str, Any]) -> None:
        self.step_inputs.fit(inputs)

    def _features(self, frames: dict[str, torch.Tensor]) -> torch.Tensor:
        feats = self.perception(frames)
        return torch.cat([feats, self.step_inputs(frames)], dim=-1) if self.step_inputs.dim else feats

    def _params(self, feats: torch.Tensor, lang: torch.Tensor) -> dict[str, torch.Tensor]:
        lang = lang[:, None].expand(-1, feats.shape[1], -1)
        return self.head(self.mlp(torch.cat([feats, lang], dim=-1)))

    def loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
             ) -> dict[str, torch.Tensor]:
        params = self._params(self._features(batch), batch["lang"])
        arm, grip = self.head.nll(params, batch["actions"])
        action = masked_mean(arm + grip, batch["label_mask"])
        return {"action": action, "loss": action}

    def step_features(self, frame: dict[str, torch.Tensor]) -> torch.Tensor:
        return self._features(frame)

    def act(self, history: torch.Tensor, lang: torch.Tensor, memory: dict[str, Any]) -> torch.Tensor:
        return self.act_batch(history, lang, [memory])[0]

    def act_batch(self, history: torch.Tensor, lang: torch.Tensor, memories: list[dict[str, Any]]) -> torch.Tensor:
        params = self._params(history[:, -1:], lang)
        return self.head.mode({k: v[:, -1] for k, v in params.items()})
