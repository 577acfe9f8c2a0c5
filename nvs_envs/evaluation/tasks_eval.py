"""The per-task protocol: every task from N sampled starts, one instruction each, a success table.

A chain's average length compounds its tasks' successes (p + p^2 + ... + p^5), so an agent's
skills are best read task by task first. Start ``k`` of ``task`` is the language env's reset
for that task (a start where it is feasible) seeded by (run seed, task, k); the agent is reset,
gets the task's instruction in the chosen phrasing and has ``ep_len`` steps. Episodes stream to
``<out>/episodes.jsonl`` (``resume`` skips the finished ones), then ``tasks.json`` and
``tasks.png``.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.evaluation.agents import AgentSource, check_agent_spec
from nvs_envs.evaluation.config import WrapperSpec, check_run_fields, check_workers
from nvs_envs.evaluation.rollout import check_action, check_batch, fault_reason, job_groups, run_lockstep
from nvs_envs.evaluation.store import MemoryStore, ResultStore, result_versions
from nvs_envs.pool import Backend, WorkerSpec, make_pool
from nvs_envs.provenance import package_version
from nvs_envs.tasks import TASK_NAMES

TASKS_VERSION = 1


@dataclass(frozen=True)
class TaskEvalConfig:
    """What determines a per-task evaluation's results."""

    agent: str = "expert"
    starts: int = 20  # sampled starts per task
    scene: str = "D"
    ep_len: int = EP_LEN
    phrasing: str = "eval"
    obs_mode: str = "state"
    wrappers: tuple[WrapperSpec, ...] = ()
    seed: int = 0
    tasks: tuple[str, ...] = TASK_NAMES

    def __post_init__(self) -> None:
        check_run_fields(self)
        if int(self.starts) < 1:
            raise ValueError(f"starts must be >= 1, got {self.starts}")
        unknown = [t for t in self.tasks if t not in TASK_NAMES]
        if unknown or not self.tasks:
            raise ValueError(f"unknown task(s) {unknown or '(none given)'}; valid: {', '.join(TASK_NAMES)}")
        object.__setattr__(self, "tasks", tuple(self.tasks))

    def to_json(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out.update(wrappers=[w.to_json() for w in self.wrappers], tasks=list(self.tasks), protocol="tasks",
                   version=TASKS_VERSION, mujoco=package_version("mujoco"))
        return json.loads(json.dumps(out))


def start_seed(seed: int, task: str, k: int) -> int:
    """The seed of start ``k`` of ``task`` (for the env's reset and a stochastic agent)."""
    return int(np.random.SeedSequence([int(seed), TASK_NAMES.index(task), int(k)]).generate_state(1)[0])


def make_task_env(config: TaskEvalConfig) -> gym.Env:
    """The language env of the run's scene, phrasing and obs mode under the run's wrappers."""
    env: gym.Env = DeskEnv(scene=config.scene, obs_mode=config.obs_mode, phrasing=config.phrasing)
    for wrapper in config.wrappers:
        env = wrapper.build(env)
    return env


class TaskEpisode:
    """One start of one task: the record ``{"task", "start", "success", "steps", "reason"}``."""

    def __init__(self, env: gym.Env, task: str, k: int, config: TaskEvalConfig) -> None:
        self.env, self.ep_len = env, config.ep_len
        self.seed = start_seed(config.seed, task, k)
        self.record: dict[str, Any] = {"task": task, "start": k, "success": False, "steps": 0, "reason": None}
        self.obs, _ = env.reset(seed=self.seed, options={"task": task})
        self.new_subtask, self.done = True, False

    def fail(self, reason: str) -> None:
        self.record["reason"], self.done = reason, True

    def step(self, action: Any) -> None:
        self.new_subtask = False
        action, reason = check_action(action, self.env.action_space.shape)
        if reason is not None:
            return self.fail(reason)
        try:
            self.obs, _, _, _, info = self.env.step(action)
        except Exception as exc:  # noqa: BLE001
            return self.fail(fault_reason("env_error", exc))
        self.record["steps"] += 1
        if info["is_success"]:
            self.record["success"], self.done = True, True
        elif self.record["steps"] >= self.ep_len:
            self.fail("timeout")


def run_episode(env: gym.Env, source: AgentSource, task: str, k: int, config: TaskEvalConfig) -> dict[str, Any]:
    """One start of one task (see :class:`TaskEpisode`); agent faults fail it."""
    return run_lockstep([env], source.batch([env]), [(task, k)],
                        lambda e, job: TaskEpisode(e, job[0], job[1], config))[0]


class TaskWorker:
    """Runs groups of episodes ``(task, start)`` of one config, ``batch`` envs stepped together:
    the envs and the agent are built once."""

    def __init__(self, config: TaskEvalConfig, batch: int = 1) -> None:
        self.config = config
        self.envs = [make_task_env(config) for _ in range(batch)]
        self.agent = AgentSource(config.agent, self.envs[0]).batch(self.envs)

    def __call__(self, group: Sequence[tuple[str, int]]) -> list[dict[str, Any]]:
        return run_lockstep(self.envs, self.agent, group, lambda e, job: TaskEpisode(e, job[0], job[1], self.config))

    def close(self) -> None:
        for env in self.envs:
            env.close()


def episode_key(record: Mapping[str, Any]) -> tuple[str, int]:
    """An episode record's key: (task, start)."""
    return record["task"], int(record["start"])


def summarize_tasks(records: Mapping[tuple[str, int], Mapping[str, Any]], tasks: tuple[str, ...]) -> dict[str, Any]:
    """Per-task successes, starts and rate, the mean over tasks and the mean steps of successes."""
    per_task = {}
    for task in tasks:
        recs = [r for (t, _), r in records.items() if t == task]
        wins = [r for r in recs if r["success"]]
        per_task[task] = {"successes": len(wins), "starts": len(recs), "rate": len(wins) / len(recs) if recs else 0.0,
                          "mean_steps": float(np.mean([r["steps"] for r in wins])) if wins else None}
    rates = [e["rate"] for e in per_task.values()]
    return {"per_task": per_task, "mean_rate": float(np.mean(rates)) if rates else 0.0,
            "episodes": len(records)}


def format_tasks_table(summary: Mapping[str, Any], title: str = "") -> str:
    """Markdown table: task, successes / starts, rate."""
    lines = [title] if title else []
    lines += ["| task | success | rate |", "|---|---|---|"]
    for task, e in summary["per_task"].items():
        lines.append(f"| {task} | {e['successes']}/{e['starts']} | {100 * e['rate']:.0f}% |")
    lines.append(f"| **mean over tasks** | | **{100 * summary['mean_rate']:.1f}%** |")
    return "\n".join(lines)


def plot_tasks(summary: Mapping[str, Any], path: str | Path, title: str = "") -> None:
    """PNG of each task's success rate, sorted, with the mean over tasks."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    items = sorted(summary["per_task"].items(), key=lambda kv: -kv[1]["rate"])
    fig, ax = plt.subplots(figsize=(8, 0.22 * len(items) + 1.5))
    ax.barh(range(len(items)), [100 * e["rate"] for _, e in items], color="tab:green")
    ax.set_yticks(range(len(items)), [f"{t} ({e['successes']}/{e['starts']})" for t, e in items], fontsize=7)
    ax.invert_yaxis()
    ax.axvline(100 * summary["mean_rate"], color="k", ls="--", lw=1)
    ax.set(xlabel="success rate (%)", xlim=(0, 100),
           title=title or f"per-task success, mean {100 * summary['mean_rate']:.1f}%")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def evaluate_tasks(config: TaskEvalConfig, out: str | Path | None = None, *, workers: int = 1, resume: bool = False,
                   progress: bool = True, backend: Backend = Backend(), batch: int = 1) -> dict[str, Any]:
    """Run (or finish) the per-task evaluation of ``config``; the results dict (also ``<out>/tasks.json``).

    ``workers=0`` runs in this process, ``workers>=1`` on that many processes or, with
    ``backend``, Ray actors; ``batch`` envs per worker step together, with one agent call per
    step for all of them (the records and ``episodes.jsonl`` depend on none of these)."""
    check_workers(workers, backend)
    check_batch(batch)
    check_agent_spec(config.agent)
    config_json = config.to_json()
    store = (ResultStore(out, config_json, resume, name="episodes.jsonl", key=episode_key) if out is not None
             else MemoryStore(episode_key))
    records = store.records
    jobs = [(t, k) for t in config.tasks for k in range(config.starts) if (t, k) not in records]
    pool = make_pool(WorkerSpec(TaskWorker, (config, int(batch))), int(workers), backend, in_process=workers == 0,
                     label=lambda group: ("starts " if len(group) > 1 else "start ")
                     + ", ".join(f"{k} of {t}" for t, k in group))
    bar = tqdm(total=len(config.tasks) * config.starts, initial=len(records), unit="ep", disable=not progress,
               desc=f"tasks ({config.agent}, {config.scene})", dynamic_ncols=True)
    start = time.perf_counter()
    try:
        for group in pool.map_ordered(job_groups(jobs, batch, workers)):
            for rec in group:
                store.add(rec)
                bar.update(1)
            bar.set_postfix_str(f"mean {100 * np.mean([r['success'] for r in records.values()]):.0f}%")
    finally:
        pool.close()
        bar.close()
        store.close()
    wall = time.perf_counter() - start
    results = {"config": config_json, "versions": result_versions(config.agent),
               **summarize_tasks(records, config.tasks),
               "timing": {"backend": backend.name, "workers": int(workers), "batch": int(batch),
                          "episodes_run": len(jobs), "wall_s": round(wall, 3)}}
    if out is not None:
        out = Path(out)
        (out / "tasks.json").write_text(json.dumps(results, indent=2) + "\n")
        plot_tasks(results, out / "tasks.png", title=f"{config.agent} on scene {config.scene} ({config.phrasing})\n"
                   f"{config.starts} starts per task: mean {100 * results['mean_rate']:.1f}%")
    return results
