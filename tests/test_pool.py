"""The worker pools: results in job order, dead workers replaced and their jobs rerun, clear errors.

The workers below are importable as ``test_pool:<name>`` so that spawned processes can build them.
Each run of a job is logged as a file ``<log>/<job>.<pid>.<n>`` so a test can count runs.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from nvs_envs.evaluation import EvalConfig, cli, evaluate
from nvs_envs.pool import Backend, InProcessPool, ProcessPool, WorkerDiedError, WorkerSpec, make_pool

TESTS = str(Path(__file__).parent)


class Squarer:
    """Squares jobs; jobs in ``die_once`` kill the process on their first run, those in ``die_always`` on every run."""

    def __init__(self, log: str, die_once: tuple[int, ...] = (), die_always: tuple[int, ...] = ()) -> None:
        self.log, self.die_once, self.die_always = Path(log), die_once, die_always

    def __call__(self, job: int) -> int:
        runs = len(list(self.log.glob(f"{job}.*")))
        (self.log / f"{job}.{os.getpid()}.{runs}").touch()
        if job in self.die_always or (job in self.die_once and runs == 0):
            os._exit(7)
        time.sleep(0.02 * (job % 4 == 0))  # later jobs often finish first
        return job * job


class Informer:
    """Returns what a worker process sees: its pid and thread setting; raises on a negative job,
    sleeps ``job - 100`` seconds on a job above 100."""

    def __call__(self, job: int) -> tuple[int, str | None]:
        if job < 0:
            raise FileNotFoundError(f"no job {job}")
        time.sleep(max(job - 100, 0))
        return os.getpid(), os.environ.get("OMP_NUM_THREADS")


def broken_worker() -> Informer:
    os._exit(5)


def runs_of(log: Path) -> dict[int, int]:
    counts: dict[int, int] = {}
    for f in log.iterdir():
        job = int(f.name.split(".")[0])
        counts[job] = counts.get(job, 0) + 1
    return counts


def test_results_come_in_job_order_whatever_the_workers(tmp_path):
    jobs = list(range(20))
    with InProcessPool(WorkerSpec(Squarer, (str(tmp_path),))) as pool:
        serial = list(pool.map_ordered(jobs))
    with ProcessPool(WorkerSpec(Squarer, (str(tmp_path),)), 3) as pool:
        parallel = list(pool.map_ordered(jobs))
        again = list(pool.map_ordered(iter([5, 1])))  # a pool serves several maps
    assert serial == parallel == [j * j for j in jobs] and again == [25, 1]


def test_a_job_that_kills_its_worker_is_rerun_once_and_nothing_is_lost(tmp_path):
    spec = WorkerSpec(Squarer, (str(tmp_path), (3, 8)))
    with ProcessPool(spec, 2) as pool:
        results = list(pool.map_ordered(range(12)))
    assert results == [j * j for j in range(12)]
    assert runs_of(tmp_path) == {j: 2 if j in (3, 8) else 1 for j in range(12)}


def test_a_job_that_always_kills_its_worker_ends_the_run_naming_it(tmp_path):
    spec = WorkerSpec(Squarer, (str(tmp_path), (), (4,)))
    with ProcessPool(spec, 2, label=lambda job: f"episode {job}") as pool:
        with pytest.raises(WorkerDiedError, match=r"episode 4 killed its worker process 3 times \(last exit code 7\)"):
            list(pool.map_ordered(range(8)))
    assert runs_of(tmp_path)[4] == 3
    with ProcessPool(spec, 2, max_deaths=2, on_lost=lambda job, code: ("lost", job, code)) as pool:
        results = list(pool.map_ordered(range(6)))
    assert results == [0, 1, 4, 9, ("lost", 4, 7), 25]


def test_worker_errors_and_set_up_failures_reach_the_caller(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    with ProcessPool(WorkerSpec(Informer), 2) as pool:
        (pid, threads), = pool.map_ordered([1])
        assert pid != os.getpid() and threads == "1"
        with pytest.raises(FileNotFoundError, match="no job -1") as err:
            list(pool.map_ordered([2, -1, 3]))
        assert "in __call__" in str(err.value.__cause__)  # the worker's traceback
    with ProcessPool(WorkerSpec(broken_worker), 2) as pool:
        with pytest.raises(RuntimeError, match="3 worker processes died while starting.*exit code 5"):
            list(pool.map_ordered(range(4)))


def _gone(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, IndexError):
        return True


def test_busy_workers_exit_when_the_parent_dies(tmp_path):
    script = ("import os, threading, time\nfrom nvs_envs.pool import ProcessPool, WorkerSpec\n"
              "from test_pool import Informer\npool = ProcessPool(WorkerSpec(Informer), 2)\n"
              "print(sorted({pid for pid, _ in pool.map_ordered(range(8))}), flush=True)\n"
              "threading.Thread(target=lambda: list(pool.map_ordered([160, 160])), daemon=True).start()\n"
              "time.sleep(2)\nos._exit(0)\n")  # the workers are a minute into their jobs
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")])}
    with open(tmp_path / "pids", "w") as out:  # a file: waiting for a pipe would wait for the workers too
        subprocess.run([sys.executable, "-c", script], env=env, stdout=out, timeout=120, check=True)
    pids = [int(p) for p in (tmp_path / "pids").read_text().strip().strip("[]").split(",")]
    deadline = time.time() + 10
    while time.time() < deadline and not all(_gone(p) for p in pids):
        time.sleep(0.1)
    assert all(_gone(p) for p in pids)


def test_the_backend_picks_the_pool_and_a_missing_ray_names_the_extra(tmp_path, monkeypatch, capsys):
    spec = WorkerSpec(Squarer, (str(tmp_path),))
    assert isinstance(make_pool(spec, 2, in_process=True), InProcessPool)
    with make_pool(spec, 2, Backend("local")) as pool:
        assert isinstance(pool, ProcessPool) and list(pool.map_ordered([3])) == [9]
    with pytest.raises(ValueError, match="unknown backend 'dask'; valid: local, ray"):
        Backend("dask")
    with pytest.raises(ValueError, match="an address is for the ray backend"):
        Backend("local", "127.0.0.1:6379")
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    with pytest.raises(ImportError, match=r"needs Ray, which is not installed: pip install 'nvs-desk\[ray\]'"):
        make_pool(spec, 2, Backend("ray"))
    assert cli.main(["--num-chains", "1", "--backend", "ray", "--out", str(tmp_path / "e"), "--no-progress"]) == 2
    assert "pip install 'nvs-desk[ray]'" in capsys.readouterr().err
    assert cli.main(["--num-chains", "1", "--address", "127.0.0.1:6379", "--out", str(tmp_path / "f")]) == 2
    assert "an address is for the ray backend" in capsys.readouterr().err
    with pytest.raises(ValueError, match="workers must be >= 1 with the ray backend, got 0"):
        evaluate(EvalConfig(num_chains=1), workers=0, backend=Backend("ray"))  # no in-process Ray
