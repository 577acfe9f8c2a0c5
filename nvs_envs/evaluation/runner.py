"""The long-horizon evaluation: chains run in worker processes, results that survive a kill.

Everything random in a chain (placement, phrasings, a stochastic agent) is seeded by
:func:`~nvs_envs.evaluation.config.chain_seed` of (run seed, chain index), so results do not
depend on the number of workers or on the order in which chains finish.

Workers are ``spawn``-ed processes that build their env, renderer and agent themselves and run
the chains the main process hands them one at a time; the main process therefore always knows
which chain each worker holds, and reruns it when the worker dies. Each finished chain is
appended to ``<out>/chains.jsonl`` and flushed at once; a resumed run skips those chains.
The config, rollout and store live in their own modules; their public names are importable
from here too.
"""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

from tqdm import tqdm

from nvs_envs.evaluation.agents import AgentSource, check_agent_spec
from nvs_envs.evaluation.config import (
    NVS_WRAPPER, PHRASINGS, RESULTS_VERSION, EvalConfig, WrapperSpec, chain_seed, check_run_fields,
)
from nvs_envs.evaluation.results import plot_results, summarize
from nvs_envs.evaluation.rollout import make_env, run_chain, video_for
from nvs_envs.evaluation.sequences import Chain, sample_chains
from nvs_envs.evaluation.store import (
    MemoryStore, ResultStore, check_stored_config, load_records, repair_tail, result_versions,
)

__all__ = [
    "NVS_WRAPPER", "PHRASINGS", "RESULTS_VERSION", "EvalConfig", "ResultStore", "WrapperSpec", "chain_seed",
    "check_run_fields", "check_stored_config", "evaluate", "load_records", "make_env", "repair_tail",
    "result_versions", "run_chain", "single_thread_workers",
]

MAX_CHAIN_DEATHS = 2  # a chain that kills its worker this often is recorded as failed ("worker_died")
MAX_START_FAILURES = 3  # workers dying before they are ready: the set-up itself is broken


# ----------------------------------------------------------------- workers
def single_thread_workers() -> None:
    """One math-library thread per worker process (unless the user set their own): several
    multi-threaded workers on few cores thrash. Call before the agent first imports torch."""
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS", "LP_NUM_THREADS"):
        os.environ.setdefault(var, "1")


def _worker_main(config: EvalConfig, video_dir: str | None, video_k: int, conn: Connection) -> None:
    """A worker process: build env and agent, then run the chains the main process sends.

    Workers are the parallelism, so a learned agent's math libraries get one thread each
    (see :func:`single_thread_workers`).
    """
    single_thread_workers()
    try:
        env = make_env(config, render=video_k > 0)
        source = AgentSource(config.agent, env)
    except BaseException:  # noqa: BLE001 - reported to the main process, which raises it
        conn.send(("fatal", traceback.format_exc()))
        return
    conn.send(("ready", None))
    while True:
        try:
            chain = conn.recv()
        except EOFError:
            break
        if chain is None:
            break
        try:
            record = run_chain(env, source, chain, config, video_for(chain, video_dir, video_k))
        except BaseException:  # noqa: BLE001
            conn.send(("fatal", f"chain {chain.index}:\n{traceback.format_exc()}"))
            return
        conn.send(("done", record))
    env.close()


@dataclass
class _Worker:
    proc: mp.process.BaseProcess
    conn: Connection
    ready: bool = False
    chain: Chain | None = None


def _died_record(chain: Chain, exitcode: int | None) -> dict[str, Any]:
    return {"chain": chain.index, "state_index": chain.state_index, "tasks": list(chain.tasks), "length": 0,
            "steps": [0], "reason": f"worker_died: the worker running it exited with code {exitcode}, "
                                    f"{MAX_CHAIN_DEATHS} times"}


