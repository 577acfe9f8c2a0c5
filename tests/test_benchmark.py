"""The long-horizon evaluation: chain sampler, evaluation reset, DeskChain-v0, runner, faults, resume, CLI.

The agents below are importable as ``test_benchmark:<factory>`` so that spawned workers can
build them. ``CheatAgent`` completes the drawer, door and lightbulb subtasks by writing their
joint after a random delay (and idles on the others), so chains reach different lengths with
timings that depend on the chain's seed: a meaningful check of worker-count invariance.
"""

from __future__ import annotations

import importlib.machinery
import importlib.util
import itertools
import json
import os
import signal
import subprocess
import sys
import time
import types
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import nvs_envs  # noqa: F401 - registers the env ids
from nvs_envs.evaluation import (
    NUM_CHAINS, AgentSource, CallableAgent, DeskChainEnv, EvalConfig, RandomAgent, SB3Agent, chain_seed,
    chains_digest, check_agent_spec, compare_table, eval_scene_obs, evaluate, sample_chains, summarize,
)
from nvs_envs.evaluation import agents as agents_module
from nvs_envs.evaluation import cli, sequences
from nvs_envs.evaluation.agents import default_obs_mode, load_checkpoint_agent
from nvs_envs.evaluation.eval_reset import SETTLE_STEPS, YAW_RANGE
from nvs_envs.evaluation.runner import NVS_WRAPPER, ResultStore, load_records
from nvs_envs.scene.variants import BLOCKS, SCENES
from nvs_envs.state import block_slice
from nvs_envs.tasks import (
    TASK_NAMES, apply, eval_phrasing, get_task, initial_states, symbolic_state, train_phrasings, transitions,
)

CHAINS_SHA256 = "c04e2f5c069919ae6cd4141eecc402de9f08b73bb5bfeb2d45ca49194712bc20"
STILL = np.array([0, 0, 0, 0, 0, 0, 1.0])
TESTS = str(Path(__file__).parent)


# ----------------------------------------------------------------- test agents (importable by workers)
_TASK_OF = {eval_phrasing(t): t for t in TASK_NAMES}
_CHEATS = {"open_drawer": (1, lambda v: 0.22), "close_drawer": (1, lambda v: 0.0),
           "move_slider_left": (0, lambda v: v.slider_travel), "move_slider_right": (0, lambda v: 0.0),
           "turn_on_lightbulb": (3, lambda v: 0.088), "turn_off_lightbulb": (3, lambda v: 0.0)}


class CheatAgent:
    """Writes the joint of an articulation subtask after 1..24 steps (seeded); idles otherwise."""

    def __init__(self, env: gym.Env, seed: int) -> None:
        self.env, self.sim = env, env.unwrapped.sim
        self.rng = np.random.default_rng(seed)
        self.delay = 0

    def reset(self) -> None:
        self.delay = int(self.rng.integers(1, 25))

    def act(self, obs: dict) -> np.ndarray:
        task = _TASK_OF[obs["instruction"]]
        self.delay -= 1
        if self.delay == 0 and task in _CHEATS:
            joint, value = _CHEATS[task]
            self.sim.data.qpos[self.sim.art_qpos[joint]] = value(self.sim.variant)
        return STILL.copy()


class DyingAgent(CheatAgent):
    """A CheatAgent whose process dies on chain 1 (once per marker file, or always)."""

    def act(self, obs: dict) -> np.ndarray:
        marker = os.environ.get("NVS_TEST_DIE_MARKER")
        if marker and self.env.unwrapped.chain.index == 1:
            if os.environ.get("NVS_TEST_DIE_ALWAYS") or not os.path.exists(marker):
                Path(marker).touch()
                os._exit(3)
        exit_at = os.environ.get("NVS_TEST_EXIT_AT")  # simulate a kill of the whole run
        if exit_at and self.env.unwrapped.chain.index == int(exit_at):
            os._exit(137)
        return super().act(obs)


