"""The experts' actions are pinned: a few episodes of each skill family, regular and with the
play-data noise, hash to the recorded value on the reference numerics (numpy's and OpenBLAS's AVX2
kernels, see ``benchmarks/expert_hash.py``). A refactor of the experts must keep it; a change of
behaviour re-records it (and ``benchmarks/expert_hash.py`` over all tasks and scenes)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

_SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "expert_hash.py"
_spec = importlib.util.spec_from_file_location("expert_hash", _SCRIPT)
expert_hash = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(expert_hash)

TASKS = ("lift_red_block_slider", "push_blue_block_right", "place_in_drawer", "open_drawer", "turn_on_lightbulb")
PINNED = "a2c801ecaecb1c5c47a563cb4345321d6e3507f8106c868ca052d9fe35b7d13f"


@pytest.mark.skipif(not expert_hash.reference_numerics_available(),
                    reason="the pinned digest was recorded on AVX2 kernels, which this CPU lacks")
def test_expert_actions_hash_to_the_pinned_value():
    run = subprocess.run([sys.executable, str(_SCRIPT), "--reference-numerics", "--scenes", "A", "D",
                          "--seeds", "1", "--tasks", *TASKS], capture_output=True, text=True, check=True)
    digest, episodes = run.stdout.split()[:2]
    assert int(episodes) == 2 * 2 * len(TASKS)
    assert digest == PINNED
