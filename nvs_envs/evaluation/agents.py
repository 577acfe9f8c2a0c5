"""The agent protocol of the evaluation, adapters, a random agent and agent specs.

Any policy meets :class:`Agent` in a few lines: ``reset()`` is called at the start of every
subtask (forget memory), ``act(obs)`` returns a 7-D action for an observation dict whose
``"instruction"`` names the subtask. An optional ``seed(int)`` method is called at the start of
every chain with a seed that depends only on (run seed, chain index), so that a stochastic
agent gives the same results whatever the number of workers.

A worker can step several envs together (``--batch``): it then drives a :class:`BatchAgent`,
whose slot ``i`` acts in env ``i`` and keeps its own memory, with one ``act_batch`` call per
step for all of them (one forward pass of a model instead of one per env). An agent object
that offers ``batched(envs) -> BatchAgent`` is used that way; every other spec gets one agent
per slot, called in turn (:class:`SlotAgents`).

Agent specs (strings, resolved inside each worker by :class:`AgentSource`):
``"expert"`` (the scripted expert, :class:`nvs_envs.experts.ExpertAgent`), ``"random"``,
``"package.module:factory"`` (``factory(env, seed) -> Agent``), a checkpoint path, or
``"pretrained:NAME"``, a checkpoint that an installed package ships and names under the
entry-point group ``nvs_desk.pretrained`` (``nvs-desk[agents]`` ships ``state`` and ``nvspolicy``).

Checkpoints are read by the checkpoint formats that installed packages name under the
entry-point group ``nvs_desk.checkpoints``: objects with ``load(path, env) -> Agent`` and
``obs_mode(path) -> str`` (the observation mode the agent reads). ``nvs-desk[agents]`` adds
the format of ``nvs-train``'s checkpoints; this package imports none of them itself.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import importlib.util
import re
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import gymnasium as gym
import numpy as np

BUILTIN_AGENTS = ("expert", "random")
_FACTORY = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")
PRETRAINED = "pretrained:"
PRETRAINED_GROUP = "nvs_desk.pretrained"  # entry points: name -> the path of a shipped checkpoint
CHECKPOINT_GROUP = "nvs_desk.checkpoints"  # entry points: name -> a format with load(path, env) and obs_mode(path)


def pretrained_path(spec: str) -> Path:
    """The file of a ``pretrained:NAME`` spec (ValueError for an unknown name, FileNotFoundError
    where the named file is missing from the installation)."""
    name = spec[len(PRETRAINED):]
    found = {ep.name: ep for ep in importlib.metadata.entry_points(group=PRETRAINED_GROUP)}
    if name not in found:
        raise ValueError(f"unknown pretrained agent {name!r}; installed: {', '.join(sorted(found)) or 'none'}"
                         + ("" if found else f" ({_INSTALL_AGENTS})"))
    path = Path(str(found[name].load()))
    if not path.is_file():
        raise FileNotFoundError(f"the pretrained checkpoint {name!r} is missing from the installation ({path}); "
                                "reinstall nvs-desk")
    return path


@runtime_checkable
class Agent(Protocol):
    """What the runner drives: ``reset()`` per subtask, ``act(obs) -> (7,) action``."""

    def reset(self) -> None: ...

    def act(self, obs: Mapping[str, Any]) -> np.ndarray: ...


@runtime_checkable
class BatchAgent(Protocol):
    """Acts for several envs at once; slot ``i`` is env ``i`` of the worker and has its own memory."""

    def seed(self, slot: int, seed: int) -> None:
        """Start a new chain (or episode) in ``slot``, seeded by ``seed``."""
        ...

    def reset(self, slot: int) -> None:
        """Forget ``slot``'s memory (a new subtask)."""
        ...

    def act_batch(self, slots: Sequence[int], obs: Sequence[Mapping[str, Any]]) -> Sequence[Any]:
        """One action per listed slot, for that slot's observation; an exception in an action's
        place fails only that slot's chain."""
        ...