class FaultyAgent:
    """A fault chosen by the chain's seed: raise in act / reset, NaN, wrong shape, text, or none."""

    def __init__(self, env: gym.Env, seed: int) -> None:
        self.kind = seed % 6

    def reset(self) -> None:
        if self.kind == 4:
            raise RuntimeError("reset exploded")

    def act(self, obs: dict):
        return {0: lambda: 1 / 0, 1: lambda: np.full(7, np.nan), 2: lambda: np.zeros(3),
                3: lambda: STILL.copy(), 5: lambda: "left"}[self.kind]()


def make_cheat_agent(env, seed):
    return CheatAgent(env, seed)


def make_dying_agent(env, seed):
    return DyingAgent(env, seed)


def make_faulty_agent(env, seed):
    return FaultyAgent(env, seed)


SEEN_KEYS: list[set[str]] = []


def make_key_recorder(env, seed):
    return CallableAgent(lambda obs: SEEN_KEYS.append(set(obs)) or STILL.copy())


SEEN_BACKENDS: list[str] = []


def make_backend_recorder(env, seed):
    """Records the class of the novel-view wrapper's synthesis backend of the env it acts in."""
    SEEN_BACKENDS.append(type(env.backend).__name__)
    return CallableAgent(lambda obs: STILL.copy())


# ----------------------------------------------------------------- the chains
def test_chain_counts_and_spread():
    chains = sample_chains()
    assert len(chains) == NUM_CHAINS and [c.index for c in chains] == list(range(NUM_CHAINS))
    per_state = Counter(c.state_index for c in chains)
    assert sorted(per_state) == list(range(192))
    assert set(per_state.values()) == {5, 6} and sum(v == 6 for v in per_state.values()) == NUM_CHAINS - 5 * 192
    states = initial_states()
    assert all(c.initial == states[c.state_index] for c in chains)


def test_every_chain_is_valid():
    for chain in sample_chains():
        assert len(chain.tasks) == 5 and len(set(chain.tasks)) == 5
        assert len({get_task(t).category for t in chain.tasks}) == 5
        state = chain.initial
        for task in chain.tasks:
            assert len(transitions(task, state)) == 1, (chain.index, task)
            state = apply(task, state)
        assert len(chain.states()) == 6


def test_chains_are_pinned_and_deterministic():
    chains = sample_chains()
    assert chains_digest(chains) == CHAINS_SHA256
    sequences._chains.cache_clear()
    again = sample_chains()
    assert again is not chains and [c.tasks for c in again] == [c.tasks for c in chains]
    assert [c.tasks for c in sample_chains(10)] == [c.tasks for c in chains[:10]]  # any prefix is the same
    other = sequences._chains(sequences.SEQUENCE_SEED + 1, 5)
    assert [c.tasks for c in other] != [c.tasks for c in chains]


@pytest.mark.parametrize("state_index", [0, 77, 191])
def test_chain_count_matches_brute_force(state_index):
    """The counts behind the uniform draw equal an enumeration of all 3-task sequences."""
    state = initial_states()[state_index]
    brute = 0
    for tasks in itertools.permutations(TASK_NAMES, 3):
        if len({get_task(t).category for t in tasks}) < 3:
            continue
        s = state
        for t in tasks:
            s = s and apply(t, s)
        brute += s is not None
    assert sequences._count(sequences._key(state), frozenset(), 3) == brute > 0


def test_sampler_bad_input():
    with pytest.raises(ValueError, match="num_chains"):
        sample_chains(0)
    with pytest.raises(ValueError, match="num_chains"):
        sample_chains(NUM_CHAINS + 1)


# ----------------------------------------------------------------- the evaluation reset
@pytest.mark.parametrize("scene", list(SCENES))
def test_eval_reset_realises_every_initial_state(scene):
    env = gym.make("nvs_envs/Desk-v0", scene=scene, obs_mode="state").unwrapped
    robot_obs = env.sim.initial_robot_obs()
    for i, sym in enumerate(initial_states()):
        scene_obs = eval_scene_obs(sym, scene, np.random.default_rng(i))
        env.reset(options={"robot_obs": robot_obs, "scene_obs": scene_obs})
        for _ in range(SETTLE_STEPS):
            env.step(STILL)
        snap = env.sim.snapshot()
        assert symbolic_state(snap, scene) == sym, (scene, i)
        assert snap.robot_obs[6] > 0.07 and snap.robot_obs[14] == 1.0  # gripper open
        for b in BLOCKS:
            assert np.linalg.norm(snap.scene_obs[block_slice(b)][:3] - scene_obs[block_slice(b)][:3]) < 0.005
            assert YAW_RANGE[0] <= scene_obs[block_slice(b)][5] <= YAW_RANGE[1]
            assert snap.contacts[b] == {"table" if sym.blocks[b] == "table" else "shelf"}
    env.close()


