"""The long-horizon evaluation: chains run in worker processes, results that survive a kill.

Everything random in a chain (placement, phrasings, a stochastic agent) is seeded by
:func:`~nvs_envs.evaluation.config.chain_seed` of (run seed, chain index), so results do not
depend on the number of workers or on the order in which chains finish.

Chains run on a :mod:`nvs_envs.pool` of workers that build their env, renderer and agent
once; a chain whose worker dies is rerun, one that kills its worker MAX_CHAIN_DEATHS times is
recorded as failed (``worker_died``). Finished chains come back in chain order, each appended
to ``<out>/chains.jsonl`` and flushed at once; a resumed run skips those chains.
The config, rollout and store live in their own modules; their public names are importable
from here too.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from tqdm import tqdm

from nvs_envs.evaluation.agents import AgentSource, check_agent_spec
from nvs_envs.evaluation.config import (
    NVS_WRAPPER, PHRASINGS, RESULTS_VERSION, EvalConfig, WrapperSpec, chain_seed, check_run_fields, check_workers,
)
from nvs_envs.evaluation.results import plot_results, summarize
from nvs_envs.evaluation.rollout import (
    ChainEpisode, check_batch, job_groups, make_env, run_chain, run_lockstep, video_for,
)
from nvs_envs.evaluation.sequences import Chain, sample_chains
from nvs_envs.evaluation.store import (
    MemoryStore, ResultStore, check_stored_config, load_records, repair_tail, result_versions,
)
from nvs_envs.pool import Backend, WorkerSpec, make_pool, single_thread_workers

__all__ = [
    "NVS_WRAPPER", "PHRASINGS", "RESULTS_VERSION", "EvalConfig", "ResultStore", "WrapperSpec", "chain_seed",
    "check_run_fields", "check_stored_config", "evaluate", "load_records", "make_env", "repair_tail",
    "result_versions", "run_chain", "single_thread_workers",
]

MAX_CHAIN_DEATHS = 2  # a chain that kills its worker this often is recorded as failed ("worker_died")


class ChainWorker:
    """Runs groups of chains of one config, ``batch`` envs stepped together: the envs (with a
    renderer for videos) and the agent are built once."""

    def __init__(self, config: EvalConfig, video_dir: str | None, video_k: int, batch: int = 1) -> None:
        self.config, self.video_dir, self.video_k = config, video_dir, video_k
        self.envs = [make_env(config, render=video_k > 0) for _ in range(batch)]
        self.agent = AgentSource(config.agent, self.envs[0]).batch(self.envs)

    def __call__(self, group: Sequence[Chain]) -> list[dict[str, Any]]:
        return run_lockstep(self.envs, self.agent, group, lambda env, chain: ChainEpisode(
            env, chain, self.config, video_for(chain, self.video_dir, self.video_k)))

    def close(self) -> None:
        for env in self.envs:
            env.close()


def _died_records(group: Sequence[Chain], exitcode: int | None) -> list[dict[str, Any]]:
    how = "died" if exitcode is None else f"exited with code {exitcode}"
    return [{"chain": chain.index, "state_index": chain.state_index, "tasks": list(chain.tasks), "length": 0,
             "steps": [0], "reason": f"worker_died: the worker running it {how}, {MAX_CHAIN_DEATHS} times"}
            for chain in group]


def _postfix(records: Iterable[Mapping[str, Any]]) -> str:
    summary = summarize(records)
    return "SR " + "/".join(f"{100 * s:.0f}" for s in summary["sr"]) + f"% len {summary['avg_len']:.2f}"


# ----------------------------------------------------------------- the evaluation
def evaluate(config: EvalConfig, out: str | Path | None = None, *, workers: int = 1, resume: bool = False,
             video: int = 0, progress: bool = True, backend: Backend = Backend(), batch: int = 1) -> dict[str, Any]:
    """Run (or finish) the evaluation of ``config``; the results dict (also ``<out>/results.json``).

    ``workers=0`` runs in this process (no protection against a crash); ``workers>=1`` spawns
    that many processes, or Ray actors with ``backend=Backend("ray", address)``. ``batch=B``
    steps B envs together in each worker, with one agent call per step for all of them (a
    learned agent's batched forward pass); a worker then takes a few rounds of B chains as one
    job, and a job whose worker dies is rerun whole. ``video=K`` records
    ``<out>/videos/chain_XXXX.mp4`` for chains 0..K-1.
    """
    check_workers(workers, backend)
    check_batch(batch)
    if int(video) < 0:
        raise ValueError(f"video must be >= 0 chains, got {video}")
    if video and out is None:
        raise ValueError("videos need an output folder (out)")
    check_agent_spec(config.agent)
    chains = sample_chains(config.num_chains)
    config_json = config.to_json()
    store: ResultStore | MemoryStore = ResultStore(out, config_json, resume) if out is not None else MemoryStore()
    video_dir = str(Path(out) / "videos") if video else None
    todo = [c for c in chains if c.index not in store.records]
    bar = tqdm(total=len(chains), initial=len(chains) - len(todo), desc=f"chains ({config.agent}, {config.scene})",
               unit="chain", disable=not progress, dynamic_ncols=True)
    if store.records:
        bar.set_postfix_str(_postfix(store.records.values()))

    def on_record(record: dict[str, Any]) -> None:
        store.add(record)
        bar.update(1)
        bar.set_postfix_str(_postfix(store.records.values()))

    start = time.perf_counter()
    try:
        spec = WorkerSpec(ChainWorker, (config, video_dir, int(video), int(batch)))
        with make_pool(spec, int(workers), backend, in_process=workers == 0, max_deaths=MAX_CHAIN_DEATHS,
                       on_lost=_died_records,
                       label=lambda group: "chain" + ("s " if len(group) > 1 else " ")
                       + ", ".join(str(c.index) for c in group)) as pool:
            for group in pool.map_ordered(job_groups(todo, batch, workers)):
                for record in group:
                    on_record(record)
    finally:
        bar.close()
        store.close()
    wall = time.perf_counter() - start
    results = {"config": config_json, "versions": result_versions(config.agent),
               **summarize(store.records.values()),
               "timing": {"backend": backend.name, "workers": int(workers), "batch": int(batch),
                          "chains_run": len(todo),
                          "wall_s": round(wall, 3),
                          "chains_per_minute": round(60 * len(todo) / wall, 2) if todo and wall > 0 else None}}
    if out is not None:
        Path(out, "results.json").write_text(json.dumps(results, indent=2) + "\n")
        plot_results(results, Path(out) / "results.png", title=f"{config.agent} on scene {config.scene}")
    return results