class SlotAgents:
    """The :class:`BatchAgent` of agents that act alone: one per slot, made per chain, called in turn."""

    def __init__(self, make: Callable[[gym.Env, int], Agent], envs: Sequence[gym.Env]) -> None:
        self.make, self.envs = make, list(envs)
        self.agents: list[Agent | None] = [None] * len(self.envs)

    def seed(self, slot: int, seed: int) -> None:
        self.agents[slot] = self.make(self.envs[slot], seed)

    def reset(self, slot: int) -> None:
        self._agent(slot).reset()

    def act_batch(self, slots: Sequence[int], obs: Sequence[Mapping[str, Any]]) -> list[Any]:
        out: list[Any] = []
        for s, o in zip(slots, obs):
            try:
                out.append(self._agent(s).act(o))
            except Exception as exc:  # noqa: BLE001 - one agent's fault fails its own chain only
                out.append(exc)
        return out

    def _agent(self, slot: int) -> Agent:
        agent = self.agents[slot]
        if agent is None:
            raise RuntimeError(f"slot {slot} has no agent: seed it first")
        return agent


class CallableAgent:
    """Adapts ``fn(obs) -> action`` (and an optional ``reset_fn()``) to the protocol."""

    def __init__(self, fn: Callable[[Mapping[str, Any]], Any], reset_fn: Callable[[], None] | None = None) -> None:
        self.fn, self.reset_fn = fn, reset_fn

    def reset(self) -> None:
        if self.reset_fn is not None:
            self.reset_fn()

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        return np.asarray(self.fn(obs))


class SB3Agent:
    """Adapts a Stable-Baselines3 model: ``model.predict`` on the observation without the instruction.

    SB3 has no text spaces, so the model sees the other keys only (train it on a single task or
    with the instruction embedded by a wrapper). Recurrent models get their state carried within
    a subtask and cleared by ``reset()``.
    """

    def __init__(self, model: Any, deterministic: bool = True) -> None:
        self.model, self.deterministic = model, deterministic
        self._state: Any = None
        self._start = True

    def reset(self) -> None:
        self._state, self._start = None, True

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        plain = {k: v for k, v in obs.items() if k != "instruction"}
        action, self._state = self.model.predict(plain, state=self._state, episode_start=np.array([self._start]),
                                                 deterministic=self.deterministic)
        self._start = False
        return np.asarray(action)


class RandomAgent:
    """Uniform random actions in a Box, from a seeded generator (re-seeded per chain by the runner)."""

    def __init__(self, action_space: gym.spaces.Box, seed: int = 0) -> None:
        if not isinstance(action_space, gym.spaces.Box):
            raise ValueError(f"RandomAgent needs a Box action space, got {action_space}")
        self.low = np.asarray(action_space.low, dtype=np.float64)
        self.high = np.asarray(action_space.high, dtype=np.float64)
        self.seed(seed)

    def seed(self, seed: int) -> None:
        self.rng = np.random.Generator(np.random.PCG64(seed))

    def reset(self) -> None:
        pass

    def act(self, obs: Mapping[str, Any]) -> np.ndarray:
        return self.rng.uniform(self.low, self.high)