def test_eval_reset_uses_the_scene_slots_and_is_seeded():
    sym = initial_states()[0]  # red and blue on the table, pink in slider_left
    for scene, v in SCENES.items():
        a = eval_scene_obs(sym, scene, np.random.default_rng(3))
        assert np.array_equal(a, eval_scene_obs(sym, scene, np.random.default_rng(3)))
        table_xy = {tuple(np.round(a[block_slice(b)][:2], 4)) for b in BLOCKS[:2]}
        assert table_xy == set(v.table_slots)
        assert tuple(np.round(a[block_slice("pink_block")][:2], 4)) == v.slider_slots["slider_left"]
    orders = {tuple(eval_scene_obs(sym, "D", np.random.default_rng(s))[6:8]) for s in range(20)}
    assert len(orders) == 2  # the two table blocks swap slots


# ----------------------------------------------------------------- DeskChain-v0
def test_chain_env_passes_the_gymnasium_checker():
    env = gym.make("nvs_envs/DeskChain-v0", obs_mode="state")
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


def test_chain_env_starts_in_the_chain_state_and_advances_on_success():
    chain = next(c for c in sample_chains() if c.tasks[0] == "open_drawer")
    env = DeskChainEnv(obs_mode="state", ep_len=30)
    obs, info = env.reset(seed=1, options={"chain": chain.index})
    assert symbolic_state(env.sim.snapshot(), "D") == chain.initial
    assert obs["instruction"] == eval_phrasing("open_drawer") and info["completed"] == 0
    env.sim.data.qpos[env.sim.art_qpos[1]] = 0.22
    obs, reward, terminated, truncated, info = env.step(STILL)
    assert info["subtask_success"] and info["task"] == "open_drawer" and reward == 1.0
    assert info["completed"] == 1 and not (terminated or truncated)
    assert obs["instruction"] == eval_phrasing(chain.tasks[1]) == info["instruction"]
    for step in range(1, 31):
        obs, reward, terminated, truncated, info = env.step(STILL)
        if truncated:
            break
    assert step == 30 and info["subtask_steps"] == 30 and info["completed"] == 1 and not info["subtask_success"]
    env.close()


def test_chain_env_train_phrasing_and_bad_options():
    env = DeskChainEnv(obs_mode="state", phrasing="train")
    obs, _ = env.reset(seed=0, options={"chain": 5})
    assert obs["instruction"] in train_phrasings(sample_chains()[5].tasks[0])
    with pytest.raises(ValueError, match="chain"):
        env.reset(options={"chain": NUM_CHAINS})
    with pytest.raises(ValueError, match="unknown reset option"):
        env.reset(options={"task": "open_drawer"})
    with pytest.raises(ValueError, match="ep_len"):
        DeskChainEnv(ep_len=0)


# ----------------------------------------------------------------- agents
def test_adapters_and_random_agent():
    space = gym.spaces.Box(-1.0, 1.0, (7,), np.float32)
    a, b = RandomAgent(space, seed=4), RandomAgent(space, seed=4)
    assert np.array_equal(a.act({}), b.act({})) and np.all(np.abs(a.act({})) <= 1)
    calls = []
    agent = CallableAgent(lambda obs: np.ones(7), reset_fn=lambda: calls.append("reset"))
    agent.reset()
    assert calls == ["reset"] and agent.act({}).shape == (7,)

    class FakeModel:
        def predict(self, obs, state=None, episode_start=None, deterministic=False):
            calls.append((sorted(obs), state, bool(episode_start[0]), deterministic))
            return np.zeros(7), "h"

    sb3 = SB3Agent(FakeModel())
    sb3.reset()
    sb3.act({"robot_obs": np.zeros(15), "instruction": "open the drawer"})
    sb3.act({"robot_obs": np.zeros(15), "instruction": "open the drawer"})
    assert calls[1:] == [(["robot_obs"], None, True, True), (["robot_obs"], "h", False, True)]


