"""NVSPolicy's hierarchical policy (Sec. III-D) with the distillation student (Sec. III-E) and its ablations.

Per frame, the static, wrist and synthesized images go through the cycle-consistent VAE
encoder -> (s, r) each (posterior means). Over a causal window of the last T = 15 frames:

- the meta-skill selector q_xi reads (s_static, s_wrist, s_synth, z_lang) per step through one
  causal self-attention layer (the rolling buffer of semantic features) -> 3 logits;
- the action estimator f_alpha, a two-layer causal Transformer with eight heads (d_model 128,
  FFN 2048, dropout 0.1, learned positions, as HULC's), reads (o, r_static, r_wrist, z_lang) per
  step, where o is the selector's choice as a one-hot with straight-through gradients (the same
  at training and at inference), and outputs the logistic-mixture action (see heads.py);
- the student reads the real views' (s, r) and predicts the Gaussian s_synth; it is trained
  with KL(student || teacher) on the frames whose synthesized image is real (keyframes).

Loss = action NLL + gamma1 CE(p(o|a), q) + gamma2 KL(q || uniform) + student KL, gamma1 = 0.2,
gamma2 = 0.01. During training s_synth is the teacher's: the encoder of the stored synthesized
image (blank on non-keyframes, as in the paper). The VAE is trained first and frozen here.

Ablations (``config``): ``disentangled=False`` (w/o FD) swaps the VAE for the plain three-conv
encoder, trained end to end, whose one feature serves as both s and r (the student then
regresses it); ``novel_source="synthesis"`` (w/o PD) encodes ``rgb_novel`` from the novel-view
wrapper (backend ``novel_backend``: ``warp`` or ``fused``) at inference instead of asking the
student; ``novel_source="zeros"`` (w/o NS) feeds the encoding of an all-zero image, in
training and at inference.

Beyond the paper (switches): the estimator also reads step inputs of
:mod:`~nvs_agents.models.step_inputs` (by default robot_obs and the time since the
instruction; the previous action and the command lag are off, as the policy copied them and
stood still), the policy imitates the expert's clean actions of a DART collection
(``label``), each window's instruction is drawn from all of its task's training paraphrases
(``resample_phrasing``), ``chunk`` > 1 predicts each step's next actions, temporally
ensembled when acting, and ``estimator_semantic`` lets the estimator read the real views' s
too (both off by default). The paper's policy reads images and language only
and acts one step at a time; docs/learning.md has what each switch measured. The selector
and the student read what the paper's do.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from nvs_agents.models.base import PolicyModel, transformer_stack
from nvs_agents.models.encoders import ConvEncoder, ConvEncoderConfig
from nvs_agents.models.heads import (
    ENSEMBLE_DECAY, ActionHead, MixtureConfig, causal_mask, chunk_actions, ensemble_chunks, gaussian_kl, masked_mean,
)
from nvs_agents.models.step_inputs import StepInputFields
from nvs_agents.models.vae import CycleVAE, VAEConfig, split_posterior

NOVEL_SOURCES = ("student", "synthesis", "zeros")
REAL_VIEWS = ("rgb_static", "rgb_gripper")


@dataclass(frozen=True)
class NVSPolicyConfig(StepInputFields):
    """Every size and weight of NVSPolicy; the defaults are the paper's, but for the step inputs,
    label and paraphrases of StepInputFields (see the module docstring)."""

    disentangled: bool = True  # False: w/o FD
    novel_source: str = "student"  # "synthesis": w/o PD; "zeros": w/o NS
    novel_angle: float | str = "adaptive"  # the novel-view setting of the data (and of w/o PD's wrapper)
    novel_backend: str = "warp"  # the synthesis backend of the data (and of w/o PD's wrapper): "warp", "fused"
    vae: VAEConfig = field(default_factory=VAEConfig)
    plain: ConvEncoderConfig = field(default_factory=ConvEncoderConfig)  # the w/o FD encoder
    lang_dim: int = 384
    window: int = 15  # T, the rolling buffer
    n_skills: int = 3
    selector_dim: int = 128
    selector_layers: int = 1
    d_model: int = 128
    heads: int = 8
    layers: int = 2
    ffn: int = 2048
    dropout: float = 0.1
    mixture: MixtureConfig = field(default_factory=MixtureConfig)
    chunk: int = 1  # actions each step predicts (this and the next chunk - 1), temporally ensembled when acting
    ensemble_decay: float = ENSEMBLE_DECAY
    gamma1: float = 0.2
    gamma2: float = 0.01
    student_hidden: int = 256
    estimator_semantic: bool = False  # the estimator also reads the real views' s (the paper's reads r only)

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.novel_source not in NOVEL_SOURCES:
            raise ValueError(f"unknown novel_source {self.novel_source!r}; valid: {', '.join(NOVEL_SOURCES)}")
        if not isinstance(self.novel_backend, str) or not self.novel_backend:
            raise ValueError(f"novel_backend must be a backend name, got {self.novel_backend!r}")
        if self.chunk < 1:
            raise ValueError(f"chunk must be >= 1, got {self.chunk}")
        if self.window < 1 or self.d_model % self.heads or self.selector_dim % self.heads:
            raise ValueError(f"window must be >= 1 and heads must divide d_model and selector_dim: {self}")
        if not self.disentangled and self.plain.image_size != self.vae.image_size:
            raise ValueError("the w/o FD encoder must take the VAE's image size")


class NVSPolicy(PolicyModel):
    """The hierarchical policy, its encoder (VAE or plain) and the student (see the module docstring)."""

    name: ClassVar[str] = "nvspolicy"
    version: ClassVar[int] = 2
    config_class: ClassVar[type] = NVSPolicyConfig

    def __init__(self, config: NVSPolicyConfig = NVSPolicyConfig()) -> None:
        super().__init__(config)
        c = config
        if c.disentangled:
            self.vae = CycleVAE(c.vae)
            self.vae.requires_grad_(False)
            s_dim, r_dim = c.vae.s_dim, c.vae.r_dim
        else:
            self.plain_encoder = ConvEncoder(c.plain)
            s_dim = r_dim = c.plain.out_dim
        self.uses_latents = c.disentangled
        self.s_dim, self.r_dim = s_dim, r_dim
        self.selector_in = nn.Linear(3 * s_dim, c.selector_dim)
        self.selector_lang = nn.Linear(c.lang_dim, c.selector_dim)
        self.selector_pos = nn.Parameter(torch.zeros(c.window, c.selector_dim))
        self.selector = transformer_stack(c.selector_dim, c.heads, c.selector_layers, 4 * c.selector_dim, c.dropout)
        self.selector_out = nn.Sequential(nn.LayerNorm(c.selector_dim), nn.Linear(c.selector_dim, c.n_skills))
        self.step_inputs = c.step_inputs()
        self.estimator_in = nn.Linear(c.n_skills + 2 * r_dim + 2 * s_dim * c.estimator_semantic + self.step_inputs.dim,
                                      c.d_model)
        self.estimator_lang = nn.Linear(c.lang_dim, c.d_model)
        self.estimator_pos = nn.Parameter(torch.zeros(c.window, c.d_model))
        self.estimator = transformer_stack(c.d_model, c.heads, c.layers, c.ffn, c.dropout)
        self.estimator_norm = nn.LayerNorm(c.d_model)
        if c.chunk > 1:  # one feature per future step, each read by the shared mixture head
            self.chunk_proj = nn.Linear(c.d_model, c.chunk * c.d_model)
        self.head = ActionHead(c.d_model, c.mixture)
        if c.novel_source == "student":
            out = 2 * s_dim if c.disentangled else s_dim
            self.student = nn.Sequential(nn.Linear(2 * (s_dim + r_dim), c.student_hidden), nn.ReLU(),
                                         nn.Linear(c.student_hidden, c.student_hidden), nn.ReLU(),
                                         nn.Linear(c.student_hidden, out))
        nn.init.normal_(self.selector_pos, std=0.02)
        nn.init.normal_(self.estimator_pos, std=0.02)

    # ------------------------------------------------------------------ data contract
    def frame_keys(self) -> tuple[str, ...]:
        return REAL_VIEWS if self.config.novel_source == "zeros" else (*REAL_VIEWS, "rgb_novel")

    def inference_keys(self) -> tuple[str, ...]:
        return (*REAL_VIEWS, "rgb_novel") if self.config.novel_source == "synthesis" else REAL_VIEWS

    def step_input_keys(self) -> tuple[str, ...]:
        return self.step_inputs.keys

    def fit_step_inputs(self, inputs: dict[str, Any]) -> None:
        self.step_inputs.fit(inputs)

    def _with_step_inputs(self, feats: torch.Tensor, frames: dict[str, torch.Tensor]) -> torch.Tensor:
        return torch.cat([feats, self.step_inputs(frames)], dim=-1) if self.step_inputs.dim else feats

    def image_sizes(self) -> dict[str, int]:
        return {k: self.config.vae.image_size for k in ("rgb_static", "rgb_gripper", "rgb_novel")}

    def encode_latents(self, images: torch.Tensor) -> torch.Tensor:
        """Packed VAE posteriors of images (..., H, W, 3) uint8: what the trainer caches per frame."""
        return self.vae.encoder(images)

    # ------------------------------------------------------------------ features
    def _view(self, key: str, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(s, r, packed-or-feature) of one view over a window, from cached latents or from images."""
        if self.config.disentangled:
            packed = batch["lat_" + key.removeprefix("rgb_")] if "lat_" + key.removeprefix("rgb_") in batch \
                else self.vae.encoder(batch[key])
            mu_s, _, mu_r, _ = split_posterior(packed, self.s_dim)
            return mu_s, mu_r, packed
        f = self.plain_encoder(batch[key])
        return f, f, f

    def train(self, mode: bool = True) -> NVSPolicy:
        self._blank_cache: torch.Tensor | None = None  # weights may change: encode the blank image again
        return super().train(mode)

    def _blank(self, like: torch.Tensor) -> torch.Tensor:
        """s of an all-zero synthesized image, broadcast to ``like``'s leading shape (cached in eval mode)."""
        s = getattr(self, "_blank_cache", None)
        if s is None or s.device != like.device:
            size = self.config.vae.image_size
            zeros = torch.zeros(1, size, size, 3, dtype=torch.uint8, device=like.device)
            s = self._view("rgb_novel", {"rgb_novel": zeros})[0]
            if not self.training:
                self._blank_cache = s.detach()
        return s.expand(*like.shape[:-1], s.shape[-1])

    def _student(self, s_st: torch.Tensor, r_st: torch.Tensor, s_wr: torch.Tensor, r_wr: torch.Tensor
                 ) -> tuple[torch.Tensor, torch.Tensor | None]:
        out = self.student(torch.cat([s_st, r_st, s_wr, r_wr], dim=-1).detach())
        if self.config.disentangled:
            mu, logvar = out.chunk(2, dim=-1)
            return mu, logvar.clamp(-10.0, 10.0)
        return out, None

    def _heads(self, feats: torch.Tensor, lang: torch.Tensor) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Features (B, L, F) -> skill logits (B, L, 3) and action parameters (B, L, chunk, ...), causally."""
        s, r = self.s_dim, self.r_dim
        s_st, r_st, s_wr, r_wr, s_syn, steps = torch.split(feats, [s, r, s, r, s, self.step_inputs.dim], dim=-1)
        length = feats.shape[1]
        mask = causal_mask(length, feats.device)
        x = self.selector_in(torch.cat([s_st, s_wr, s_syn], -1)) + self.selector_lang(lang)[:, None] \
            + self.selector_pos[:length]
        logits = self.selector_out(self.selector(x, mask=mask, is_causal=True))
        q = logits.softmax(-1)
        hard = F.one_hot(q.argmax(-1), self.config.n_skills).to(q.dtype)
        skill = hard + q - q.detach()  # straight-through: the chosen skill forward, soft gradient back
        semantic = [s_st, s_wr] if self.config.estimator_semantic else []
        y = self.estimator_in(torch.cat([skill, r_st, r_wr, *semantic, steps], -1)) \
            + self.estimator_lang(lang)[:, None] + self.estimator_pos[:length]
        h = self.estimator_norm(self.estimator(y, mask=mask, is_causal=True))
        h = self.chunk_proj(h).unflatten(-1, (self.config.chunk, -1)) if self.config.chunk > 1 else h[..., None, :]
        return logits, self.head(h)

    # ------------------------------------------------------------------ training
    def loss(self, batch: dict[str, torch.Tensor], generator: torch.Generator | None = None
             ) -> dict[str, torch.Tensor]:
        c = self.config
        s_st, r_st, _ = self._view("rgb_static", batch)
        s_wr, r_wr, _ = self._view("rgb_gripper", batch)
        mask = batch["mask"]
        out: dict[str, torch.Tensor] = {}
        if c.novel_source == "zeros":
            s_syn = self._blank(s_st)
        else:
            s_syn, _, teacher = self._view("rgb_novel", batch)
            if c.novel_source == "student":
                mu, logvar = self._student(s_st, r_st, s_wr, r_wr)
                key_mask = mask & batch["keyframe"]
                if c.disentangled:
                    t_mu, t_logvar = split_posterior(teacher, self.s_dim)[:2]
                    distill = gaussian_kl(mu, logvar, t_mu.detach(), t_logvar.detach())
                else:
                    distill = (mu - teacher.detach()).pow(2).sum(-1)
                out["distill"] = masked_mean(distill, key_mask)
        feats = self._with_step_inputs(torch.cat([s_st, r_st, s_wr, r_wr, s_syn], dim=-1), batch)
        logits, params = self._heads(feats, batch["lang"])
        targets, valid = self.action_targets(batch)
        arm, grip = self.head.nll(params, targets)
        out["action"] = masked_mean(arm + grip, valid)
        out["skill_ce"] = masked_mean(F.cross_entropy(logits.transpose(1, 2), batch["skill"], reduction="none"), mask)
        logq = logits.log_softmax(-1)
        out["skill_kl"] = masked_mean((logq.exp() * logq).sum(-1) + torch.log(torch.tensor(float(c.n_skills))), mask)
        out["skill_acc"] = masked_mean((logits.argmax(-1) == batch["skill"]).float(), mask).detach()
        out["loss"] = out["action"] + c.gamma1 * out["skill_ce"] + c.gamma2 * out["skill_kl"] + out.get(
            "distill", torch.zeros(()))
        return out

    def action_targets(self, batch: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """The labels (B, L, chunk, 7) the action NLL scores and where they count (B, L, chunk):
        each step's next ``chunk`` actions, masked past the annotation's end and, at the steps
        that ``label_mask`` leaves out (the expert's idle steps), entirely."""
        mask = batch["label_mask"]
        if self.config.chunk > 1:
            return batch["action_chunks"], batch["chunk_mask"] & mask[..., None]
        return batch["actions"][..., None, :], mask[..., None]

    # ------------------------------------------------------------------ acting
    def step_features(self, frame: dict[str, torch.Tensor]) -> torch.Tensor:
        s_st, r_st, _ = self._view("rgb_static", frame)
        s_wr, r_wr, _ = self._view("rgb_gripper", frame)
        source = self.config.novel_source
        if source == "student":
            s_syn = self._student(s_st, r_st, s_wr, r_wr)[0]
        elif source == "synthesis":
            if "rgb_novel" not in frame:
                raise ValueError("novel_source='synthesis' (w/o PD) needs obs['rgb_novel']: wrap the env with "
                                 "nvs_envs.nvs.NovelViewObservation")
            s_syn = self._view("rgb_novel", frame)[0]
        else:
            s_syn = self._blank(s_st)
        return self._with_step_inputs(torch.cat([s_st, r_st, s_wr, r_wr, s_syn], dim=-1), frame)

    def act(self, history: torch.Tensor, lang: torch.Tensor, memory: dict[str, Any]) -> torch.Tensor:
        return self.act_batch(history, lang, [memory])[0]

    def act_batch(self, history: torch.Tensor, lang: torch.Tensor, memories: list[dict[str, Any]]) -> torch.Tensor:
        _, params = self._heads(history[:, -self.config.window:], lang)
        chunks = chunk_actions({k: v[:, -1] for k, v in params.items()})  # (B, chunk, 7)
        return torch.stack([ensemble_chunks(m, chunk, self.config.ensemble_decay)
                            for m, chunk in zip(memories, chunks)])

    def skill_probs(self, history: torch.Tensor, lang: torch.Tensor) -> torch.Tensor:
        """The selector's distribution over the meta-skills at the last step of a history: (3,)."""
        logits, _ = self._heads(history[:, -self.config.window:], lang)
        return logits[0, -1].softmax(-1)
