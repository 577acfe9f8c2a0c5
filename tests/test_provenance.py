"""Results, datasets and checkpoints carry the versions that made them; nvs-compare warns on a
mujoco mismatch, and a run made with one mujoco is not resumed with another."""

from __future__ import annotations

import json
from importlib import metadata

import numpy as np
import pytest

from nvs_envs.data import DatasetError, DatasetWriter, open_dataset
from nvs_envs.evaluation import cli
from nvs_envs.evaluation.runner import EvalConfig, evaluate
from nvs_envs.provenance import versions

MUJOCO = metadata.version("mujoco")


def _check_versions(found: dict) -> None:
    assert found["mujoco"] == MUJOCO
    assert found["numpy"] == np.__version__
    assert found["gymnasium"] == metadata.version("gymnasium")
    assert found["nvs_desk"] == metadata.version("nvs-desk")
    assert "git" in found and "python" in found


def test_results_json_records_the_versions_and_the_physics_is_part_of_its_identity(tmp_path):
    out = tmp_path / "eval"
    config = EvalConfig(agent="random", num_chains=1, ep_len=5, obs_mode="state")
    evaluate(config, out, workers=0, progress=False)
    results = json.loads((out / "results.json").read_text())
    _check_versions(results["versions"])
    assert "torch" not in results["versions"]  # the built-in agents run no torch
    assert results["config"]["mujoco"] == MUJOCO
    stored = json.loads((out / "config.json").read_text())
    stored["mujoco"] = "0.0.1"  # as if another physics release had made these chains
    (out / "config.json").write_text(json.dumps(stored))
    with pytest.raises(ValueError, match="mujoco: stored '0.0.1'"):
        evaluate(EvalConfig(agent="random", num_chains=2, ep_len=5, obs_mode="state"), out, workers=0,
                 resume=True, progress=False)


def test_a_dataset_records_the_versions_and_refuses_another_physics(tmp_path):
    from nvs_envs.data.collector import CollectConfig, collect

    path = tmp_path / "d.h5"
    config = CollectConfig(scenes=("D",), seed=0, tasks=("turn_on_led",), tasks_per_episode=1, subtask_steps=5)
    collect(config, path, episodes=1, progress=False)
    with open_dataset(path) as data:
        _check_versions(data.versions)
        assert data.config["mujoco"] == MUJOCO
        stored = dict(data.config)
    stored["mujoco"] = "0.0.1"
    with pytest.raises(DatasetError, match="mujoco"):
        DatasetWriter(path, stored)


def test_a_checkpoint_records_the_versions_including_torch(tmp_path):
    torch = pytest.importorskip("torch")
    from nvs_agents.models import make_model
    from nvs_agents.training.checkpoint import load_checkpoint, save_checkpoint

    path = save_checkpoint(tmp_path / "c.pt", make_model("gcbc"), "gcbc", {})
    found = load_checkpoint(path)["versions"]
    _check_versions(found)
    assert found["torch"] == torch.__version__


def _results(path, mujoco: str | None) -> str:
    config = EvalConfig(agent="random", num_chains=1).to_json()
    record = {"config": config, "sr": [0.0] * 5, "avg_len": 0.0, "num_chains": 1}
    if mujoco is not None:
        record["versions"] = {**versions(), "mujoco": mujoco}
    path.write_text(json.dumps(record))
    return str(path)


def test_compare_warns_when_results_come_from_different_mujoco_versions(tmp_path, capsys):
    same = [_results(tmp_path / f"s{i}.json", MUJOCO) for i in range(2)]
    assert cli.compare_main(same) == 0
    assert "warning" not in capsys.readouterr().err
    old = _results(tmp_path / "old.json", "3.2.0")
    assert cli.compare_main([*same, old]) == 0
    err = capsys.readouterr().err
    assert "different mujoco versions" in err and "3.2.0" in err and MUJOCO in err
    unknown = _results(tmp_path / "unknown.json", None)  # written before results carried versions
    assert cli.compare_main([same[0], unknown]) == 0
    assert "unknown" in capsys.readouterr().err
