"""Per-task success against training steps, from the tasks protocol's results of checkpoints
taken along one run: a table and a PNG, overall and per skill family.

    python benchmarks/learning_curve.py 20000=runs/tasks_20k/tasks.json 30000=runs/tasks_30k/tasks.json \
        --title "state policy, D" --out docs/img/state_curve.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

FAMILIES = {  # task-name prefixes of each skill family
    "articulations (door, drawer, LED, lightbulb)": ("move_slider", "open_drawer", "close_drawer", "turn_"),
    "block lifts and places": ("lift_", "place_", "stack_block", "unstack_block", "push_into_drawer"),
    "block pushes and turns": ("push_red", "push_blue", "push_pink", "rotate_"),
}


def family_rates(per_task: dict[str, dict]) -> dict[str, float]:
    """Mean success of each skill family and of all tasks."""
    out = {"all tasks": sum(e["successes"] for e in per_task.values()) / sum(e["starts"] for e in per_task.values())}
    for family, prefixes in FAMILIES.items():
        tasks = [t for t in per_task if t.startswith(prefixes)]
        out[family] = sum(per_task[t]["successes"] for t in tasks) / sum(per_task[t]["starts"] for t in tasks)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("points", nargs="+", metavar="STEPS=TASKS_JSON",
                   help="training steps and that checkpoint's tasks.json")
    p.add_argument("--title", default="per-task success")
    p.add_argument("--out", type=Path, default=Path("outputs/learning_curve.png"))
    a = p.parse_args()
    rows = []
    for point in a.points:
        steps, sep, path = point.partition("=")
        if not sep or not steps.isdigit():
            p.error(f"a point is STEPS=TASKS_JSON, got {point!r}")
        results = json.loads(Path(path).read_text())
        rows.append((int(steps), family_rates(results["per_task"]), results["config"]["starts"]))
    rows.sort()
    names = list(rows[0][1])
    print("| steps | starts per task | " + " | ".join(names) + " |")
    print("|---" * (len(names) + 2) + "|")
    for steps, rates, starts in rows:
        print(f"| {steps} | {starts} | " + " | ".join(f"{100 * rates[n]:.1f} %" for n in names) + " |")
    fig, ax = plt.subplots(figsize=(7, 4))
    for name in names:
        ax.plot([r[0] for r in rows], [100 * r[1][name] for r in rows], marker="o", label=name,
                linewidth=2.5 if name == "all tasks" else 1.2)
    ax.set_xlabel("training steps")
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(a.title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(a.out, dpi=120)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
