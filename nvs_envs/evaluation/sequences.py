"""The fixed 1000 evaluation chains of the long-horizon protocol (spec section 5).

Chain ``i`` starts from initial state ``i % 192`` (so the chains spread evenly over the 192
states and any prefix of the list covers as many states as it can). The chains of one state
are drawn in turn from a generator seeded by ``(SEQUENCE_SEED, state index)``. A chain is
valid when every task has exactly one symbolic transition and the five categories differ
(which makes the tasks distinct too); each chain is drawn uniformly among the valid ones, the
distribution of drawing five distinct tasks until they are valid, but by counting the valid
chains and picking one by rank with a single ``Generator.integers`` draw (rejection would need
about 10^4 restarts per chain). PCG64 with integer draws gives the same numbers on every
numpy version and platform; :func:`chains_digest` pins the result.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from nvs_envs.tasks import TASK_NAMES, SymbolicState, apply, get_task, initial_states

NUM_CHAINS = 1000
CHAIN_LEN = 5
SEQUENCE_SEED = 20240605  # fixed forever: changing it changes every published number


@dataclass(frozen=True)
class Chain:
    """One evaluation chain: its index, start state (and its index in initial_states()) and tasks."""

    index: int
    state_index: int
    initial: SymbolicState
    tasks: tuple[str, ...]

    def states(self) -> list[SymbolicState]:
        """The symbolic states along the chain: the initial one, then one after each task."""
        out = [self.initial]
        for task in self.tasks:
            nxt = apply(task, out[-1])
            if nxt is None:
                raise ValueError(f"chain {self.index}: task {task!r} has no unique transition from {out[-1]}")
            out.append(nxt)
        return out

    def to_json(self) -> dict:
        """Plain-data form (index, state index, tasks) for result files."""
        return {"index": self.index, "state_index": self.state_index, "tasks": list(self.tasks)}


_CATEGORY = {t: get_task(t).category for t in TASK_NAMES}


_BY_KEY: dict[tuple, SymbolicState] = {}  # state of each key seen; the counting works on keys (cheap to hash)


def _key(state: SymbolicState) -> tuple:
    key = state.key()
    _BY_KEY.setdefault(key, state)
    return key


@lru_cache(maxsize=None)
def _step(task: str, key: tuple) -> tuple | None:
    """Key of :func:`apply` of ``task`` to the state of ``key`` (None: no unique transition), memoised."""
    nxt = apply(task, _BY_KEY[key])
    return None if nxt is None else _key(nxt)


@lru_cache(maxsize=None)
def _count(key: tuple, used: frozenset[int], remaining: int) -> int:
    """Number of valid ``remaining``-task continuations from state ``key`` avoiding categories ``used``."""
    if remaining == 0:
        return 1
    total = 0
    for task in TASK_NAMES:
        nxt = _step(task, key)
        if nxt is not None and _CATEGORY[task] not in used:
            total += _count(nxt, used | {_CATEGORY[task]}, remaining - 1)
    return total


def _draw_chain(state: SymbolicState, rng: np.random.Generator, length: int) -> tuple[str, ...]:
    """A chain of ``length`` tasks from ``state``, uniform over the valid ones (one integer draw)."""
    key = _key(state)
    total = _count(key, frozenset(), length)
    if total == 0:
        raise RuntimeError(f"no valid {length}-task chain exists from {state}")
    rank = int(rng.integers(total))
    tasks: list[str] = []
    used: frozenset[int] = frozenset()
    while len(tasks) < length:  # walk to the rank-th valid chain in TASK_NAMES order
        for task in TASK_NAMES:
            nxt = _step(task, key)
            if nxt is None or _CATEGORY[task] in used:
                continue
            n = _count(nxt, used | {_CATEGORY[task]}, length - len(tasks) - 1)
            if rank < n:
                tasks.append(task)
                key, used = nxt, used | {_CATEGORY[task]}
                break
            rank -= n
    return tuple(tasks)


def sample_chains(num_chains: int = NUM_CHAINS, seed: int = SEQUENCE_SEED, length: int = CHAIN_LEN) -> list[Chain]:
    """The first ``num_chains`` chains of the protocol (a prefix of the full list for the same seed)."""
    if not 1 <= num_chains <= NUM_CHAINS:
        raise ValueError(f"num_chains must be in 1..{NUM_CHAINS}, got {num_chains}")
    if not 1 <= length <= CHAIN_LEN:
        raise ValueError(f"length must be in 1..{CHAIN_LEN}, got {length}")
    return list(_chains(int(seed), int(length))[:num_chains])


@lru_cache(maxsize=4)
def _chains(seed: int, length: int) -> tuple[Chain, ...]:
    states = initial_states()
    n = len(states)
    per_state = [len(range(s, NUM_CHAINS, n)) for s in range(n)]
    drawn = {}
    for s, state in enumerate(states):
        rng = np.random.Generator(np.random.PCG64([seed, s]))
        drawn[s] = [_draw_chain(state, rng, length) for _ in range(per_state[s])]
    return tuple(Chain(i, i % n, states[i % n], drawn[i % n][i // n]) for i in range(NUM_CHAINS))


def chains_digest(chains: list[Chain]) -> str:
    """sha256 of the chains' (index, state index, tasks) as canonical JSON: a fingerprint for results."""
    text = json.dumps([c.to_json() for c in chains], sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()
