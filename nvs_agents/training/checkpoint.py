"""One checkpoint file per run: model name and version, config, weights, normalisation stats, train
state, and the versions that wrote it (``versions``: torch, mujoco, numpy, the project's revision).

The same file resumes training and loads the agent. It is written atomically (temp file +
rename), so a killed run leaves the previous checkpoint intact. Loading checks the file
format, the model name and the model version, and raises :class:`CheckpointError` naming
what was found and what was expected.
"""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from nvs_agents.models import MODELS, PolicyModel, config_from_dict
from nvs_envs.provenance import versions

FORMAT = "nvs-agents-checkpoint"
FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A file that is not a loadable checkpoint of the expected model and version."""


def save_checkpoint(path: str | Path, model: PolicyModel, variant: str, stats: dict[str, Any],
                    train: dict[str, Any] | None = None, metadata: dict[str, Any] | None = None,
                    weights: dict[str, torch.Tensor] | None = None) -> Path:
    """Write ``model`` (config + weights, or ``weights`` in their place, e.g. their moving average),
    its stats and the train state to ``path`` atomically."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "model": model.name, "model_version": model.version,
        "variant": variant, "config": dataclasses.asdict(model.config),
        "state_dict": {k: v.detach().cpu() for k, v in (weights or model.state_dict()).items()},
        "stats": stats, "train": train or {}, "metadata": metadata or {}, "versions": versions("torch"),
    }
    fd, tmp = tempfile.mkstemp(dir=path.parent, suffix=".tmp")
    os.close(fd)
    try:
        torch.save(payload, tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def load_checkpoint(path: str | Path, expect_model: str | None = None) -> dict[str, Any]:
    """The checkpoint dict, validated (format, known model, version, optionally the model name)."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"no checkpoint file at {path}")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a foreign or truncated file
        raise CheckpointError(f"{path} is not a readable torch checkpoint: {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise CheckpointError(f"{path} is not an nvs_agents checkpoint (format {FORMAT!r} expected)")
    if payload.get("format_version") != FORMAT_VERSION:
        raise CheckpointError(f"{path} has checkpoint format version {payload.get('format_version')}; "
                              f"this code reads version {FORMAT_VERSION}")
    name = payload.get("model")
    if name not in MODELS:
        raise CheckpointError(f"{path} holds unknown model {name!r}; valid: {', '.join(MODELS)}")
    if expect_model is not None and name != expect_model:
        raise CheckpointError(f"{path} holds model {name!r}, expected {expect_model!r}")
    version = MODELS[name].version
    if payload.get("model_version") != version:
        raise CheckpointError(f"{path} holds {name} version {payload.get('model_version')}; "
                              f"this code builds version {version}: retrain or use the matching code")
    return payload


def build_model(payload: dict[str, Any]) -> PolicyModel:
    """The model of a validated checkpoint dict, with its weights loaded."""
    cls = MODELS[payload["model"]]
    model = cls(config_from_dict(cls.config_class, payload["config"]))
    model.load_state_dict(payload["state_dict"])
    return model


def slim_checkpoint(src: str | Path, dst: str | Path) -> Path:
    """Copy checkpoint ``src`` to ``dst`` for shipping: model, stats, metadata and versions, and of
    the train state only the step counts and loss history (no optimizer or random streams, so it
    loads as an agent but does not resume)."""
    payload = load_checkpoint(src)
    train = payload["train"]
    payload["train"] = {"steps": train.get("steps", {}), "history": train.get("history", []),
                        "seed": train.get("seed"), "preset": train.get("preset"), "done": train.get("done", False)}
    dst = Path(dst)
    dst.parent.mkdir(parents=True, exist_ok=True)
    torch.save(payload, dst)
    return dst