def test_agent_specs_give_clear_errors(tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="unknown agent 'nobody'"):
        check_agent_spec("nobody")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_agent_spec(str(tmp_path / "missing.pt"))
    ckpt = tmp_path / "ckpt.pt"
    ckpt.write_bytes(b"")
    monkeypatch.setitem(sys.modules, "nvs_agents.agent", None)  # a format that cannot import (no torch)
    with pytest.raises(ImportError, match=r"checkpoint format 'nvs_train' cannot load.*nvs-desk\[agents\]"):
        load_checkpoint_agent(str(ckpt), DeskChainEnv(obs_mode="state"))
    monkeypatch.setattr(agents_module, "CHECKPOINT_GROUP", "no.such.group")  # no format installed at all
    with pytest.raises(ImportError, match=r"no checkpoint format is installed.*nvs-desk\[agents\]"):
        check_agent_spec(str(ckpt))
    with pytest.raises(ValueError, match="cannot import agent factory"):
        AgentSource("no_such_module:factory", DeskChainEnv(obs_mode="state"))
    assert cli.main(["--agent", "nobody", "--out", str(tmp_path / "x"), "--no-progress"]) == 2


def test_a_checkpoint_goes_to_the_installed_format_loaded_once_and_seeded_per_chain(tmp_path, monkeypatch):
    if importlib.util.find_spec("nvs_agents") is None:
        pytest.skip("nvs_agents (the package that names the checkpoint format) is not installed")
    loads, seeds = [], []

    class Loaded(CheatAgent):
        def seed(self, seed: int) -> None:
            seeds.append(seed)

    def load_agent(path, env):
        loads.append(path)
        return Loaded(env, 0)

    fake = types.ModuleType("nvs_agents.agent")
    fake.__spec__ = importlib.machinery.ModuleSpec("nvs_agents.agent", None)
    fake.CHECKPOINTS = types.SimpleNamespace(load=load_agent, obs_mode=lambda path: "state")
    monkeypatch.setitem(sys.modules, "nvs_agents.agent", fake)  # the module the entry point names
    ckpt = tmp_path / "ckpt.pt"
    ckpt.write_bytes(b"")
    evaluate(_cfg(3, str(ckpt)), None, workers=0, progress=False)
    assert loads == [str(ckpt)] and seeds == [chain_seed(0, i) for i in range(3)]
    assert default_obs_mode(str(ckpt)) == "state" and default_obs_mode("expert") == "state"
    assert default_obs_mode("test_benchmark:make_cheat_agent") == "rgb"


# ----------------------------------------------------------------- the runner
def _cfg(n: int = 6, agent: str = "test_benchmark:make_cheat_agent", **kw) -> EvalConfig:
    return EvalConfig(agent=agent, num_chains=n, ep_len=kw.pop("ep_len", 40), obs_mode="state", **kw)


def _by_chain(results_dir: Path) -> list[dict]:
    return [r for _, r in sorted(load_records(results_dir / "chains.jsonl").items())]


def test_results_do_not_depend_on_the_number_of_workers(tmp_path):
    serial = evaluate(_cfg(), tmp_path / "w0", workers=0, progress=False)
    parallel = evaluate(_cfg(), tmp_path / "w2", workers=2, progress=False)
    assert _by_chain(tmp_path / "w0") == _by_chain(tmp_path / "w2")
    assert (tmp_path / "w0" / "chains.jsonl").read_text() == (tmp_path / "w2" / "chains.jsonl").read_text()
    assert {k: v for k, v in serial.items() if k != "timing"} == {k: v for k, v in parallel.items() if k != "timing"}
    lengths = [r["length"] for r in _by_chain(tmp_path / "w0")]
    assert len(set(lengths)) > 1  # the cheat agent makes a non-trivial comparison


