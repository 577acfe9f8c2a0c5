"""Metrics of finished chains, the CALVIN-style table, the results plot and the comparison table.

A chain record (one line of ``chains.jsonl``) holds ``chain``, ``tasks``, ``length`` (0..5
consecutive successes), ``steps`` (steps spent on each attempted subtask) and ``reason`` (why
the chain stopped: ``None`` when all tasks succeeded, else ``timeout``, ``agent_error: ...``,
``agent_nan``, ``agent_bad_shape: ...``, ``env_error: ...``, ``worker_died``).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from nvs_envs.evaluation.sequences import CHAIN_LEN


def reason_kind(reason: str) -> str:
    """The kind of a failure reason: the part before ':' (``agent_error: ValueError: ...`` -> ``agent_error``)."""
    return reason.split(":", 1)[0]


def success_rates(lengths: Sequence[int], horizon: int = CHAIN_LEN) -> list[float]:
    """SR(i) for i = 1..horizon: the fraction of chains with at least i successes in a row."""
    arr = np.asarray(lengths)
    return [float(np.mean(arr >= i)) if arr.size else 0.0 for i in range(1, horizon + 1)]


def summarize(records: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """Average length, SR@1..5, per-task successes / attempts and stop reasons of chain records."""
    recs = sorted(records, key=lambda r: r["chain"])
    lengths = [int(r["length"]) for r in recs]
    per_task: dict[str, dict[str, float]] = {}
    for r in recs:
        for k, task in enumerate(r["tasks"][:r["length"] + (r["reason"] is not None)]):
            entry = per_task.setdefault(task, {"successes": 0, "attempts": 0})
            entry["attempts"] += 1
            entry["successes"] += int(k < r["length"])
    for entry in per_task.values():
        entry["rate"] = entry["successes"] / entry["attempts"]
    kinds = Counter(reason_kind(r["reason"]) for r in recs if r["reason"] is not None)
    examples: dict[str, str] = {}
    for r in recs:
        if r["reason"] is not None:
            examples.setdefault(reason_kind(r["reason"]), r["reason"])
    return {
        "num_chains": len(recs),
        "avg_len": float(np.mean(lengths)) if lengths else 0.0,
        "sr": success_rates(lengths),
        "per_task": dict(sorted(per_task.items())),
        "completed_chains": sum(r["reason"] is None for r in recs),
        "failure_reasons": dict(sorted(kinds.items())),
        "failure_examples": dict(sorted(examples.items())),
    }


def format_table(summary: Mapping[str, Any], title: str = "") -> str:
    """The CALVIN-style report: SR by number of instructions in a row, average length, per task."""
    sr = summary["sr"]
    lines = [title] if title else []
    lines += [
        f"chains: {summary['num_chains']}   average length: {summary['avg_len']:.3f}",
        "| tasks in a row | " + " | ".join(str(i) for i in range(1, len(sr) + 1)) + " | Avg. Len. |",
        "|---" * (len(sr) + 2) + "|",
        "| success rate | " + " | ".join(f"{100 * s:.1f}%" for s in sr) + f" | {summary['avg_len']:.2f} |",
        "",
        f"{'task':28s} {'success':>8s} {'attempts':>9s} {'rate':>7s}",
    ]
    for task, e in summary["per_task"].items():
        lines.append(f"{task:28s} {e['successes']:8d} {e['attempts']:9d} {100 * e['rate']:6.1f}%")
    reasons = ", ".join(f"{k} {v}" for k, v in summary["failure_reasons"].items()) or "none"
    lines += ["", f"all 5 done: {summary['completed_chains']} chains; failures: {reasons}"]
    for kind, example in summary.get("failure_examples", {}).items():
        if kind != "timeout":
            lines.append(f"  e.g. {example}")
    return "\n".join(lines)


def plot_results(summary: Mapping[str, Any], path: str | Path, title: str = "") -> None:
    """PNG with the success rate by horizon (left) and each task's success rate (right)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sr = summary["sr"]
    tasks = list(summary["per_task"])
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(13, max(4.0, 0.22 * len(tasks) + 1)),
                                   gridspec_kw={"width_ratios": [1, 1.6]})
    ax1.bar(range(1, len(sr) + 1), [100 * s for s in sr], color="tab:blue")
    ax1.set(xlabel="tasks completed in a row", ylabel="success rate (%)", ylim=(0, 100),
            title=f"avg length {summary['avg_len']:.2f} over {summary['num_chains']} chains")
    for i, s in enumerate(sr, 1):
        ax1.text(i, 100 * s + 1, f"{100 * s:.1f}", ha="center", fontsize=8)
    rates = [100 * summary["per_task"][t]["rate"] for t in tasks]
    ax2.barh(range(len(tasks)), rates, color="tab:green")
    ax2.set_yticks(range(len(tasks)), [f"{t} ({summary['per_task'][t]['attempts']})" for t in tasks], fontsize=7)
    ax2.invert_yaxis()
    ax2.set(xlabel="success rate (%) (attempts)", xlim=(0, 100), title="per task")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _mean_std(values: Sequence[float], scale: float, digits: int) -> str:
    arr = np.asarray(values, dtype=float) * scale
    if arr.size == 1:
        return f"{arr[0]:.{digits}f}"
    return f"{arr.mean():.{digits}f} ± {arr.std(ddof=1):.{digits}f}"


def compare_table(groups: Mapping[str, Sequence[Mapping[str, Any]]]) -> str:
    """Markdown table, one row per label: SR@1..5 (%) and average length, mean ± std over runs."""
    horizon = max((len(r["sr"]) for runs in groups.values() for r in runs), default=CHAIN_LEN)
    header = ["method", "runs", "chains", *(str(i) for i in range(1, horizon + 1)), "Avg. Len."]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for label, runs in groups.items():
        chains = sorted({int(r["num_chains"]) for r in runs})
        cells = [label, str(len(runs)), "/".join(map(str, chains))]
        cells += [_mean_std([r["sr"][i] for r in runs], 100, 1) + "%" for i in range(horizon)]
        cells.append(_mean_std([r["avg_len"] for r in runs], 1, 2))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
