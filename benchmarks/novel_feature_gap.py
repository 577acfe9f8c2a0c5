"""What NVSPolicy loses on its training windows when s_synth comes from the student, as at inference.

The policy trains on the teacher's s_synth: the encoding of the stored synthesized image on the
keyframes and of a blank image elsewhere. When acting it reads the student's prediction on every
frame. On windows drawn from the training set (latents from the run's cache) this prints the
action NLL and the selector's skill accuracy under both, and under a blank s_synth everywhere.
Printed, never asserted.

    python benchmarks/novel_feature_gap.py runs/nvs_noprev_c10/checkpoint.pt data/D_84n.h5 \
        --latents runs/nvs_D84/latents
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from nvs_agents.language import shared_encoder
from nvs_agents.models.heads import masked_mean
from nvs_agents.training.checkpoint import build_model, load_checkpoint
from nvs_agents.training.data import Stats, WindowDataset, open_store, to_torch
from nvs_agents.training.trainer import LATENTS, _encode_frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("data")
    ap.add_argument("--latents", type=Path, help="the latent cache folder (default: the checkpoint's run folder's)")
    ap.add_argument("--batches", type=int, default=8)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    payload = load_checkpoint(args.checkpoint)
    model = build_model(payload).eval()
    c = model.config
    if model.name != "nvspolicy" or c.novel_source != "student" or not c.disentangled:
        raise SystemExit(f"{args.checkpoint} is not an NVSPolicy with the student and the VAE")
    store = open_store(args.data)
    data = WindowDataset(store, model.frame_keys(), model.image_sizes(), model.context, shared_encoder().encode,
                         Stats.from_dict(payload["stats"]), progress=False, defer_images=True, label=c.label,
                         resample_phrasing=c.resample_phrasing, action_chunk=c.chunk)
    cache = args.latents or Path(args.checkpoint).parent / LATENTS
    _encode_frames(model, data, store, torch.device("cpu"), [cache], write=False)
    rng = np.random.default_rng(args.seed)
    rows: dict[str, dict[str, list[float]]] = {}
    with torch.no_grad():
        for _ in range(args.batches):
            b = to_torch(data.sample(rng, args.batch), torch.device("cpu"))
            s_st, r_st, _ = model._view("rgb_static", b)
            s_wr, r_wr, _ = model._view("rgb_gripper", b)
            student = model._student(s_st, r_st, s_wr, r_wr)[0]
            sources = {"teacher on keyframes, blank elsewhere (training)": model._view("rgb_novel", b)[0],
                       "student on every frame (acting)": student,
                       "blank on every frame": model._blank(s_st)}
            mask, key = b["mask"], b["keyframe"]
            targets, valid = model.action_targets(b)
            for name, s_syn in sources.items():
                feats = model._with_step_inputs(torch.cat([s_st, r_st, s_wr, r_wr, s_syn], -1), b)
                logits, params = model._heads(feats, b["lang"])
                arm, grip = model.head.nll(params, targets)
                hit = (logits.argmax(-1) == b["skill"]).float()
                row = rows.setdefault(name, {"nll": [], "all": [], "key": [], "other": []})
                row["nll"].append(float(masked_mean(arm + grip, valid)))
                for part, m in (("all", mask), ("key", mask & key), ("other", mask & ~key)):
                    row[part].append(float(masked_mean(hit, m)))
    print(f"{args.batches} x {args.batch} training windows; keyframes {data.keyframe.mean():.1%} of the frames")
    print("| s_synth | action NLL | skill accuracy | on keyframes | elsewhere |\n|---|---|---|---|---|")
    for name, row in rows.items():
        print(f"| {name} | {np.mean(row['nll']):.2f} | {np.mean(row['all']):.1%} | {np.mean(row['key']):.1%} "
              f"| {np.mean(row['other']):.1%} |")


if __name__ == "__main__":
    main()
