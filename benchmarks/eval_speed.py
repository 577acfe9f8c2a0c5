"""Evaluation throughput: chains per minute by agent, backend, workers and batch (printed, not asserted).

    python benchmarks/eval_speed.py                                   # everything below, about 15 min
    python benchmarks/eval_speed.py --agents nvspolicy --num-chains 32 --batch 1 16
    python benchmarks/eval_speed.py --agents expert --backends local ray --num-chains 30
    python benchmarks/eval_speed.py --agents nvspolicy --checkpoint runs/nvspolicy/checkpoint.pt

Rows, each in a fresh results folder, all in one run so that they share the machine's load:

- ``random`` and ``expert`` (state observations) with 1 and 2 workers, on each backend of
  ``--backends`` (``ray`` where it imports): the Ray backend's overhead against local processes;
- ``nvspolicy`` (rgb observations): an NVSPolicy checkpoint at the paper's sizes, with 1 and 2
  workers, one env per worker (``--batch 1``, the per-env loop) and several envs stepped
  together with one forward pass per step (``--batch 16``). Without ``--checkpoint`` the
  weights are untrained: speed does not depend on them, and every chain then runs its first
  subtask's full EP_LEN steps, as today's learned agents mostly do.

The time includes starting the workers and loading the agent, as a user sees it; ``--repeat R``
prints the best of R runs (on a shared machine the best is the least disturbed). Ratios are
only meaningful between rows of one run.
"""

from __future__ import annotations

import argparse
import importlib.util
import os
import tempfile
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

from nvs_envs.evaluation import EvalConfig, evaluate  # noqa: E402
from nvs_envs.pool import Backend  # noqa: E402


def untrained_nvspolicy(path: Path) -> Path:
    """An NVSPolicy checkpoint with the default config and freshly initialised weights."""
    import numpy as np
    import torch

    from nvs_agents.models import make_model
    from nvs_agents.training.checkpoint import save_checkpoint
    from nvs_agents.training.data import Stats

    torch.manual_seed(0)
    zeros, ones = np.zeros(7, np.float32), np.ones(7, np.float32)
    stats = Stats(zeros, ones, -ones, ones, np.zeros(15, np.float32), np.ones(15, np.float32))
    return save_checkpoint(path, make_model("nvspolicy"), "nvspolicy", stats.to_dict())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-chains", type=int, default=32)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--agents", nargs="+", default=["random", "expert", "nvspolicy"],
                        help="random, expert, nvspolicy (the checkpoint below) or any agent spec")
    parser.add_argument("--checkpoint", default=None, help="the nvspolicy checkpoint (default: untrained weights)")
    parser.add_argument("--batch", type=int, nargs="+", default=[1, 16],
                        help="envs per worker for the learned agent (built-in agents run with 1)")
    parser.add_argument("--backends", nargs="+", default=["local", "ray"], choices=["local", "ray"],
                        help="backends for the built-in agents (ray is skipped where it does not import)")
    parser.add_argument("--repeat", type=int, default=1, help="runs per setting; the fastest is printed")
    args = parser.parse_args()
    backends = [b for b in args.backends if b == "local" or importlib.util.find_spec("ray") is not None]
    with tempfile.TemporaryDirectory() as tmp:
        rows = []
        for agent in args.agents:
            if agent in ("random", "expert"):
                rows += [(agent, agent, "state", b, w, 1) for b in backends for w in args.workers]
                continue
            spec = agent
            if agent == "nvspolicy":
                spec = args.checkpoint or str(untrained_nvspolicy(Path(tmp) / "nvspolicy.pt"))
            rows += [(agent, spec, "rgb", "local", w, b) for b in args.batch for w in args.workers]
        print(f"{'agent':10s} {'obs':5s} {'backend':7s} {'workers':>7s} {'batch':>5s} {'chains':>6s} {'wall s':>7s} "
              f"{'chains/min':>10s} {'avg len':>7s}", flush=True)
        for name, spec, obs_mode, backend, workers, batch in rows:
            config = EvalConfig(agent=spec, num_chains=args.num_chains, obs_mode=obs_mode)
            runs = []
            for _ in range(max(1, args.repeat)):
                with tempfile.TemporaryDirectory() as out:
                    runs.append(evaluate(config, out, workers=workers, progress=False, backend=Backend(backend),
                                         batch=batch))
            res = max(runs, key=lambda r: r["timing"]["chains_per_minute"])
            t = res["timing"]
            print(f"{name:10s} {obs_mode:5s} {backend:7s} {workers:7d} {batch:5d} {t['chains_run']:6d} "
                  f"{t['wall_s']:7.1f} {t['chains_per_minute']:10.1f} {res['avg_len']:7.2f}", flush=True)


if __name__ == "__main__":
    main()
