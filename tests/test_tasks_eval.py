"""The per-task protocol (nvs-eval --protocol tasks), pretrained agent specs and the shipped checkpoints."""

from __future__ import annotations

import importlib.metadata
import json

import numpy as np
import pytest

from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.evaluation import cli
from nvs_envs.evaluation.agents import (
    PRETRAINED_GROUP, AgentSource, check_agent_spec, default_obs_mode, pretrained_path,
)
from nvs_envs.evaluation.tasks_eval import TaskEvalConfig, evaluate_tasks

TWO = ("turn_on_led", "open_drawer")


def test_the_expert_solves_each_task_and_the_random_agent_none(tmp_path):
    expert = evaluate_tasks(TaskEvalConfig(starts=2, tasks=TWO), tmp_path / "e", workers=0, progress=False)
    assert expert["mean_rate"] == 1.0 and [e["successes"] for e in expert["per_task"].values()] == [2, 2]
    random = evaluate_tasks(TaskEvalConfig(agent="random", starts=2, tasks=TWO, ep_len=30), None, workers=0,
                            progress=False)
    assert random["mean_rate"] == 0.0 and random["episodes"] == 4
    assert (tmp_path / "e" / "tasks.png").stat().st_size > 5_000
    saved = json.loads((tmp_path / "e" / "tasks.json").read_text())
    assert saved["per_task"]["open_drawer"]["starts"] == 2 and saved["versions"]["mujoco"]


def test_results_do_not_depend_on_workers_and_a_run_resumes(tmp_path):
    config = TaskEvalConfig(agent="random", starts=3, tasks=TWO, ep_len=20, seed=4)
    serial = evaluate_tasks(config, tmp_path / "a", workers=0, progress=False)
    parallel = evaluate_tasks(config, tmp_path / "b", workers=2, progress=False)
    files = {p: (tmp_path / p / "episodes.jsonl").read_text() for p in ("a", "b")}
    assert files["a"] == files["b"] and serial["per_task"] == parallel["per_task"]  # same lines, same order
    log = tmp_path / "a" / "episodes.jsonl"
    kept = log.read_text().splitlines()[:2]
    log.write_text("\n".join(kept) + '\n{"task": "open_dr')  # a kill cut the last line short
    with pytest.raises(FileExistsError, match="--resume"):
        evaluate_tasks(config, tmp_path / "a", workers=0, progress=False)
    again = evaluate_tasks(config, tmp_path / "a", workers=0, resume=True, progress=False)
    assert again["timing"]["episodes_run"] == 4 and again["per_task"] == serial["per_task"]
    with pytest.raises(ValueError, match="starts: stored 3, now 4"):
        evaluate_tasks(TaskEvalConfig(agent="random", starts=4, tasks=TWO, ep_len=20, seed=4), tmp_path / "a",
                       workers=0, resume=True, progress=False)


def test_results_do_not_depend_on_stepping_envs_together(tmp_path):
    config = TaskEvalConfig(agent="random", starts=3, tasks=TWO, ep_len=20, seed=4)
    evaluate_tasks(config, tmp_path / "a", workers=0, progress=False)
    batched = evaluate_tasks(config, tmp_path / "b", workers=0, batch=4, progress=False)
    assert (tmp_path / "a" / "episodes.jsonl").read_text() == (tmp_path / "b" / "episodes.jsonl").read_text()
    assert batched["timing"]["batch"] == 4
    expert = evaluate_tasks(TaskEvalConfig(starts=2, tasks=TWO), None, workers=0, batch=3, progress=False)
    assert expert["mean_rate"] == 1.0  # each expert acts in its own slot's env


def test_bad_configurations_are_refused():
    with pytest.raises(ValueError, match="unknown task"):
        TaskEvalConfig(tasks=("fly",))
    with pytest.raises(ValueError, match="starts"):
        TaskEvalConfig(starts=0)


def test_the_cli_prints_the_per_task_table(tmp_path, capsys):
    out = tmp_path / "t"
    assert cli.main(["--protocol", "tasks", "--agent", "random", "--starts", "1", "--ep-len", "5", "--workers", "0",
                     "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "| open_drawer | 0/1 | 0% |" in printed and "mean over tasks" in printed
    assert json.loads((out / "config.json").read_text())["protocol"] == "tasks"


def test_pretrained_specs_name_what_is_installed():
    with pytest.raises(ValueError, match="unknown pretrained agent 'nope'.*state"):
        check_agent_spec("pretrained:nope")
    pytest.importorskip("torch")
    path = pretrained_path("pretrained:state")
    assert path.is_file() and path.stat().st_size < 25 * 2**20


@pytest.mark.parametrize("name", sorted(ep.name for ep in importlib.metadata.entry_points(group=PRETRAINED_GROUP)))
def test_each_shipped_checkpoint_loads_and_acts(name):
    pytest.importorskip("torch")
    spec = f"pretrained:{name}"
    assert pretrained_path(spec).stat().st_size < 25 * 2**20
    env = DeskEnv(scene="D", obs_mode=default_obs_mode(spec))
    obs, _ = env.reset(seed=0, options={"task": "open_drawer"})
    agent = AgentSource(spec, env).for_chain(0)
    agent.reset()
    action = agent.act(obs)
    assert action.shape == (7,) and np.isfinite(action).all()
    env.close()
