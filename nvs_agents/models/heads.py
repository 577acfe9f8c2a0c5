"""Action heads: a discretised logistic mixture for the 6 arm dims and a 2-way gripper classifier.

This is HULC's and SPIL's action likelihood (PixelCNN++'s discretised logistic, 256 bins over
[-1, 1], 10 components per dim): it is the proper likelihood behind the paper's "KL to the
demonstrated action", handles the multi-modal demonstrations of several experts, and its
mode is a deterministic action for evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

ARM_DIMS = 6
ENSEMBLE_DECAY = 0.1  # temporal ensembling: a prediction made k steps ago weighs exp(-ENSEMBLE_DECAY * k)


@dataclass(frozen=True)
class MixtureConfig:
    """Size of the logistic mixture."""

    components: int = 10
    bins: int = 256
    log_scale_min: float = -7.0


def logistic_mixture_nll(logits: torch.Tensor, means: torch.Tensor, log_scales: torch.Tensor, x: torch.Tensor,
                         bins: int = 256, log_scale_min: float = -7.0) -> torch.Tensor:
    """Negative log-likelihood of ``x`` in [-1, 1] under a discretised logistic mixture.

    ``logits``, ``means``, ``log_scales``: (..., K); ``x``: (...). Returns (...).
    """
    x = x.clamp(-1.0, 1.0).unsqueeze(-1)
    log_scales = log_scales.clamp(min=log_scale_min)
    centered = x - means
    inv_s = torch.exp(-log_scales)
    half_bin = 1.0 / (bins - 1)
    plus_in = inv_s * (centered + half_bin)
    min_in = inv_s * (centered - half_bin)
    cdf_delta = torch.sigmoid(plus_in) - torch.sigmoid(min_in)
    log_cdf_plus = plus_in - F.softplus(plus_in)  # the lowest bin takes all mass below it
    log_one_minus_cdf_min = -F.softplus(min_in)  # the highest bin takes all mass above it
    mid_in = inv_s * centered
    log_pdf_mid = mid_in - log_scales - 2.0 * F.softplus(mid_in)
    inner = torch.where(cdf_delta > 1e-5, torch.log(cdf_delta.clamp(min=1e-12)),
                        log_pdf_mid - torch.log(torch.tensor((bins - 1) / 2.0)))
    log_probs = torch.where(x < -0.999, log_cdf_plus, torch.where(x > 0.999, log_one_minus_cdf_min, inner))
    return -torch.logsumexp(log_probs + F.log_softmax(logits, dim=-1), dim=-1)


class ActionHead(nn.Module):
    """Features (..., D) -> mixture parameters of the 6 arm dims + 2 gripper logits."""

    def __init__(self, in_dim: int, config: MixtureConfig = MixtureConfig()) -> None:
        super().__init__()
        self.config = config
        self.proj = nn.Linear(in_dim, ARM_DIMS * config.components * 3 + 2)

    def forward(self, h: torch.Tensor) -> dict[str, torch.Tensor]:
        out = self.proj(h)
        k = self.config.components
        arm = out[..., :-2].reshape(*h.shape[:-1], ARM_DIMS, 3, k)
        return {"logits": arm[..., 0, :], "means": torch.tanh(arm[..., 1, :]), "log_scales": arm[..., 2, :],
                "gripper": out[..., -2:]}

    def nll(self, params: dict[str, torch.Tensor], actions: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-step (arm NLL summed over dims, gripper CE) for actions (..., 7); gripper > 0 is open."""
        c = self.config
        arm = logistic_mixture_nll(params["logits"], params["means"], params["log_scales"], actions[..., :ARM_DIMS],
                                   c.bins, c.log_scale_min).sum(-1)
        target = (actions[..., ARM_DIMS] > 0).long()
        grip = F.cross_entropy(params["gripper"].reshape(-1, 2), target.reshape(-1), reduction="none")
        return arm, grip.reshape(target.shape)

    @staticmethod
    def mode(params: dict[str, torch.Tensor]) -> torch.Tensor:
        """A deterministic action (..., 7): the mean of each dim's most likely component, gripper +-1."""
        best = params["logits"].argmax(-1, keepdim=True)
        arm = params["means"].gather(-1, best).squeeze(-1)
        grip = torch.where(params["gripper"].argmax(-1) == 1, 1.0, -1.0).unsqueeze(-1)
        return torch.cat([arm, grip.to(arm.dtype)], dim=-1)


def chunk_actions(params: dict[str, torch.Tensor]) -> torch.Tensor:
    """Mixture parameters (..., n, ...) of n future steps -> (..., n, 7): each step's mode of the arm
    and the gripper as P(open), what :func:`ensemble_chunks` averages."""
    return torch.cat([ActionHead.mode(params)[..., :ARM_DIMS], torch.softmax(params["gripper"], -1)[..., 1:]], -1)


def ensemble_chunks(memory: dict[str, Any], chunk: torch.Tensor, decay: float = ENSEMBLE_DECAY) -> torch.Tensor:
    """This step's action (7,) from ``chunk`` (n, 7), the actions predicted now for this and the next
    n - 1 steps (gripper as P(open)), and the chunks earlier steps predicted (kept in ``memory``,
    which starts empty with each instruction): temporal ensembling as in ACT, but with the newer
    predictions weighing more, the mean of every prediction made for this step weighted by
    exp(-decay * its age); the arm clamped to [-1, 1], the gripper +-1."""
    t = memory.get("chunk_step", 0)
    chunks = memory.setdefault("chunks", [])
    chunks.append((t, chunk))
    del chunks[:-len(chunk)]
    preds = torch.stack([c[t - t0] for t0, c in chunks if t - t0 < len(c)])
    ages = torch.arange(len(preds), dtype=preds.dtype, device=preds.device).flip(0)
    weights = torch.exp(-decay * ages)
    mean = (preds * weights[:, None]).sum(0) / weights.sum()
    memory["chunk_step"] = t + 1
    return torch.cat([mean[:ARM_DIMS].clamp(-1.0, 1.0), torch.where(mean[ARM_DIMS:] > 0.5, 1.0, -1.0)])


def gaussian_kl(mu_q: torch.Tensor, logvar_q: torch.Tensor, mu_p: torch.Tensor | None = None,
                logvar_p: torch.Tensor | None = None) -> torch.Tensor:
    """KL(N(mu_q, var_q) || N(mu_p, var_p)) summed over the last dim (p defaults to N(0, I))."""
    if mu_p is None:
        return 0.5 * (mu_q.pow(2) + logvar_q.exp() - 1.0 - logvar_q).sum(-1)
    return 0.5 * (logvar_p - logvar_q + (logvar_q.exp() + (mu_q - mu_p).pow(2)) / logvar_p.exp() - 1.0).sum(-1)


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` where ``mask`` is true (0 if none is)."""
    m = mask.to(values.dtype)
    return (values * m).sum() / m.sum().clamp(min=1.0)


def causal_mask(length: int, device: torch.device) -> torch.Tensor:
    """(L, L) boolean attention mask: True above the diagonal (a step never sees the future)."""
    return torch.triu(torch.ones(length, length, dtype=torch.bool, device=device), diagonal=1)
