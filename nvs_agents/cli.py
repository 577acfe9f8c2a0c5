"""``nvs-train``: train NVSPolicy, an ablation or a baseline on a collected dataset.

Example::

    nvs-train --data data/play_D.h5 --model nvspolicy --preset cpu --seed 0 --out runs/nvspolicy_D
    nvs-train --data data/play_D.h5 --model nvspolicy --preset cpu --seed 0 --out runs/nvspolicy_D --resume
    nvs-eval --agent runs/nvspolicy_D/checkpoint.pt ...
    torchrun --standalone --nproc-per-node 2 $(which nvs-train) --data data/play_D.h5 --model state \
        --preset cpu --out runs/state_D_ddp     # data-parallel: 2 processes, the preset's batch split

Writes ``<out>/checkpoint.pt`` (the agent), ``loss.csv`` and ``loss.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
import typing
from typing import Any

from nvs_agents.models import VARIANTS
from nvs_agents.training.trainer import LR_SCHEDULES, PRESETS


def _angle(text: str) -> float | str:
    if text == "adaptive":
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--novel-angle must be 'adaptive' or degrees, got {text!r}") from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="nvs-train", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", required=True, nargs="+", metavar="FILE",
                   help="dataset file written by nvs-collect; several are read as one, e.g. data that a "
                        "later collection adds")
    p.add_argument("--model", required=True, choices=list(VARIANTS))
    p.add_argument("--preset", default="smoke", choices=list(PRESETS),
                   help="smoke: about a minute; cpu: at most about 2 h on 2 cores; full: the paper's scale")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its checkpoint")
    p.add_argument("--device", default=None, help="torch device (default: cuda if present, else cpu)")
    p.add_argument("--steps", type=int, default=None, help="override the preset's policy steps")
    p.add_argument("--ema", type=float, default=None, metavar="DECAY",
                   help="checkpoints hold the weights' exponential moving average with this decay per step "
                        "(e.g. 0.999; default: the preset's, 0: the raw weights)")
    p.add_argument("--snapshot-every", type=int, default=None, metavar="STEPS",
                   help="also keep an agent every STEPS steps in <out>/snapshots (e.g. for a learning curve)")
    p.add_argument("--lr-schedule", default=None, choices=LR_SCHEDULES,
                   help="each stage's learning rate over its steps: constant (the presets') or a half cosine "
                        "to 0; a resumed run keeps its own unless given")
    p.add_argument("--novel-angle", type=_angle, default=None,
                   help="NVSPolicy: the novel-view angle setting of the data ('adaptive' or degrees); "
                        "default: read from the dataset's collection config")
    p.add_argument("--threads", type=int, default=None, help="torch CPU threads (default: torch's choice)")
    p.add_argument("--scenes", type=_scenes, default=None,
                   help="train only on episodes of these scenes, e.g. D (D->D) or A,B,C (ABC->D); default: all")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", dest="fields",
                   help="set a top-level field of a fresh model's config, e.g. --set chunk=1 "
                        "--set previous_action=false (repeatable)")
    p.add_argument("--vae-from", default=None, metavar="CHECKPOINT",
                   help="NVSPolicy variants: start from this run's trained VAE instead of training one")
    return p


def _scenes(text: str) -> list[str]:
    scenes = [s.strip() for s in text.split(",") if s.strip()]
    if not scenes:
        raise argparse.ArgumentTypeError("give at least one scene, e.g. D or A,B,C")
    return scenes


def config_fields(model: str, items: list[str]) -> dict[str, Any]:
    """``FIELD=VALUE`` strings -> config overrides of ``model``, each value parsed as its field's type."""
    cls = VARIANTS[model][0].config_class
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    out: dict[str, Any] = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep or name not in fields:
            raise ValueError(f"--set needs FIELD=VALUE with FIELD one of {', '.join(fields)}; got {item!r}")
        kind = hints[name]
        if kind is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError(f"--set {name}: {text!r} is not true or false")
            out[name] = text.lower() in ("true", "1")
        elif kind in (int, float, str):
            try:
                out[name] = kind(text)
            except ValueError:
                raise ValueError(f"--set {name}: {text!r} is not {kind.__name__}") from None
        else:
            raise ValueError(f"--set {name}: fields of type {kind} cannot be set from the command line")
    return out



def _preset_overrides(args: argparse.Namespace) -> dict[str, Any] | None:
    """The preset fields that the command line sets (--steps, --ema, --snapshot-every, --lr-schedule)."""
    given = {"steps": args.steps, "ema": args.ema, "snapshot_every": args.snapshot_every,
             "lr_schedule": args.lr_schedule}
    return {k: v for k, v in given.items() if v is not None} or None


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    import torch

    from nvs_agents.training.trainer import train

    if args.threads:
        torch.set_num_threads(args.threads)
    model_overrides = {}
    if args.novel_angle is not None:
        if VARIANTS[args.model][0].name != "nvspolicy":
            print("nvs-train: --novel-angle applies to the nvspolicy models only", file=sys.stderr)
            return 2
        model_overrides["novel_angle"] = args.novel_angle
    try:
        model_overrides.update(config_fields(args.model, args.fields))
    except ValueError as exc:
        print(f"nvs-train: {exc}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    try:
        data = args.data[0] if len(args.data) == 1 else args.data
        ckpt = train(data, args.model, args.preset, args.seed, args.out, args.resume, device=args.device,
                     preset_overrides=_preset_overrides(args), model_overrides=model_overrides,
                     scenes=args.scenes, vae_from=args.vae_from)
    except (FileExistsError, FileNotFoundError, ValueError, RuntimeError) as exc:
        print(f"nvs-train: {exc}", file=sys.stderr)
        return 2
    if os.environ.get("RANK", "0") == "0":  # under torchrun, once
        print(f"nvs-train: {args.model} done in {time.perf_counter() - t0:.0f} s -> {ckpt}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