@pytest.mark.parametrize("agent", ["test_benchmark:make_cheat_agent", "test_benchmark:make_faulty_agent"])
def test_results_do_not_depend_on_stepping_envs_together(tmp_path, agent):
    reference = evaluate(_cfg(9, agent), tmp_path / "b1", workers=0, progress=False)
    for name, workers, batch in (("b4", 0, 4), ("w2b3", 2, 3)):
        run = evaluate(_cfg(9, agent), tmp_path / name, workers=workers, batch=batch, progress=False)
        assert (tmp_path / name / "chains.jsonl").read_text() == (tmp_path / "b1" / "chains.jsonl").read_text()
        assert {k: v for k, v in run.items() if k != "timing"} == {k: v for k, v in reference.items() if k != "timing"}
        assert run["timing"]["batch"] == batch
    if agent.endswith("cheat_agent"):
        assert len({r["length"] for r in _by_chain(tmp_path / "b1")}) > 1  # chains end at different steps
    else:
        assert len({r["reason"].split(":")[0] for r in _by_chain(tmp_path / "b1")}) > 3  # faults stay per chain


def test_a_dying_worker_of_a_batch_has_its_chains_rerun(tmp_path, monkeypatch):
    monkeypatch.setenv("NVS_TEST_DIE_MARKER", str(tmp_path / "died"))
    evaluate(_cfg(6, "test_benchmark:make_dying_agent"), tmp_path / "run", workers=2, batch=2, progress=False)
    assert (tmp_path / "died").exists()
    evaluate(_cfg(6), tmp_path / "ref", workers=0, progress=False)
    assert _by_chain(tmp_path / "run") == _by_chain(tmp_path / "ref")
    with pytest.raises(ValueError, match="batch must be an integer >= 1"):
        evaluate(_cfg(2), None, workers=0, batch=0, progress=False)


def test_the_seed_drives_the_runs_randomness(tmp_path):
    for name, seed in (("a", 0), ("b", 1), ("c", 1)):
        evaluate(_cfg(seed=seed), tmp_path / name, workers=0, progress=False)
    a, b, c = (_by_chain(tmp_path / name) for name in "abc")
    assert b == c and [r["steps"] for r in a] != [r["steps"] for r in b]
    assert chain_seed(0, 3) != chain_seed(1, 3) and chain_seed(0, 3) != chain_seed(0, 4)


def test_agent_faults_fail_their_chain_and_the_run_goes_on(tmp_path):
    n = 12
    results = evaluate(_cfg(n, "test_benchmark:make_faulty_agent", ep_len=10), tmp_path, workers=0, progress=False)
    expected = {0: "agent_error: ZeroDivisionError", 1: "agent_nan", 2: "agent_bad_shape: got (3,), expected (7,)",
                3: "timeout", 4: "agent_error: RuntimeError: reset exploded", 5: "agent_bad_action"}
    records = _by_chain(tmp_path)
    assert len(records) == n
    for r in records:
        assert r["length"] == 0 and r["reason"].startswith(expected[chain_seed(0, r["chain"]) % 6]), r
    kinds = Counter(expected[chain_seed(0, i) % 6].split(":")[0] for i in range(n))
    assert results["failure_reasons"] == dict(sorted(kinds.items())) and results["completed_chains"] == 0
    assert sum(e["attempts"] for e in results["per_task"].values()) == n


def test_a_dying_worker_has_its_chain_rerun(tmp_path, monkeypatch):
    monkeypatch.setenv("NVS_TEST_DIE_MARKER", str(tmp_path / "died"))
    evaluate(_cfg(4, "test_benchmark:make_dying_agent"), tmp_path / "run", workers=2, progress=False)
    assert (tmp_path / "died").exists()
    reference = evaluate(_cfg(4), tmp_path / "ref", workers=0, progress=False)
    assert _by_chain(tmp_path / "run") == _by_chain(tmp_path / "ref")
    assert "worker_died" not in reference["failure_reasons"]


