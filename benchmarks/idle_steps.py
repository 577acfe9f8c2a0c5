"""How much of a data set's annotated steps the expert spends idle, and for how long at a time.

An idle step (``nvs_agents.training.data.idle_steps``) is one where no dimension of the
expert's clean arm action exceeds a threshold and its gripper command stays as it is: at 0 its
holds (a timer, the fingers closing), at about 0.15 also its corrections of the action noise
while a move's end waits for the target to settle. The state does not show when such a wait
ends, which is what ``--set drop_idle=true`` answers. Printed per threshold: the share of
annotated steps, the share in steps 2-29 of an annotation, and the lengths of the idle runs.

    python benchmarks/idle_steps.py data/D_state.h5 --idle-action 0 0.15
"""

from __future__ import annotations

import argparse

import numpy as np

from nvs_agents.training.data import idle_steps, open_store
from nvs_agents.training.state_data import StateDataset


def run_lengths(idle: np.ndarray, index: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Lengths of the runs of consecutive idle steps, a run ending where its annotation does."""
    joined = np.r_[False, (np.diff(index) == 1) & (t[1:] > 0)]  # the step before is in the same annotation
    starts = idle & ~(joined & np.r_[False, idle[:-1]])
    run_id = np.cumsum(starts)[idle]
    return np.bincount(run_id)[1:]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", help="a data set with robot_obs, scene_obs and clean_actions")
    ap.add_argument("--idle-action", type=float, nargs="+", default=[0.0, 0.15],
                    help="thresholds on the largest clean arm action (default: 0 0.15)")
    args = ap.parse_args()
    with open_store(args.data) as store:
        data = StateDataset(store, lambda texts: np.zeros((len(texts), 1), np.float32), chunk=1)
    early = (data.t >= 2) & (data.t < 30)
    print(f"{args.data}: {data.n_frames:,} annotated steps")
    print("| idle_action | idle steps | in steps 2-29 | runs | run length p50 / p90 / p99 / max |")
    print("|---|---|---|---|---|")
    for threshold in args.idle_action:
        idle = idle_steps(data.targets[:, 0], data.robot_obs, threshold)
        runs = run_lengths(idle, data.index, data.t)
        p = np.percentile(runs, [50, 90, 99]) if len(runs) else np.zeros(3)
        print(f"| {threshold:g} | {100 * idle.mean():.1f} % | {100 * idle[early].mean():.1f} % | {len(runs):,} | "
              f"{p[0]:.0f} / {p[1]:.0f} / {p[2]:.0f} / {runs.max() if len(runs) else 0} |")


if __name__ == "__main__":
    main()
