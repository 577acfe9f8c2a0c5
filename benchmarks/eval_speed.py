"""Evaluation throughput: chains per minute with 1 and 2 workers (printed, not asserted).

    python benchmarks/eval_speed.py --num-chains 20
    python benchmarks/eval_speed.py --num-chains 20 --obs-mode rgb --agents random

Runs the random agent and, if ``nvs_envs.experts`` imports, the scripted expert, on the first N
chains of scene D, in a fresh results folder each time. The time includes starting the workers,
as a user sees it; with ``--repeat R`` the best of R runs is printed (on a shared machine the
best is the least disturbed). A random agent fails its first subtask, so each of its chains is one full
EP_LEN-step subtask; an expert chain runs up to five shorter ones.
"""

from __future__ import annotations

import argparse
import os
import tempfile

os.environ.setdefault("MUJOCO_GL", "egl")

from nvs_envs.envs.desk_env import OBS_MODES  # noqa: E402
from nvs_envs.evaluation import EvalConfig, evaluate  # noqa: E402


def _expert_available() -> bool:
    try:
        from nvs_envs.experts import ExpertAgent  # noqa: F401
    except ImportError:
        return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--num-chains", type=int, default=20)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--obs-mode", default="state", choices=OBS_MODES)
    parser.add_argument("--agents", nargs="+", default=["random", "expert"])
    parser.add_argument("--repeat", type=int, default=1, help="runs per setting; the fastest is printed")
    args = parser.parse_args()
    agents = [a for a in args.agents if a != "expert" or _expert_available()]
    print(f"{'agent':8s} {'obs_mode':8s} {'workers':>7s} {'chains':>6s} {'wall s':>7s} {'chains/min':>10s} "
          f"{'avg len':>7s}")
    for agent in agents:
        for workers in args.workers:
            config = EvalConfig(agent=agent, num_chains=args.num_chains, obs_mode=args.obs_mode)
            runs = []
            for _ in range(max(1, args.repeat)):
                with tempfile.TemporaryDirectory() as out:
                    runs.append(evaluate(config, out, workers=workers, progress=False))
            res = max(runs, key=lambda r: r["timing"]["chains_per_minute"])
            t = res["timing"]
            print(f"{agent:8s} {args.obs_mode:8s} {workers:7d} {t['chains_run']:6d} {t['wall_s']:7.1f} "
                  f"{t['chains_per_minute']:10.1f} {res['avg_len']:7.2f}", flush=True)


if __name__ == "__main__":
    main()
