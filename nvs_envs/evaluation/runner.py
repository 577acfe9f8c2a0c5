"""The long-horizon evaluation: chains run in worker processes, results that survive a kill.

For each chain the env (:class:`~nvs_envs.evaluation.chain_env.DeskChainEnv` under the
configured wrappers) is reset once; the agent is reset at each subtask, gets the subtask's
instruction, and has ``ep_len`` steps; the chain stops at the first failure. Everything random
in a chain (placement, phrasings, a stochastic agent) is seeded by :func:`chain_seed` of
(run seed, chain index), so results do not depend on the number of workers or on the order in
which chains finish.

Workers are ``spawn``-ed processes that build their env, renderer and agent themselves and run
the chains the main process hands them one at a time; the main process therefore always knows
which chain each worker holds, and reruns it when the worker dies. Each finished chain is
appended to ``<out>/chains.jsonl`` and flushed at once; a resumed run skips those chains.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import multiprocessing as mp
import os
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import OBS_MODES
from nvs_envs.evaluation.agents import BUILTIN_AGENTS, AgentSource, check_agent_spec
from nvs_envs.evaluation.chain_env import DeskChainEnv
from nvs_envs.evaluation.eval_reset import SETTLE_STEPS
from nvs_envs.evaluation.results import plot_results, summarize
from nvs_envs.evaluation.sequences import NUM_CHAINS, SEQUENCE_SEED, Chain, chains_digest, sample_chains
from nvs_envs.evaluation.video import ChainVideo
from nvs_envs.provenance import package_version, versions
from nvs_envs.scene.variants import SCENES

RESULTS_VERSION = 1
PHRASINGS = ("eval", "train")
MAX_CHAIN_DEATHS = 2  # a chain that kills its worker this often is recorded as failed ("worker_died")
MAX_START_FAILURES = 3  # workers dying before they are ready: the set-up itself is broken
MAX_REASON = 300  # characters of an exception message kept in a record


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


def make_env(config: EvalConfig, render: bool = False) -> gym.Env:
    """The chain env of ``config`` under its wrappers (``render``: able to render video frames)."""
    env: gym.Env = DeskChainEnv(scene=config.scene, obs_mode=config.obs_mode, phrasing=config.phrasing,
                                ep_len=config.ep_len, render_mode="rgb_array" if render else None)
    for wrapper in config.wrappers:
        env = wrapper.build(env)
    return env


# ----------------------------------------------------------------- one chain
def _fault(kind: str, exc: BaseException) -> str:
    return f"{kind}: {type(exc).__name__}: {exc}"[:MAX_REASON]


def _check_action(action: Any, shape: tuple[int, ...]) -> tuple[np.ndarray | None, str | None]:
    """The action as a float array, or the reason it is unusable."""
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        return None, _fault("agent_bad_action", exc)
    if arr.shape != shape:
        return None, f"agent_bad_shape: got {arr.shape}, expected {shape}"
    if not np.all(np.isfinite(arr)):
        return None, "agent_nan: the action holds NaN or inf"
    return arr, None


def run_chain(env: gym.Env, source: AgentSource, chain: Chain, config: EvalConfig,
              video: ChainVideo | None = None) -> dict[str, Any]:
    """Run one chain; the record of :mod:`nvs_envs.evaluation.results`. Agent faults end it as failed."""
    seed = chain_seed(config.seed, chain.index)
    record: dict[str, Any] = {"chain": chain.index, "state_index": chain.state_index, "tasks": list(chain.tasks),
                              "length": 0, "steps": [], "reason": None}
    base = env.unwrapped
    obs, _ = env.reset(seed=seed, options={"chain": chain})
    steps, new_subtask = 0, True
    try:
        agent = source.for_chain(seed)
    except Exception as exc:  # noqa: BLE001 - a broken agent fails its chain, not the run
        record.update(reason=_fault("agent_error", exc), steps=[0])
        return record
    if video is not None:
        video.add(base.render(), f"chain {chain.index}  task 1/{len(chain.tasks)}", obs["instruction"])
    while True:
        reason = None
        try:
            if new_subtask:
                agent.reset()
            action = agent.act(obs)
        except Exception as exc:  # noqa: BLE001
            reason = _fault("agent_error", exc)
        else:
            action, reason = _check_action(action, env.action_space.shape)
        if reason is None:
            instruction = obs["instruction"]
            try:
                obs, _, terminated, truncated, info = env.step(action)
            except Exception as exc:  # noqa: BLE001 - e.g. a wrapper failing on this state
                reason = _fault("env_error", exc)
        if reason is not None:
            record["steps"].append(steps)
            record["reason"] = reason
            break
        steps += 1
        new_subtask = bool(info["subtask_success"])
        if video is not None:
            colour = (0, 255, 0) if new_subtask else (255, 80, 80) if truncated else (255, 255, 255)
            k = min(info["completed"] + (not new_subtask), len(chain.tasks))
            video.add(base.render(), f"chain {chain.index}  task {k}/{len(chain.tasks)}  step {steps}",
                      instruction, colour)
        if new_subtask:
            record["length"] += 1
            record["steps"].append(steps)
            steps = 0
        if terminated:
            break
        if truncated:
            record["steps"].append(steps)
            record["reason"] = "timeout"
            break
    if video is not None:
        video.close()
    return record


def _video_for(chain: Chain, video_dir: str | None, video_k: int) -> ChainVideo | None:
    if video_dir is None or chain.index >= video_k:
        return None
    return ChainVideo(Path(video_dir) / f"chain_{chain.index:04d}.mp4")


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
            record = run_chain(env, source, chain, config, _video_for(chain, video_dir, video_k))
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


# ----------------------------------------------------------------- result files
def repair_tail(path: Path) -> None:
    """Cut an unterminated last line (a kill mid-write) so that appends start on a fresh line."""
    if not path.exists():
        return
    data = path.read_bytes()
    if data and not data.endswith(b"\n"):
        with open(path, "r+b") as f:
            f.truncate(data.rfind(b"\n") + 1)


def check_stored_config(path: Path, config_json: Mapping[str, Any]) -> None:
    """ValueError naming each field where the config stored at ``path`` differs from ``config_json``."""
    stored = json.loads(path.read_text())
    if stored != dict(config_json):
        diff = sorted(k for k in set(stored) | set(config_json) if stored.get(k) != config_json.get(k))
        details = "; ".join(f"{k}: stored {stored.get(k)!r}, now {config_json.get(k)!r}" for k in diff)
        raise ValueError(f"{path.parent} holds results of another configuration ({details}); "
                         "use another output folder or the same options")


def result_versions(agent: str) -> dict[str, Any]:
    """The versions a run of ``agent`` records: torch too for a checkpoint or a user's factory."""
    return versions(*(("torch",) if agent not in BUILTIN_AGENTS else ()))


