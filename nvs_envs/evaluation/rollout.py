"""Chains in envs with an agent: the records of :mod:`nvs_envs.evaluation.results`.

The env is reset once per chain; the agent is reset at each subtask, gets the subtask's
instruction and has ``ep_len`` steps; the chain stops at the first failure. Agent and env
faults end the chain as failed with a reason instead of ending the run. A worker steps one
env or several together (:func:`run_lockstep`, one batched agent call per step); a chain's
record is the same either way.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from nvs_envs.evaluation.agents import AgentSource, BatchAgent
from nvs_envs.evaluation.chain_env import DeskChainEnv
from nvs_envs.evaluation.config import EvalConfig, chain_seed
from nvs_envs.evaluation.sequences import Chain
from nvs_envs.evaluation.video import ChainVideo

MAX_REASON = 300  # characters of an exception message kept in a record
GROUP_ROUNDS = 2  # a worker's job holds up to this many rounds of its batch: slots refill within a job


def check_batch(batch: int) -> None:
    """A worker's number of envs stepped together: >= 1."""
    if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
        raise ValueError(f"batch must be an integer >= 1, got {batch!r}")


def job_groups(items: Sequence[Any], batch: int, workers: int) -> list[tuple[Any, ...]]:
    """``items`` cut into the jobs of workers that step ``batch`` envs: one item each with batch 1,
    else up to GROUP_ROUNDS * batch consecutive items, fewer where that keeps every worker busy."""
    size = 1 if batch == 1 else max(1, min(GROUP_ROUNDS * batch, -(-len(items) // max(1, workers))))
    return [tuple(items[i:i + size]) for i in range(0, len(items), size)]


def fault_reason(kind: str, exc: BaseException) -> str:
    """A record's failure reason for ``exc``: ``kind: ExceptionType: message``, cut to MAX_REASON."""
    return f"{kind}: {type(exc).__name__}: {exc}"[:MAX_REASON]


def check_action(action: Any, shape: tuple[int, ...]) -> tuple[np.ndarray | None, str | None]:
    """The action as a float array, or the reason it is unusable."""
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        return None, fault_reason("agent_bad_action", exc)
    if arr.shape != shape:
        return None, f"agent_bad_shape: got {arr.shape}, expected {shape}"
    if not np.all(np.isfinite(arr)):
        return None, "agent_nan: the action holds NaN or inf"
    return arr, None


def make_env(config: EvalConfig, render: bool = False) -> gym.Env:
    """The chain env of ``config`` under its wrappers (``render``: able to render video frames)."""
    env: gym.Env = DeskChainEnv(scene=config.scene, obs_mode=config.obs_mode, phrasing=config.phrasing,
                                ep_len=config.ep_len, render_mode="rgb_array" if render else None)
    for wrapper in config.wrappers:
        env = wrapper.build(env)
    return env


def video_for(chain: Chain, video_dir: str | None, video_k: int) -> ChainVideo | None:
    """The video of ``chain`` when chains 0..video_k-1 are recorded into ``video_dir``, else None."""
    if video_dir is None or chain.index >= video_k:
        return None
    return ChainVideo(Path(video_dir) / f"chain_{chain.index:04d}.mp4")


class Episode(Protocol):
    """One chain (or one per-task start) as :func:`run_lockstep` drives it."""

    seed: int  # the agent's seed for it
    obs: Mapping[str, Any]  # the observation the agent acts on next
    new_subtask: bool  # the agent is reset before its next action
    done: bool
    record: dict[str, Any]

    def fail(self, reason: str) -> None:
        """End it as failed with ``reason`` (an agent or env fault)."""
        ...

    def step(self, action: Any) -> None:
        """Send the agent's action (checked here) to the env and update the record."""
        ...


class ChainEpisode:
    """One chain in one env: the env is reset once, the agent at each subtask, and the chain
    stops at the first failure (see the module docstring)."""

    def __init__(self, env: gym.Env, chain: Chain, config: EvalConfig, video: ChainVideo | None = None) -> None:
        self.env, self.chain, self.video = env, chain, video
        self.seed = chain_seed(config.seed, chain.index)
        self.record: dict[str, Any] = {"chain": chain.index, "state_index": chain.state_index,
                                       "tasks": list(chain.tasks), "length": 0, "steps": [], "reason": None}
        self.obs, _ = env.reset(seed=self.seed, options={"chain": chain})
        self.steps, self.new_subtask, self.done = 0, True, False
        if video is not None:
            video.add(env.unwrapped.render(), f"chain {chain.index}  task 1/{len(chain.tasks)}",
                      self.obs["instruction"])

    def fail(self, reason: str) -> None:
        self.record["steps"].append(self.steps)
        self.record["reason"] = reason
        self._end()

    def _end(self) -> None:
        self.done = True
        if self.video is not None:
            self.video.close()

    def step(self, action: Any) -> None:
        action, reason = check_action(action, self.env.action_space.shape)
        if reason is not None:
            return self.fail(reason)
        instruction = self.obs["instruction"]
        try:
            self.obs, _, terminated, truncated, info = self.env.step(action)
        except Exception as exc:  # noqa: BLE001 - e.g. a wrapper failing on this state
            return self.fail(fault_reason("env_error", exc))
        self.steps += 1
        self.new_subtask = bool(info["subtask_success"])
        if self.video is not None:
            colour = (0, 255, 0) if self.new_subtask else (255, 80, 80) if truncated else (255, 255, 255)
            k = min(info["completed"] + (not self.new_subtask), len(self.chain.tasks))
            self.video.add(self.env.unwrapped.render(),
                           f"chain {self.chain.index}  task {k}/{len(self.chain.tasks)}  step {self.steps}",
                           instruction, colour)
        if self.new_subtask:
            self.record["length"] += 1
            self.record["steps"].append(self.steps)
            self.steps = 0
        if terminated:
            self._end()
        elif truncated:
            self.fail("timeout")


def run_lockstep(envs: Sequence[gym.Env], agent: BatchAgent, jobs: Sequence[Any],
                 start: Callable[[gym.Env, Any], Episode]) -> list[dict[str, Any]]:
    """Run ``jobs`` in the envs, each env (slot) taking the next job when its episode ends, with one
    ``agent.act_batch`` call per step for every running episode; the records in job order.

    An episode's record does not depend on which slot runs it or on what runs beside it. Agent
    faults fail the episodes they touch: a failing ``seed`` or ``reset``, or an exception returned
    in an action's place, its own slot's; a failing ``act_batch`` every episode of that call.
    """
    queue = deque(enumerate(jobs))
    records: list[dict[str, Any] | None] = [None] * len(jobs)
    running: dict[int, tuple[int, Episode]] = {}

    def fill(slot: int) -> None:
        while queue:
            k, job = queue.popleft()
            episode = start(envs[slot], job)
            try:
                agent.seed(slot, episode.seed)
            except Exception as exc:  # noqa: BLE001 - a broken agent fails its episode, not the run
                episode.fail(fault_reason("agent_error", exc))
                records[k] = episode.record
                continue
            running[slot] = (k, episode)
            return

    for slot in range(min(len(envs), len(jobs))):
        fill(slot)
    while running:
        acting = []
        for slot, (_, episode) in sorted(running.items()):
            if episode.new_subtask:
                try:
                    agent.reset(slot)
                except Exception as exc:  # noqa: BLE001
                    episode.fail(fault_reason("agent_error", exc))
                    continue
            acting.append(slot)
        if acting:
            try:
                actions = list(agent.act_batch(acting, [running[s][1].obs for s in acting]))
                if len(actions) != len(acting):
                    raise ValueError(f"act_batch gave {len(actions)} actions for {len(acting)} slots")
            except Exception as exc:  # noqa: BLE001
                for slot in acting:
                    running[slot][1].fail(fault_reason("agent_error", exc))
            else:
                for slot, action in zip(acting, actions):
                    if isinstance(action, BaseException):
                        running[slot][1].fail(fault_reason("agent_error", action))
                    else:
                        running[slot][1].step(action)
        for slot in sorted(running):
            k, episode = running[slot]
            if episode.done:
                records[k] = episode.record
                del running[slot]
                fill(slot)
    missing = [k for k, r in enumerate(records) if r is None]
    if missing:
        raise RuntimeError(f"jobs {missing} ended without a record")
    return records  # type: ignore[return-value]


def run_chain(env: gym.Env, source: AgentSource, chain: Chain, config: EvalConfig,
              video: ChainVideo | None = None) -> dict[str, Any]:
    """Run one chain; the record of :mod:`nvs_envs.evaluation.results`. Agent faults end it as failed."""
    return run_lockstep([env], source.batch([env]), [chain], lambda e, c: ChainEpisode(e, c, config, video))[0]
