"""Neural models: cycle-consistent VAE, hierarchical policy, distillation student, baselines.

:data:`VARIANTS` names what ``nvs-train --model`` accepts: a model class and the config
changes of that variant (the paper's ablations are NVSPolicy configs).
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from nvs_agents.models.base import PolicyModel
from nvs_agents.models.gcbc import GCBC, GCBCConfig
from nvs_agents.models.hulc import HULC, HULCConfig
from nvs_agents.models.nvspolicy import NVSPolicy, NVSPolicyConfig
from nvs_agents.models.state import StatePolicy, StatePolicyConfig
from nvs_agents.models.vae import CycleVAE, VAEConfig

MODELS: dict[str, type[PolicyModel]] = {m.name: m for m in (NVSPolicy, GCBC, HULC, StatePolicy)}

VARIANTS: dict[str, tuple[type[PolicyModel], dict[str, Any]]] = {
    "nvspolicy": (NVSPolicy, {}),
    "nvspolicy_no_ns": (NVSPolicy, {"novel_source": "zeros"}),
    "nvspolicy_no_fd": (NVSPolicy, {"disentangled": False}),
    "nvspolicy_no_pd": (NVSPolicy, {"novel_source": "synthesis"}),
    "gcbc": (GCBC, {}),
    "hulc": (HULC, {}),
    "state": (StatePolicy, {}),
}


def make_model(variant: str, **overrides: Any) -> PolicyModel:
    """A fresh model of a variant of :data:`VARIANTS`, with extra config field overrides."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown model {variant!r}; valid: {', '.join(VARIANTS)}")
    cls, changes = VARIANTS[variant]
    return cls(dataclasses.replace(cls.config_class(), **{**changes, **overrides}))


def config_from_dict(cls: type, data: dict[str, Any]) -> Any:
    """Rebuild a (nested) frozen dataclass config from ``dataclasses.asdict`` output."""
    hints = typing.get_type_hints(cls)
    kwargs: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if f.name not in data:
            continue
        value, hint = data[f.name], hints[f.name]
        if dataclasses.is_dataclass(hint) and isinstance(value, dict):
            value = config_from_dict(hint, value)
        elif isinstance(value, list) and (typing.get_origin(hint) is tuple or hint is tuple):
            value = tuple(value)
        kwargs[f.name] = value
    unknown = set(data) - {f.name for f in dataclasses.fields(cls)}
    if unknown:
        raise ValueError(f"unknown {cls.__name__} fields {sorted(unknown)}")
    return cls(**kwargs)


__all__ = [
    "GCBC", "GCBCConfig", "HULC", "HULCConfig", "MODELS", "VARIANTS", "CycleVAE", "NVSPolicy",
    "NVSPolicyConfig", "PolicyModel", "StatePolicy", "StatePolicyConfig", "VAEConfig", "config_from_dict",
    "make_model",
]
