"""Deprecated alias of :mod:`nvs_envs.evaluation`, kept for one release.

``nvs_envs.benchmark`` and its modules (``nvs_envs.benchmark.runner``, ``.agents``, ``.cli``, ...)
are the very objects of ``nvs_envs.evaluation``; importing them warns once.
"""

from __future__ import annotations

import importlib
import sys
import warnings

import nvs_envs.evaluation as _evaluation
from nvs_envs.evaluation import *  # noqa: F403 - the old names are the new objects
from nvs_envs.evaluation import __all__  # noqa: F401

MODULES = ("agents", "chain_env", "cli", "eval_reset", "results", "runner", "sequences", "tasks_eval", "video")

warnings.warn("nvs_envs.benchmark is deprecated and will be removed in the next release; "
              "import nvs_envs.evaluation instead", DeprecationWarning, stacklevel=2)

for _name in MODULES:
    _module = importlib.import_module(f"{_evaluation.__name__}.{_name}")
    sys.modules[f"{__name__}.{_name}"] = _module
    globals()[_name] = _module
