"""``nvs-eval`` (the 5-chain evaluation) and ``nvs-compare`` (a table of several results).

    nvs-eval --agent expert --num-chains 100 --workers 2 --out outputs/expert_D
    nvs-eval --agent outputs/nvspolicy/ckpt.pt --scene D --nvs --out outputs/nvs_D_s0 --seed 0
    nvs-eval --agent runs/D/nvspolicy_no_pd/checkpoint.pt --nvs --novel-backend fused --out outputs/no_pd_fused
    nvs-eval --agent expert --out outputs/expert_D --resume        # finish a killed run
    nvs-eval --agent expert --workers 8 --backend ray --address 127.0.0.1:6379 --out outputs/expert_D
    nvs-eval --agent runs/state_D/checkpoint.pt --protocol tasks --starts 20 --obs-mode state   # per task
    nvs-eval --agent runs/nvspolicy/checkpoint.pt --workers 2 --batch 16   # 16 envs per worker, one forward
    nvs-compare "NVSPolicy=outputs/nvs_D_s*/results.json" "HULC=outputs/hulc_D_s*/results.json"
"""

from __future__ import annotations

import argparse
import glob
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import OBS_MODES
from nvs_envs.evaluation.agents import BUILTIN_AGENTS, default_obs_mode
from nvs_envs.evaluation.results import compare_table, format_table
from nvs_envs.evaluation.runner import NVS_WRAPPER, PHRASINGS, EvalConfig, WrapperSpec, evaluate
from nvs_envs.evaluation.sequences import NUM_CHAINS
from nvs_envs.evaluation.tasks_eval import TaskEvalConfig, evaluate_tasks, format_tasks_table
from nvs_envs.pool import add_backend_arguments, backend_from
from nvs_envs.provenance import differing
from nvs_envs.scene.variants import SCENES


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nvs-eval", description="CALVIN's long-horizon 5-chain evaluation on the desk.",
                                formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__)
    p.add_argument("--agent", default="expert",
                   help=f"{' | '.join(BUILTIN_AGENTS)} | a checkpoint path (needs nvs-desk[agents]) | module:factory "
                        "(default: expert)")
    p.add_argument("--num-chains", type=int, default=NUM_CHAINS,
                   help=f"the first N of the {NUM_CHAINS} fixed chains (default: all)")
    p.add_argument("--workers", type=int, default=1,
                   help="worker processes (or Ray actors); 0 runs in this process (default: 1)")
    p.add_argument("--batch", type=int, default=1, metavar="B",
                   help="envs each worker steps together, with one agent call per step for all of them: a learned "
                        "agent's batched forward pass (default: 1; the results do not depend on it)")
    add_backend_arguments(p)
    p.add_argument("--scene", default="D", type=str.upper, choices=list(SCENES), help="scene (default: D)")
    p.add_argument("--out", default=None, help="results folder (default: outputs/eval_<agent>_<scene>)")
    p.add_argument("--resume", action="store_true", help="continue the results in --out, skipping finished chains")
    p.add_argument("--video", type=int, default=0, metavar="K", help="record MP4s of the first K chains")
    p.add_argument("--ep-len", type=int, default=EP_LEN, help=f"steps allowed per subtask (default: {EP_LEN})")
    p.add_argument("--phrasing", default="eval", choices=PHRASINGS, help="instruction set (default: eval)")
    p.add_argument("--seed", type=int, default=0,
                   help="seed of the block yaws, phrasings and a stochastic agent (default: 0)")
    p.add_argument("--nvs", action="store_true", help="wrap the env with the novel-view observation wrapper")
    p.add_argument("--novel-backend", default=None, metavar="NAME",
                   help="with --nvs: the wrapper's synthesis backend (warp, fused, ...; default: the wrapper's), "
                        "which an NVSPolicy w/o PD agent then reads")
    p.add_argument("--obs-mode", default=None, choices=OBS_MODES,
                   help="observation mode (default: what the agent reads: state for expert, random and "
                        "checkpoints of state models, else rgb; rgb with --nvs)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--protocol", default="chains", choices=("chains", "tasks"),
                   help="chains: CALVIN's 5-task chains; tasks: each task from --starts sampled starts, a per-task "
                        "table (default: chains)")
    p.add_argument("--starts", type=int, default=20, help="tasks protocol: sampled starts per task (default: 20)")
    return p


def _wrappers(args: argparse.Namespace) -> tuple[WrapperSpec, ...]:
    """The run's wrappers: the novel-view wrapper with --nvs, on --novel-backend's backend if given."""
    if args.novel_backend is None:
        return (NVS_WRAPPER,) if args.nvs else ()
    from nvs_envs.nvs import available_backends

    if not args.nvs:
        raise ValueError("--novel-backend sets the backend of the novel-view wrapper: add --nvs")
    if args.novel_backend not in available_backends():
        raise ValueError(f"unknown --novel-backend {args.novel_backend!r}; available: "
                         f"{', '.join(available_backends())}")
    return (WrapperSpec(NVS_WRAPPER.target, {"backend": args.novel_backend}),)


def _default_out(agent: str, scene: str) -> Path:
    name = agent if agent in BUILTIN_AGENTS else Path(agent).stem.replace(":", "_")
    return Path("outputs") / f"eval_{name}_{scene}"