def _run_parallel(config: EvalConfig, todo: list[Chain], workers: int, video_dir: str | None, video_k: int,
                  on_record: Callable[[dict[str, Any]], None]) -> None:
    """Run ``todo`` on ``workers`` spawned processes, rerunning the chains of any that die."""
    ctx = mp.get_context("spawn")
    pending = deque(todo)
    deaths: Counter[int] = Counter()
    finished: set[int] = set()
    pool: list[_Worker] = []
    start_failures = 0

    def start() -> None:
        parent, child = ctx.Pipe()
        proc = ctx.Process(target=_worker_main, args=(config, video_dir, video_k, child), daemon=True)
        proc.start()
        child.close()
        pool.append(_Worker(proc, parent))

    def handle(w: _Worker, msg: tuple[str, Any]) -> None:
        kind, payload = msg
        if kind == "fatal":
            raise RuntimeError(f"an evaluation worker failed:\n{payload}")
        if kind == "ready":
            w.ready = True
        elif kind == "done":
            w.chain = None
            if payload["chain"] not in finished:
                finished.add(payload["chain"])
                on_record(payload)

    for _ in range(min(workers, len(todo))):
        start()
    try:
        while pending or any(w.chain is not None for w in pool):
            for w in pool:
                if w.ready and w.chain is None and pending:
                    w.chain = pending.popleft()
                    w.conn.send(w.chain)
            wait([w.conn for w in pool] + [w.proc.sentinel for w in pool], timeout=5.0)
            for w in list(pool):
                try:
                    while w.conn.poll():
                        handle(w, w.conn.recv())
                except (EOFError, OSError):
                    pass
                if w.proc.is_alive():
                    continue
                w.proc.join()
                pool.remove(w)
                w.conn.close()
                if not w.ready:
                    start_failures += 1
                    if start_failures >= MAX_START_FAILURES:
                        raise RuntimeError(f"{start_failures} evaluation workers died while starting "
                                           f"(last exit code {w.proc.exitcode})")
                if w.chain is not None and w.chain.index not in finished:
                    deaths[w.chain.index] += 1
                    if deaths[w.chain.index] >= MAX_CHAIN_DEATHS:
                        finished.add(w.chain.index)
                        on_record(_died_record(w.chain, w.proc.exitcode))
                    else:
                        pending.appendleft(w.chain)
                if pending and len(pool) < workers:
                    start()
    finally:
        for w in pool:
            try:
                w.conn.send(None)
            except (OSError, ValueError):
                pass
        for w in pool:
            w.proc.join(timeout=10)
            if w.proc.is_alive():
                w.proc.terminate()
                w.proc.join()
            w.conn.close()



def _postfix(records: Iterable[Mapping[str, Any]]) -> str:
    summary = summarize(records)
    return "SR " + "/".join(f"{100 * s:.0f}" for s in summary["sr"]) + f"% len {summary['avg_len']:.2f}"


# ----------------------------------------------------------------- the evaluation
def evaluate(config: EvalConfig, out: str | Path | None = None, *, workers: int = 1, resume: bool = False,
             video: int = 0, progress: bool = True) -> dict[str, Any]:
    """Run (or finish) the evaluation of ``config``; the results dict (also ``<out>/results.json``).

    ``workers=0`` runs in this process (no protection against a crash); ``workers>=1`` spawns
    that many processes. ``video=K`` records ``<out>/videos/chain_XXXX.mp4`` for chains 0..K-1.
    """
    if int(workers) < 0:
        raise ValueError(f"workers must be >= 0, got {workers}")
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
        if todo and workers == 0:
            env = make_env(config, render=video > 0)
            source = AgentSource(config.agent, env)
            try:
                for chain in todo:
                    on_record(run_chain(env, source, chain, config, video_for(chain, video_dir, video)))
            finally:
                env.close()
        elif todo:
            _run_parallel(config, todo, int(workers), video_dir, int(video), on_record)
    finally:
        bar.close()
        store.close()
    wall = time.perf_counter() - start
    results = {"config": config_json, "versions": result_versions(config.agent),
               **summarize(store.records.values()),
               "timing": {"workers": int(workers), "chains_run": len(todo), "wall_s": round(wall, 3),
                          "chains_per_minute": round(60 * len(todo) / wall, 2) if todo and wall > 0 else None}}
    if out is not None:
        Path(out, "results.json").write_text(json.dumps(results, indent=2) + "\n")
        plot_results(results, Path(out) / "results.png", title=f"{config.agent} on scene {config.scene}")
    return results
