"""nvs-train under torchrun: two gloo processes train the model one process trains with the same batch."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")
from nvs_agents.models import make_model  # noqa: E402
from nvs_agents.training.checkpoint import load_checkpoint  # noqa: E402
from nvs_envs.data.collector import CollectConfig, collect  # noqa: E402
from nvs_envs.evaluation.tasks_eval import TaskEvalConfig, evaluate_tasks  # noqa: E402

TORCHRUN = shutil.which("torchrun", path=str(Path(sys.executable).parent)) or shutil.which("torchrun")
pytestmark = [pytest.mark.slow, pytest.mark.skipif(TORCHRUN is None, reason="torchrun is not installed")]


def _train(data: Path, out: Path, steps: int, processes: int, resume: bool = False) -> subprocess.CompletedProcess:
    launcher = [TORCHRUN, "--standalone", "--nproc-per-node", str(processes), "-m"] if processes > 1 else \
        [sys.executable, "-m"]
    cmd = [*launcher, "nvs_agents.cli", "--data", str(data), "--model", "state", "--preset", "smoke",
           "--steps", str(steps), "--set", "dropout=0", "--threads", "1", "--out", str(out)]
    return subprocess.run(cmd + (["--resume"] if resume else []), capture_output=True, text=True, timeout=300)


def _weights(path: Path) -> dict[str, torch.Tensor]:
    return {k: v for k, v in load_checkpoint(path)["state_dict"].items() if v.is_floating_point() and "feat_" not in k}


def test_two_processes_take_the_steps_of_one_with_the_same_batch_and_resume(tmp_path):
    data = tmp_path / "led.h5"
    collect(CollectConfig(scenes=("D",), seed=0, tasks=("turn_on_led", "turn_off_led"), tasks_per_episode=2,
                          cycle_tasks=True, images=False), data, per_task=4, progress=False)
    one = _train(data, tmp_path / "one", 10, 1)
    assert one.returncode == 0, one.stderr[-2000:]
    first = _train(data, tmp_path / "two", 6, 2)
    assert first.returncode == 0, first.stderr[-2000:]
    wrong = _train(data, tmp_path / "two", 10, 1, resume=True)
    assert wrong.returncode == 2 and "trained in 2 process(es)" in wrong.stderr and "torchrun" in wrong.stderr
    resumed = _train(data, tmp_path / "two", 10, 2, resume=True)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    payload = load_checkpoint(tmp_path / "two" / "checkpoint.pt")
    assert payload["metadata"]["processes"] == 2 and payload["train"]["steps"]["policy"] == 10
    assert len(payload["train"]["ranks"]) == 2
    # the two runs' weights after 10 steps: apart by a small fraction of how far training moved them (the
    # shards normalise their masked losses on their own); processes that do not average gradients are
    # about 0.5 apart on this measure
    w1, w2 = _weights(tmp_path / "one" / "checkpoint.pt"), _weights(tmp_path / "two" / "checkpoint.pt")
    torch.manual_seed(0)
    w0 = {k: v for k, v in make_model("state", dropout=0.0).state_dict().items() if k in w1}
    moved = sum((w1[k] - w0[k]).pow(2).sum() for k in w1).sqrt()
    apart = sum((w2[k] - w1[k]).pow(2).sum() for k in w1).sqrt()
    assert moved > 0 and apart / moved < 0.2, float(apart / moved)
    rows = {name: (tmp_path / name / "loss.csv").read_text().splitlines() for name in ("one", "two")}
    assert [r.split(",")[:2] for r in rows["one"]] == [r.split(",")[:2] for r in rows["two"]]  # the same steps
    results = evaluate_tasks(TaskEvalConfig(agent=str(tmp_path / "two" / "checkpoint.pt"), starts=1,
                                            tasks=("turn_on_led",), ep_len=5), None, workers=0, progress=False)
    assert results["episodes"] == 1 and results["per_task"]["turn_on_led"]["starts"] == 1