def main(argv: Sequence[str] | None = None) -> int:
    """``nvs-eval``: run or resume an evaluation, print the table, write results.json and results.png."""
    args = _parser().parse_args(argv)
    try:
        obs_mode = args.obs_mode or ("rgb" if args.nvs else default_obs_mode(args.agent))
    except (ValueError, FileNotFoundError, ImportError) as exc:
        print(f"nvs-eval: error: {exc}", file=sys.stderr)
        return 2
    if args.protocol == "tasks":
        return _tasks_main(args, obs_mode)
    try:
        config = EvalConfig(agent=args.agent, num_chains=args.num_chains, scene=args.scene, ep_len=args.ep_len,
                            phrasing=args.phrasing, obs_mode=obs_mode, seed=args.seed, wrappers=_wrappers(args))
        out = Path(args.out) if args.out else _default_out(args.agent, args.scene)
        results = evaluate(config, out, workers=args.workers, resume=args.resume, video=args.video,
                           progress=not args.no_progress, backend=backend_from(args), batch=args.batch)
    except (ValueError, FileNotFoundError, FileExistsError, ImportError) as exc:
        print(f"nvs-eval: error: {exc}", file=sys.stderr)
        return 2
    title = f"{args.agent} on scene {args.scene} ({args.phrasing} phrasing, seed {args.seed})"
    print(format_table(results, title=title))
    timing = results["timing"]
    if timing["chains_per_minute"]:
        print(f"\n{timing['chains_run']} chains in {timing['wall_s']:.1f} s with {timing['workers']} "
              f"{timing['backend']} worker(s) of {timing['batch']} env(s): "
              f"{timing['chains_per_minute']:.1f} chains/min")
    print(f"results: {out / 'results.json'}, {out / 'results.png'}, {out / 'chains.jsonl'}")
    return 0


def _tasks_main(args: argparse.Namespace, obs_mode: str) -> int:
    """``nvs-eval --protocol tasks``: the per-task table, tasks.json and tasks.png."""
    try:
        config = TaskEvalConfig(agent=args.agent, starts=args.starts, scene=args.scene, ep_len=args.ep_len,
                                phrasing=args.phrasing, obs_mode=obs_mode, seed=args.seed, wrappers=_wrappers(args))
        out = Path(args.out) if args.out else Path(f"{_default_out(args.agent, args.scene)}_tasks")
        results = evaluate_tasks(config, out, workers=args.workers, resume=args.resume,
                                 progress=not args.no_progress, backend=backend_from(args), batch=args.batch)
    except (ValueError, FileNotFoundError, FileExistsError, ImportError) as exc:
        print(f"nvs-eval: error: {exc}", file=sys.stderr)
        return 2
    print(format_tasks_table(results, title=f"{args.agent} on scene {args.scene}, {args.starts} starts per task "
                                            f"({args.phrasing} phrasing, seed {args.seed})"))
    print(f"results: {out / 'tasks.json'}, {out / 'tasks.png'}, {out / 'episodes.jsonl'}")
    return 0


def _label(results: dict[str, Any]) -> str:
    cfg = results["config"]
    agent = cfg["agent"] if cfg["agent"] in BUILTIN_AGENTS else Path(cfg["agent"]).parent.name or cfg["agent"]
    nvs = "+nvs" if cfg.get("wrappers") else ""
    return f"{agent}{nvs} ({cfg['scene']}, {cfg['phrasing']})"


def compare_main(argv: Sequence[str] | None = None) -> int:
    """``nvs-compare``: one markdown table of several results.json, mean ± std over runs of a label."""
    p = argparse.ArgumentParser(prog="nvs-compare", description=compare_main.__doc__)
    p.add_argument("results", nargs="+",
                   help="results.json paths or globs, optionally LABEL=PATH_OR_GLOB (e.g. one label for the "
                        "checkpoints of one method's seeds); unlabelled runs are grouped by agent spec, "
                        "wrappers, scene and phrasing, so seeds of a built-in agent form one row")
    p.add_argument("--out", default=None, help="also write the table to this markdown file")
    args = p.parse_args(argv)
    groups: dict[str, list[dict[str, Any]]] = {}
    made_with: dict[str, dict[str, Any] | None] = {}
    for item in args.results:
        label, _, pattern = item.partition("=") if "=" in item else ("", "", item)
        paths = sorted(glob.glob(pattern)) or [pattern]
        for path in paths:
            try:
                results = json.loads(Path(path).read_text())
            except (OSError, json.JSONDecodeError) as exc:
                print(f"nvs-compare: error: cannot read results {path!r}: {exc}", file=sys.stderr)
                return 2
            if not {"sr", "avg_len", "num_chains", "config"} <= set(results):
                print(f"nvs-compare: error: {path!r} is not an nvs-eval results.json", file=sys.stderr)
                return 2
            groups.setdefault(label or _label(results), []).append(results)
            made_with[path] = results.get("versions")
    mismatch = differing(made_with, "mujoco")
    if mismatch:
        listed = ", ".join(f"{path}: {version}" for path, version in mismatch.items())
        print(f"nvs-compare: warning: these results were made with different mujoco versions ({listed}); "
              "physics differs between releases, so their rows are not strictly comparable", file=sys.stderr)
    table = compare_table(groups)
    print(table)
    if args.out:
        Path(args.out).write_text(table + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
