"""The Ray backend: the same results as the local one, dead actors replaced, resume after a killed driver.

Runs on a local Ray instance started by the module fixture (2 CPUs). The actors import the
test workers and agents of ``test_pool``, ``test_benchmark`` and ``test_data``, so the fixture
puts this folder on their PYTHONPATH, and names a marker file for the agents that die once.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

ray = pytest.importorskip("ray", reason="the ray backend needs Ray: pip install 'nvs-desk[ray]'")

from nvs_envs.data import open_dataset  # noqa: E402
from nvs_envs.data.collector import collect  # noqa: E402
from nvs_envs.data.render import RenderConfig, render_dataset  # noqa: E402
from nvs_envs.evaluation import EvalConfig, evaluate  # noqa: E402
from nvs_envs.evaluation.runner import load_records  # noqa: E402
from nvs_envs.evaluation.tasks_eval import TaskEvalConfig, evaluate_tasks  # noqa: E402
from nvs_envs.pool import Backend, WorkerDiedError, WorkerSpec  # noqa: E402
from nvs_envs.ray_pool import RayPool  # noqa: E402
from test_data import TINY, ButtonPresser  # noqa: E402
from test_pool import Informer, Squarer, broken_worker, runs_of  # noqa: E402

TESTS = str(Path(__file__).parent)
RAY = Backend("ray")
CHEAT = "test_benchmark:make_cheat_agent"


@pytest.fixture(scope="module")
def marker(tmp_path_factory) -> Path:
    """The file whose absence makes ``test_benchmark:make_dying_agent`` kill its worker on chain 1."""
    path = tmp_path_factory.mktemp("ray") / "died"
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "NVS_TEST_DIE_MARKER")}
    os.environ["PYTHONPATH"] = os.pathsep.join([TESTS, saved["PYTHONPATH"] or ""])
    os.environ["NVS_TEST_DIE_MARKER"] = str(path)
    ray.init(address="local", num_cpus=2, include_dashboard=False)
    yield path
    ray.shutdown()
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def _cfg(n: int, agent: str = CHEAT) -> EvalConfig:
    """``n`` chains; the cheat agents are done within 40 steps a subtask, the expert gets the usual budget."""
    return EvalConfig(agent=agent, num_chains=n, obs_mode="state", **({} if agent == "expert" else {"ep_len": 40}))


def _without_timing(results: dict) -> dict:
    return {k: v for k, v in results.items() if k != "timing"}


def test_the_ray_pool_keeps_the_pool_contract(marker, tmp_path):
    log = tmp_path / "log"
    log.mkdir()
    with RayPool(WorkerSpec(Squarer, (str(log), (3, 8))), 2) as pool:
        assert list(pool.map_ordered(range(12))) == [j * j for j in range(12)]
        assert list(pool.map_ordered(iter([5, 1]))) == [25, 1]  # a pool serves several maps
    assert runs_of(log) == {j: 2 if j in (3, 8) else 1 for j in range(12)} | {5: 2, 1: 2}
    spec = WorkerSpec(Squarer, (str(log), (), (4,)))
    with RayPool(spec, 2, label=lambda job: f"episode {job}") as pool:
        with pytest.raises(WorkerDiedError, match=r"episode 4 killed its Ray actor 3 times"):
            list(pool.map_ordered(range(8)))
    with RayPool(spec, 2, max_deaths=2, on_lost=lambda job, code: ("lost", job, code)) as pool:
        assert list(pool.map_ordered(range(6))) == [0, 1, 4, 9, ("lost", 4, None), 25]
    with RayPool(WorkerSpec(Informer), 2) as pool:
        (pid, threads), = pool.map_ordered([1])
        assert pid != os.getpid() and threads == "1"
        with pytest.raises(FileNotFoundError, match="no job -1") as err:
            list(pool.map_ordered([2, -1, 3]))
        assert "in __call__" in str(err.value.__cause__)  # the actor's traceback
    with RayPool(WorkerSpec(broken_worker), 2) as pool:
        with pytest.raises(RuntimeError, match="3 Ray actors died while starting"):
            list(pool.map_ordered(range(4)))


def test_ray_and_local_write_the_same_results_chain_by_chain(marker, tmp_path):
    n = 6
    local = evaluate(_cfg(n, "expert"), tmp_path / "local", workers=2, progress=False)
    on_ray = evaluate(_cfg(n, "expert"), tmp_path / "ray", workers=2, progress=False, backend=RAY)
    assert (tmp_path / "local" / "chains.jsonl").read_text() == (tmp_path / "ray" / "chains.jsonl").read_text()
    assert _without_timing(local) == _without_timing(on_ray) and on_ray["timing"]["backend"] == "ray"
    assert local["sr"][0] > 0  # the expert completes chains: a non-trivial comparison
    print(f"\nexpert, {n} chains, 2 workers: {local['timing']['chains_per_minute']} chains/min local, "
          f"{on_ray['timing']['chains_per_minute']} on Ray")


@pytest.mark.parametrize("batch", [1, 2])
def test_a_killed_actor_is_replaced_and_no_chain_is_lost_or_repeated(marker, tmp_path, batch):
    n = 5
    evaluate(_cfg(n, "test_benchmark:make_dying_agent"), tmp_path / "run", workers=2, progress=False, backend=RAY,
             batch=batch)
    assert marker.exists()  # chain 1 killed its actor once
    lines = (tmp_path / "run" / "chains.jsonl").read_text().splitlines()
    assert [json.loads(line)["chain"] for line in lines] == list(range(n))
    reference = evaluate(_cfg(n), tmp_path / "ref", workers=0, progress=False)
    assert load_records(tmp_path / "run" / "chains.jsonl") == load_records(tmp_path / "ref" / "chains.jsonl")
    assert "worker_died" not in reference["failure_reasons"]


def test_resume_after_the_driver_is_killed(marker, tmp_path):
    n, out = 30, tmp_path / "run"
    address = ray.get_runtime_context().gcs_address  # the driver joins this module's instance
    args = [sys.executable, "-m", "nvs_envs.evaluation.cli", "--agent", CHEAT, "--num-chains", str(n),
            "--workers", "2", "--ep-len", "40", "--obs-mode", "state", "--out", str(out), "--no-progress",
            "--backend", "ray", "--address", address]
    proc = subprocess.Popen(args, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and len(load_records(out / "chains.jsonl")) < 3:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    done = len(load_records(out / "chains.jsonl"))
    assert 3 <= done < n
    resumed = evaluate(_cfg(n), out, workers=2, resume=True, progress=False, backend=RAY)
    assert resumed["timing"]["chains_run"] == n - done
    lines = (out / "chains.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["chain"] for line in lines) == list(range(n))
    reference = evaluate(_cfg(n), tmp_path / "ref", workers=0, progress=False)
    assert load_records(out / "chains.jsonl") == load_records(tmp_path / "ref" / "chains.jsonl")
    assert _without_timing(resumed) == _without_timing(reference)


def test_collection_on_ray_writes_the_same_file(marker, tmp_path):
    local, on_ray = tmp_path / "local.h5", tmp_path / "ray.h5"
    collect(TINY, local, episodes=3, workers=1, expert_factory=ButtonPresser, progress=False)
    collect(TINY, on_ray, episodes=3, workers=2, expert_factory=ButtonPresser, progress=False, backend=RAY)
    with open_dataset(local) as a, open_dataset(on_ray) as b:
        assert a.episodes == b.episodes and a.annotations == b.annotations and a.config == b.config
        assert a.n_frames > 0
        for k in a.keys:
            np.testing.assert_array_equal(a.read(k, 0, a.n_frames), b.read(k, 0, b.n_frames))


def test_per_task_evaluation_and_rendering_on_ray_write_the_same_files(marker, tmp_path):
    config = TaskEvalConfig(agent="random", starts=2, tasks=("turn_on_led", "open_drawer"), ep_len=10, seed=3)
    evaluate_tasks(config, tmp_path / "local", workers=1, progress=False)
    on_ray = evaluate_tasks(config, tmp_path / "ray", workers=2, batch=2, progress=False, backend=RAY)
    assert (tmp_path / "local" / "episodes.jsonl").read_text() == (tmp_path / "ray" / "episodes.jsonl").read_text()
    assert on_ray["timing"]["backend"] == "ray" and on_ray["episodes"] == 4
    src = tmp_path / "state.h5"
    collect(dataclasses.replace(TINY, images=False), src, episodes=2, workers=1, expert_factory=ButtonPresser,
            progress=False)
    render_dataset(src, tmp_path / "local.h5", RenderConfig(image_size=32), workers=1, progress=False)
    render_dataset(src, tmp_path / "ray.h5", RenderConfig(image_size=32), workers=2, progress=False, backend=RAY)
    with open_dataset(tmp_path / "local.h5") as a, open_dataset(tmp_path / "ray.h5") as b:
        assert a.episodes == b.episodes and "rgb_static" in a.keys and a.keys == b.keys
        for k in a.keys:
            np.testing.assert_array_equal(a.read(k, 0, a.n_frames), b.read(k, 0, b.n_frames))


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_nvs_eval_on_a_cluster_started_with_ray_start(tmp_path):
    port, temp_dir = _free_port(), tempfile.mkdtemp(prefix="ray", dir="/tmp")  # short: Ray's socket paths
    ray_cli = str(Path(sys.executable).with_name("ray"))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")])}
    head = subprocess.Popen([ray_cli, "start", "--head", "--block", "--port", str(port), "--node-ip-address",
                             "127.0.0.1", "--num-cpus", "2", "--include-dashboard", "false", "--temp-dir", temp_dir],
                            env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        args = [sys.executable, "-m", "nvs_envs.evaluation.cli", "--agent", CHEAT, "--num-chains", "4",
                "--workers", "2", "--ep-len", "40", "--obs-mode", "state", "--no-progress"]
        deadline, run = time.time() + 120, None
        while time.time() < deadline:  # until the head answers
            run = subprocess.run(args + ["--out", str(tmp_path / "ray"), "--backend", "ray", "--address",
                                         f"127.0.0.1:{port}"], env=env, capture_output=True, text=True, timeout=300)
            if run.returncode == 0 or head.poll() is not None:
                break
            shutil.rmtree(tmp_path / "ray", ignore_errors=True)
            time.sleep(2)
        assert run is not None and run.returncode == 0, run.stderr[-3000:] if run else head.stderr
        assert "ray worker(s)" in run.stdout
        local = subprocess.run(args + ["--out", str(tmp_path / "local")], env=env, capture_output=True, text=True,
                               timeout=300)
        assert local.returncode == 0, local.stderr[-3000:]
        assert (tmp_path / "ray" / "chains.jsonl").read_text() == (tmp_path / "local" / "chains.jsonl").read_text()
    finally:
        os.killpg(head.pid, signal.SIGTERM)  # `ray start --block` stops the processes it started
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        shutil.rmtree(temp_dir, ignore_errors=True)
    assert not _processes_naming(temp_dir)  # the cluster's processes went with the head


def _processes_naming(text: str) -> list[int]:
    """The processes whose command line contains ``text``."""
    found = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            if text in cmdline.read_bytes().decode(errors="replace"):
                found.append(int(cmdline.parent.name))
        except OSError:
            pass
    return found