def load_records(path: str | Path, key: Callable[[dict[str, Any]], Any] = lambda r: int(r["chain"])
                 ) -> dict[Any, dict[str, Any]]:
    """Finished records in a JSONL file by ``key`` (default: chains by index); a line cut short by
    a kill (the last) is ignored, any other unreadable line is an error."""
    path = Path(path)
    if not path.exists():
        return {}
    text = path.read_text()
    lines = text.split("\n")
    records: dict[int, dict[str, Any]] = {}
    for n, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
        except json.JSONDecodeError as exc:
            if n == len(lines):  # the unterminated last line of a killed run
                break
            raise ValueError(f"{path}:{n} is not a chain record: {exc}") from exc
        records.setdefault(key(rec), rec)
    return records


class ResultStore:
    """``<out>/config.json`` and ``<out>/chains.jsonl``: one flushed line per finished chain."""

    def __init__(self, out: str | Path, config_json: Mapping[str, Any], resume: bool) -> None:
        self.out = Path(out)
        self.config_path, self.chains_path = self.out / "config.json", self.out / "chains.jsonl"
        if self.chains_path.exists() or self.config_path.exists():
            if not resume:
                raise FileExistsError(f"{self.out} already holds evaluation results; resume them with --resume "
                                      "(resume=True) or choose another output folder")
            if not self.config_path.exists():
                raise ValueError(f"{self.out} has chains.jsonl but no config.json: cannot check it is this "
                                 "configuration; use another output folder")
            check_stored_config(self.config_path, config_json)
        self.out.mkdir(parents=True, exist_ok=True)
        self.records = load_records(self.chains_path)
        repair_tail(self.chains_path)
        tmp = self.config_path.with_suffix(".json.tmp")
        tmp.write_text(json.dumps(dict(config_json), indent=2) + "\n")
        tmp.replace(self.config_path)
        self._file = open(self.chains_path, "a")

    def add(self, record: Mapping[str, Any]) -> None:
        if int(record["chain"]) in self.records:
            return
        self.records[int(record["chain"])] = dict(record)
        self._file.write(json.dumps(record, separators=(",", ":")) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        self._file.close()


class _MemoryStore:
    """Records kept in memory only (no output folder)."""

    def __init__(self) -> None:
        self.records: dict[int, dict[str, Any]] = {}

    def add(self, record: Mapping[str, Any]) -> None:
        self.records.setdefault(int(record["chain"]), dict(record))

    def close(self) -> None:
        pass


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
    store: ResultStore | _MemoryStore = ResultStore(out, config_json, resume) if out is not None else _MemoryStore()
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
                    on_record(run_chain(env, source, chain, config, _video_for(chain, video_dir, video)))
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