def check_agent_spec(spec: str) -> str:
    """Validate an agent spec without loading it (in the main process, before workers start)."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"agent spec must be a non-empty string, got {spec!r}")
    if spec.startswith(PRETRAINED):
        pretrained_path(spec)
        _formats()
        return spec
    if spec in BUILTIN_AGENTS or _FACTORY.match(spec):
        return spec
    if Path(spec).exists():
        _formats()
        return spec
    if any(c in spec for c in "/\\") or Path(spec).suffix:
        raise FileNotFoundError(f"agent checkpoint {spec!r} does not exist")
    raise ValueError(f"unknown agent {spec!r}; valid: {', '.join(BUILTIN_AGENTS)}, a checkpoint path, "
                     "'pretrained:NAME' or 'package.module:factory'")


_INSTALL_AGENTS = "install them with: pip install 'nvs-desk[agents]'"


def _formats() -> list[importlib.metadata.EntryPoint]:
    """The installed checkpoint formats, by name (ImportError if none: found without importing them)."""
    found = sorted(importlib.metadata.entry_points(group=CHECKPOINT_GROUP), key=lambda ep: ep.name)
    if not found:
        raise ImportError(f"no checkpoint format is installed (entry points {CHECKPOINT_GROUP}); {_INSTALL_AGENTS}")
    return found


def _with_format(path: str, use: Callable[[Any], Any]) -> Any:
    """``use(format)`` with the first installed format that reads ``path`` (several: tried in name order)."""
    errors: list[tuple[str, Exception]] = []
    for ep in _formats():
        try:
            fmt = ep.load()
        except ImportError as exc:
            errors.append((ep.name, ImportError(f"checkpoint format {ep.name!r} cannot load ({exc}); "
                                                f"{_INSTALL_AGENTS}")))
            continue
        try:
            return use(fmt)
        except Exception as exc:  # noqa: BLE001 - the next format may read it; all failures are reported
            errors.append((ep.name, exc))
    if len(errors) == 1:
        raise errors[0][1]
    raise ValueError(f"no installed checkpoint format reads {path}: "
                     + "; ".join(f"{name}: {exc}" for name, exc in errors))


def load_checkpoint_agent(path: str, env: gym.Env) -> Agent:
    """The agent of checkpoint ``path`` (see the module docstring)."""
    return _with_format(path, lambda fmt: fmt.load(path, env))


def checkpoint_file(spec: str) -> Path | None:
    """The checkpoint file an agent spec names (``pretrained:NAME``'s installed file, or a path
    that exists); None for the built-in and factory agents."""
    if spec.startswith(PRETRAINED):
        return pretrained_path(spec)
    if spec in BUILTIN_AGENTS or _FACTORY.match(spec) or not Path(spec).exists():
        return None
    return Path(spec)


def default_obs_mode(spec: str) -> str:
    """The observation mode an agent reads: ``state`` for the built-ins and for checkpoints of
    state models, ``rgb`` for the rest (a factory's agent may read anything)."""
    if spec in BUILTIN_AGENTS:
        return "state"
    path = checkpoint_file(spec)
    if path is not None:
        return str(_with_format(str(path), lambda fmt: fmt.obs_mode(str(path))))
    return "rgb"


def _import_factory(spec: str) -> Callable[[gym.Env, int], Agent]:
    module, name = spec.split(":")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot import agent factory {spec!r}: {exc}") from exc


class AgentSource:
    """Makes the agent of each chain inside a worker from a spec (see the module docstring).

    Built-in and factory agents are made afresh for every chain with the chain's seed; a
    checkpoint is loaded once and re-seeded per chain if it has a ``seed`` method. ``env`` is
    the env single agents act in; :meth:`batch` serves several.
    """

    def __init__(self, spec: str, env: gym.Env) -> None:
        self.spec, self.env = check_agent_spec(spec), env
        self._loaded: Agent | None = None
        self._factory: Callable[[gym.Env, int], Agent] | None = None
        if spec == "expert":
            self._expert_cls()  # import now, so a missing expert fails at start, not per chain
        elif spec.startswith(PRETRAINED):
            self._loaded = load_checkpoint_agent(str(pretrained_path(spec)), env)
        elif _FACTORY.match(spec):
            self._factory = _import_factory(spec)
        elif spec != "random":
            self._loaded = load_checkpoint_agent(spec, env)

    @staticmethod
    def _expert_cls() -> type:
        from nvs_envs.experts import ExpertAgent

        return ExpertAgent

    def for_chain(self, seed: int, env: gym.Env | None = None) -> Agent:
        """The agent to run one chain in ``env`` (default: the source's env) with, seeded by ``seed``."""
        env = self.env if env is None else env
        if self.spec == "random":
            return RandomAgent(env.action_space, seed)
        if self.spec == "expert":
            return self._expert_cls()(env.unwrapped, seed=seed)
        if self._factory is not None:
            return self._factory(env, seed)
        if env is not self.env:
            raise ValueError(f"the agent of {self.spec} was loaded for one env and cannot act in another")
        if callable(getattr(self._loaded, "seed", None)):
            self._loaded.seed(seed)
        return self._loaded

    def batch(self, envs: Sequence[gym.Env]) -> BatchAgent:
        """The agent of slots ``0..len(envs)-1``: the loaded agent's own ``batched(envs)`` when it has
        one, else one agent per slot (ValueError for a loaded agent that can only act alone)."""
        batched = getattr(self._loaded, "batched", None)
        if callable(batched):
            return batched(list(envs))
        if self._loaded is not None and (len(envs) > 1 or envs[0] is not self.env):
            raise ValueError(f"the agent of {self.spec} cannot act for several envs at once (it has no "
                             "batched(envs) method); evaluate it with batch 1")
        return SlotAgents(lambda env, seed: self.for_chain(seed, env), envs)