def test_a_chain_that_always_kills_its_worker_is_recorded_as_failed(tmp_path, monkeypatch):
    monkeypatch.setenv("NVS_TEST_DIE_MARKER", str(tmp_path / "died"))
    monkeypatch.setenv("NVS_TEST_DIE_ALWAYS", "1")
    results = evaluate(_cfg(3, "test_benchmark:make_dying_agent"), tmp_path, workers=1, progress=False)
    records = _by_chain(tmp_path)
    assert [r["chain"] for r in records] == [0, 1, 2]
    assert records[1]["reason"].startswith("worker_died") and results["failure_reasons"]["worker_died"] == 1


def test_resume_after_a_kill_neither_repeats_nor_loses_chains(tmp_path, monkeypatch):
    n, out = 8, tmp_path / "run"
    env = {**os.environ, "NVS_TEST_EXIT_AT": "5",
           "PYTHONPATH": os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")])}
    args = [sys.executable, "-m", "nvs_envs.evaluation.cli", "--agent", "test_benchmark:make_dying_agent",
            "--num-chains", str(n), "--workers", "0", "--ep-len", "40", "--obs-mode", "state", "--out", str(out),
            "--no-progress"]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 137, proc.stderr
    assert sorted(load_records(out / "chains.jsonl")) == [0, 1, 2, 3, 4]
    with open(out / "chains.jsonl", "a") as f:
        f.write('{"chain": 5, "state_in')  # the kill also cut a line short
    with pytest.raises(FileExistsError, match="--resume"):
        evaluate(_cfg(n, "test_benchmark:make_dying_agent"), out, workers=0, progress=False)
    with pytest.raises(ValueError, match="another configuration.*num_chains"):
        evaluate(_cfg(n + 1, "test_benchmark:make_dying_agent"), out, workers=0, resume=True, progress=False)
    resumed = evaluate(_cfg(n, "test_benchmark:make_dying_agent"), out, workers=0, resume=True, progress=False)
    assert resumed["timing"]["chains_run"] == n - 5
    lines = (out / "chains.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["chain"] for line in lines) == list(range(n))
    evaluate(_cfg(n), tmp_path / "ref", workers=0, progress=False)
    assert _by_chain(out) == _by_chain(tmp_path / "ref")
    again = evaluate(_cfg(n, "test_benchmark:make_dying_agent"), out, workers=0, resume=True, progress=False)
    assert again["timing"]["chains_run"] == 0 and again["sr"] == resumed["sr"]


def test_resume_after_sigkill_of_a_parallel_run(tmp_path):
    n, out = 40, tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([TESTS, os.environ.get("PYTHONPATH", "")])}
    args = [sys.executable, "-m", "nvs_envs.evaluation.cli", "--agent", "test_benchmark:make_cheat_agent",
            "--num-chains", str(n), "--workers", "1", "--ep-len", "40", "--obs-mode", "state", "--out", str(out),
            "--no-progress"]
    proc = subprocess.Popen(args, env=env, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.time() + 60
        while time.time() < deadline and len(load_records(out / "chains.jsonl")) < 3:
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the main process and its worker
        proc.wait()
    done = len(load_records(out / "chains.jsonl"))
    assert 3 <= done < n
    resumed = evaluate(_cfg(n), out, workers=0, resume=True, progress=False)
    assert resumed["timing"]["chains_run"] == n - done
    lines = (out / "chains.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["chain"] for line in lines) == list(range(n))


def test_wrappers_are_built_from_import_specs():
    SEEN_KEYS.clear()
    cfg = EvalConfig(agent="test_benchmark:make_key_recorder", num_chains=1, ep_len=3, obs_mode="rgb",
                     wrappers=(NVS_WRAPPER,))
    evaluate(cfg, None, workers=0, progress=False)
    assert SEEN_KEYS and all({"rgb_novel", "novel_mask", "instruction"} <= keys for keys in SEEN_KEYS)
    with pytest.raises(ValueError, match="package.module:Class"):
        EvalConfig(wrappers=("NovelViewObservation",))


def test_config_validation_and_store_errors(tmp_path):
    for bad in ({"scene": "E"}, {"phrasing": "test"}, {"obs_mode": "depth"}, {"num_chains": 0}, {"ep_len": 0},
                {"seed": -1}):
        with pytest.raises(ValueError):
            EvalConfig(**bad)
    (tmp_path / "chains.jsonl").write_text('{"chain": 0}\n')
    with pytest.raises(ValueError, match="no config.json"):
        ResultStore(tmp_path, {}, resume=True)
    (tmp_path / "chains.jsonl").write_text('garbage\n{"chain": 0}\n')
    with pytest.raises(ValueError, match="not a chain record"):
        load_records(tmp_path / "chains.jsonl")


# ----------------------------------------------------------------- reports and the CLI
def test_summary_metrics():
    recs = [{"chain": 0, "tasks": list("abcde"), "length": 5, "steps": [1] * 5, "reason": None},
            {"chain": 1, "tasks": list("abcde"), "length": 2, "steps": [1] * 3, "reason": "timeout"},
            {"chain": 2, "tasks": list("edcba"), "length": 0, "steps": [1], "reason": "agent_nan: x"}]
    s = summarize(recs)
    assert s["avg_len"] == pytest.approx(7 / 3)
    assert s["sr"] == pytest.approx([2 / 3, 2 / 3, 1 / 3, 1 / 3, 1 / 3])
    assert s["per_task"]["c"] == {"successes": 1, "attempts": 2, "rate": 0.5}
    assert s["per_task"]["e"] == {"successes": 1, "attempts": 2, "rate": 0.5}
    assert s["failure_reasons"] == {"agent_nan": 1, "timeout": 1} and s["completed_chains"] == 1
    table = compare_table({"A": [s, s], "B": [s]})
    assert "| A | 2 |" in table and "66.7 ± 0.0%" in table and "| B | 1 |" in table


def test_cli_sets_the_novel_view_backend(tmp_path, capsys):
    SEEN_BACKENDS.clear()
    run = ["--agent", "test_benchmark:make_backend_recorder", "--num-chains", "1", "--workers", "0", "--ep-len", "2",
           "--no-progress", "--nvs"]
    assert cli.main(run + ["--out", str(tmp_path / "warp")]) == 0
    assert cli.main(run + ["--novel-backend", "fused", "--out", str(tmp_path / "fused")]) == 0
    assert SEEN_BACKENDS[0] != SEEN_BACKENDS[1] and "fused" in SEEN_BACKENDS[1].lower()
    config = json.loads((tmp_path / "fused" / "results.json").read_text())["config"]
    assert config["wrappers"][0]["kwargs"] == {"backend": "fused"}
    capsys.readouterr()
    assert cli.main(run[:-1] + ["--novel-backend", "fused", "--out", str(tmp_path / "x")]) == 2
    assert "add --nvs" in capsys.readouterr().err
    assert cli.main(run + ["--novel-backend", "magic", "--out", str(tmp_path / "y")]) == 2
    assert "unknown --novel-backend 'magic'" in capsys.readouterr().err


def test_cli_on_two_chains_with_a_video(tmp_path, capsys):
    out = tmp_path / "eval"
    assert cli.main(["--agent", "random", "--num-chains", "2", "--workers", "0", "--ep-len", "15", "--out",
                     str(out), "--video", "1", "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "Avg. Len." in printed and "chains/min" in printed
    results = json.loads((out / "results.json").read_text())
    assert results["num_chains"] == 2 and len(results["sr"]) == 5 and results["config"]["obs_mode"] == "state"
    assert (out / "results.png").stat().st_size > 10_000
    videos = sorted(p.name for p in (out / "videos").iterdir())
    assert videos == ["chain_0000.mp4"] and (out / "videos" / videos[0]).stat().st_size > 1000
    assert cli.main(["--agent", "random", "--num-chains", "2", "--workers", "0", "--ep-len", "15", "--out",
                     str(out), "--no-progress"]) == 2  # exists, no --resume
    assert cli.compare_main([f"random={out / 'results.json'}", str(out / "results.json")]) == 0
    table = capsys.readouterr().out
    assert table.count("\n") == 4 and "| random | 1 | 2 |" in table and "random (D, eval)" in table
