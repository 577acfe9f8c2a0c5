"""``nvs_envs.benchmark``, the old name of ``nvs_envs.evaluation``: it warns, and its names are the new objects."""

from __future__ import annotations

import importlib
import sys

import pytest

import nvs_envs.evaluation
import nvs_envs.evaluation.cli
import nvs_envs.evaluation.runner


def test_the_old_package_warns_and_aliases_the_new_one(monkeypatch):
    for name in [m for m in sys.modules if m == "nvs_envs.benchmark" or m.startswith("nvs_envs.benchmark.")]:
        monkeypatch.delitem(sys.modules, name)
    with pytest.warns(DeprecationWarning, match="import nvs_envs.evaluation instead"):
        old = importlib.import_module("nvs_envs.benchmark")
    from nvs_envs.benchmark.runner import evaluate as old_evaluate

    assert old.EvalConfig is nvs_envs.evaluation.EvalConfig and old.evaluate is nvs_envs.evaluation.evaluate
    assert old_evaluate is nvs_envs.evaluation.runner.evaluate
    assert sys.modules["nvs_envs.benchmark.runner"] is nvs_envs.evaluation.runner
    assert importlib.import_module("nvs_envs.benchmark.cli").main is nvs_envs.evaluation.cli.main
    assert sorted(old.__all__) == sorted(nvs_envs.evaluation.__all__)
