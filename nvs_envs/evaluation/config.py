"""What determines an evaluation's results: :class:`EvalConfig`, env wrappers by import path, chain seeds.

The checks every protocol's config shares (scene, phrasing, obs mode, episode length, seed,
wrappers) are :func:`check_run_fields`, so the chain and per-task configs validate alike.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import OBS_MODES
from nvs_envs.evaluation.eval_reset import SETTLE_STEPS
from nvs_envs.evaluation.sequences import NUM_CHAINS, SEQUENCE_SEED, chains_digest, sample_chains
from nvs_envs.pool import Backend
from nvs_envs.provenance import package_version
from nvs_envs.scene.variants import SCENES

RESULTS_VERSION = 1
PHRASINGS = ("eval", "train")


@dataclass(frozen=True)
class WrapperSpec:
    """An env wrapper by import path, built inside each worker: ``Class(env, **kwargs)``."""

    target: str  # "package.module:Class"
    kwargs: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def parse(cls, spec: WrapperSpec | str | tuple[str, Mapping[str, Any]]) -> WrapperSpec:
        """From a WrapperSpec, ``"module:Class"`` or ``("module:Class", kwargs)``."""
        if isinstance(spec, WrapperSpec):
            return spec
        target, kwargs = (spec, {}) if isinstance(spec, str) else spec
        if not isinstance(target, str) or target.count(":") != 1:
            raise ValueError(f"wrapper must be given as 'package.module:Class', got {target!r}")
        return cls(target, dict(kwargs))

    def build(self, env: gym.Env) -> gym.Env:
        module, name = self.target.split(":")
        try:
            wrapper = getattr(importlib.import_module(module), name)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"cannot import wrapper {self.target!r}: {exc}") from exc
        return wrapper(env, **self.kwargs)

    def to_json(self) -> dict[str, Any]:
        return {"target": self.target, "kwargs": dict(self.kwargs)}


NVS_WRAPPER = WrapperSpec("nvs_envs.nvs:NovelViewObservation")


def check_run_fields(config: Any) -> None:
    """Validate and normalise the fields every evaluation config has (scene, phrasing, obs_mode,
    ep_len, seed, wrappers) on a frozen dataclass."""
    if str(config.scene).upper() not in SCENES:
        raise ValueError(f"unknown scene {config.scene!r}; valid scenes: {', '.join(SCENES)}")
    object.__setattr__(config, "scene", str(config.scene).upper())
    if config.phrasing not in PHRASINGS:
        raise ValueError(f"unknown phrasing {config.phrasing!r}; valid: {', '.join(PHRASINGS)}")
    if config.obs_mode not in OBS_MODES:
        raise ValueError(f"unknown obs_mode {config.obs_mode!r}; valid: {', '.join(OBS_MODES)}")
    if int(config.ep_len) < 1:
        raise ValueError(f"ep_len must be a positive number of steps, got {config.ep_len}")
    if int(config.seed) < 0:
        raise ValueError(f"seed must be a non-negative integer, got {config.seed}")
    object.__setattr__(config, "wrappers", tuple(WrapperSpec.parse(w) for w in config.wrappers))


def check_workers(workers: int, backend: Backend) -> None:
    """An evaluation's ``workers``: >= 0 locally (0: in this process), >= 1 on Ray (actors only)."""
    least = 1 if backend.name == "ray" else 0
    if int(workers) < least:
        raise ValueError(f"workers must be >= {least} with the {backend.name} backend, got {workers}")


@dataclass(frozen=True)
class EvalConfig:
    """What determines an evaluation's results (workers, videos and the folder do not)."""

    agent: str = "expert"
    num_chains: int = NUM_CHAINS
    scene: str = "D"
    ep_len: int = EP_LEN
    phrasing: str = "eval"
    obs_mode: str = "rgb"
    wrappers: tuple[WrapperSpec, ...] = ()
    seed: int = 0

    def __post_init__(self) -> None:
        check_run_fields(self)
        if not 1 <= int(self.num_chains) <= NUM_CHAINS:
            raise ValueError(f"num_chains must be in 1..{NUM_CHAINS}, got {self.num_chains}")

    def to_json(self) -> dict[str, Any]:
        """The identity of the results: this config, the protocol constants, the chains' digest and the physics."""
        out = dataclasses.asdict(self)
        out["wrappers"] = [w.to_json() for w in self.wrappers]
        out.update(version=RESULTS_VERSION, settle_steps=SETTLE_STEPS, sequence_seed=SEQUENCE_SEED,
                   chains_digest=chains_digest(sample_chains(self.num_chains)), mujoco=package_version("mujoco"))
        return json.loads(json.dumps(out))


def chain_seed(seed: int, index: int) -> int:
    """The seed of chain ``index`` in a run seeded ``seed`` (for the env and a stochastic agent)."""
    return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])
