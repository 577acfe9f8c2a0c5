"""HULC (Mees et al. 2022), reduced to its core: a discrete latent plan and a logistic-mixture decoder.

- Perception: HULC's static (spatial softmax) and wrist (flatten) conv encoders.
- Plan recognition (training only): a two-layer, eight-head Transformer over the whole window's
  features -> a posterior over a 32 x 32 discrete plan (32 categorical variables of 32 classes).
- Plan proposal: an MLP over the first frame's features and the instruction -> the prior.
- KL(posterior || prior) with HULC's balancing (0.8 on the prior side), weight ``kl_beta``.
- Action decoder: a GRU over (features, plan, instruction) -> the logistic mixture of heads.py.
  Training samples the plan from the posterior (straight-through Gumbel-max); acting takes the
  prior's mode and replans every ``replan_every`` steps (30), restarting the GRU as a training
  window does.

Left out of HULC: the contrastive vision-language loss and the hierarchical feature fusion.
Added (switches, as in NVSPolicy and GCBC): the decoder also reads step inputs (by default
robot_obs and the time since the instruction; the previous action and the command lag are off,
as in NVSPolicy, whose window of them made it copy its own actions; the plan networks read the
images' features only), and it imitates the clean actions of a DART collection.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from nvs_agents.models.base import PolicyModel, transformer_stack
from nvs_agents.models.encoders import ConvEncoderConfig
from nvs_agents.models.gcbc import PerceptionEncoder, _static
from nvs_agents.models.heads import ActionHead, MixtureConfig, masked_mean
from nvs_agents.models.step_inputs import StepInputFields


@dataclass(frozen=True)
class HULCConfig(StepInputFields):
    """Sizes of HULC's networks (HULC's own values where the spec gives them), and what its decoder
    also reads per step (StepInputFields)."""

    static: ConvEncoderConfig = field(default_factory=_static)
    gripper: ConvEncoderConfig = field(default_factory=ConvEncoderConfig)
    lang_dim: int = 384
    window: int = 32
    replan_every: int = 30
    plan_vars: int = 32
    plan_classes: int = 32
    d_model: int = 128
    heads: int = 8
    layers: int = 2
    ffn: int = 2048
    dropout: float = 0.1
    proposal_hidden: int = 512
    plan_embed: int = 256
    decoder_hidden: int = 512
    kl_beta: float = 0.01
    kl_balance: float = 0.8
    mixture: MixtureConfig = field(default_factory=MixtureConfig)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.replan_every < 1 or self.replan_every > self.window:
            raise ValueError(f"replan_every must lie in [1, window={self.window}], got {self.replan_every}")


def categorical_kl(logits_p: torch.Tensor, logits_q: torch.Tensor) -> torch.Tensor:
    """KL(p || q) of categorical variables (..., V, C), summed over V and C."""
    logp, logq = logits_p.log_softmax(-1), logits_q.log_softmax(-1)
    return (logp.exp() * (logp - logq)).sum((-1, -2))


class HULC(PolicyModel):
    """Latent-plan policy (see the module docstring)."""

    name: ClassVar[str] = "hulc"
    version: ClassVar[int] = 2
    config_class: ClassVar[type] = HULCConfig

    def __init__(self, config: HULCConfig = HULCConfig()) -> None:
        super().__init__(config)
        c = config
        self.perception = PerceptionEncoder(c.static, c.gripper)
        self.step_inputs = c.step_inputs()
        feat = self.perception.out_dim
        plan_size = c.plan_vars * c.plan_classes
        self.recog_in = nn.Linear(feat, c.d_model)
        self.recog_pos = nn.Parameter(torch.randn(c.window, c.d_model) * 0.02)
        self.recognition = transformer_stack(c.d_model, c.heads, c.layers, c.ffn, c.dropout)
        self.recog_out = nn.Linear(c.d_model, plan_size)
        self.proposal = nn.Sequential(nn.Linear(feat + c.lang_dim, c.proposal_hidden), nn.ReLU(),
                                      nn.Linear(c.proposal_hidden, c.proposal_hidden), nn.ReLU(),
                                      nn.Linear(c.proposal_hidden, plan_size))
        self.plan_proj = nn.Linear(plan_size, c.plan_embed)
        self.decoder = nn.GRU(feat + self.step_inputs.dim + c.plan_embed + c.lang_dim, c.decoder_hidden,
                              batch_first=True)
        self.head = ActionHead(c.decoder_hidden, c.mixture)

    def frame_keys(self) -> tuple[str, ...]:
        return ("rgb_static", "rgb_gripper")

    def image_sizes(self) -> dict[str, int]:
        return {"rgb_static": self.config.static.image_size, "rgb_gripper": self.config.gripper.image_size}

    def step_input_keys(self) -> tuple[str, ...]:
        return self.step_inputs.keys

    def fit_step_inputs(self, inputs: dict[str, Any]) -> None:
        self.step_inputs.fit(inputs)

    def _plan_logits(self, net_out: torch.Tensor) -> torch.Tensor:
        return net_out.reshape(*net_out.shape[:-1], self.config.plan_vars, self.config.plan_classes)

    def _decode(self, feats: torch.Tensor, plan: torch.Tensor, lang: torch.Tensor,
                hidden: torch.Tensor | None = None) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
        """The decoder over per-step features (perception and step inputs) under a plan."""
        steps = feats.shape[1]
        ctx = torch.cat([self.plan_proj(plan.flatten(-2)), lang], dim=-1)[:, None].expand(-1, steps, -1)
        out, hidden = self.decoder(torch.cat([feats, ctx], dim=-1), hidden)
        return self.head(out), hidden

    def loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
             ) -> dict[str, torch.Tensor]:
        c = self.config
        feats = self.perception(batch)
        mask = batch["mask"]
        length = feats.shape[1]
        h = self.recognition(self.recog_in(feats) + self.recog_pos[:length], src_key_padding_mask=~mask)
        pooled = (h * mask[..., None]).sum(1) / mask.sum(1, keepdim=True).clamp(min=1)
        post = self._plan_logits(self.recog_out(pooled))
        prior = self._plan_logits(self.proposal(torch.cat([feats[:, 0], batch["lang"]], dim=-1)))
        kl = c.kl_balance * categorical_kl(post.detach(), prior) + (1 - c.kl_balance) * categorical_kl(
            post, prior.detach())
        u = torch.rand(post.shape, generator=generator, device=post.device).clamp(1e-9, 1 - 1e-9)
        probs = post.softmax(-1)
        hard = F.one_hot((post - torch.log(-torch.log(u))).argmax(-1), c.plan_classes).to(probs.dtype)
        decoded = torch.cat([feats, self.step_inputs(batch)], dim=-1) if self.step_inputs.dim else feats
        params, _ = self._decode(decoded, hard + probs - probs.detach(), batch["lang"])
        arm, grip = self.head.nll(params, batch["actions"])
        out = {"action": masked_mean(arm + grip, batch["label_mask"]), "plan_kl": kl.mean()}
        out["loss"] = out["action"] + c.kl_beta * out["plan_kl"]
        return out

    def step_features(self, frame: dict[str, torch.Tensor]) -> torch.Tensor:
        feats = self.perception(frame)
        return torch.cat([feats, self.step_inputs(frame)], dim=-1) if self.step_inputs.dim else feats

    def act(self, history: torch.Tensor, lang: torch.Tensor, memory: dict[str, Any]) -> torch.Tensor:
        c = self.config
        decoded = history[:, -1:]
        feats = decoded[..., :self.perception.out_dim]
        steps = memory.get("steps", 0)
        if steps % c.replan_every == 0:
            prior = self._plan_logits(self.proposal(torch.cat([feats[:, 0], lang], dim=-1)))
            memory["plan"] = F.one_hot(prior.argmax(-1), c.plan_classes).to(feats.dtype)
            memory["hidden"] = None
        params, memory["hidden"] = self._decode(decoded, memory["plan"], lang, memory["hidden"])
        memory["steps"] = steps + 1
        return self.head.mode({k: v[0, -1] for k, v in params.items()})
