"""How much a state policy's actions lean on each step input, on its own training frames.

Behaviour cloning from a history can learn to copy the action of the step before, which is
nearly the label, instead of reading the state (Wen et al., NeurIPS 2020); closed loop such a
policy stands still or keeps moving past its target. On frames drawn from a data set this
prints, for a ``--model state`` checkpoint, the mean |arm translation| that it predicts (the
mode of its first chunk step) and its L1 distance to the labels, with all inputs and with the
previous action, the command lag or the time input set to zero. A copycat's motion vanishes
without its previous action. Printed, never asserted.

    python benchmarks/step_input_reliance.py pretrained:state data/D_state.h5
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from nvs_agents.language import shared_encoder
from nvs_agents.training.checkpoint import build_model, load_checkpoint
from nvs_agents.training.data import open_store
from nvs_agents.training.state_data import StateDataset
from nvs_envs.evaluation.agents import checkpoint_file

INPUTS = {"all inputs": None, "previous action = 0": "prev_action", "command lag = 0": "lag", "time = 0": "t"}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a state policy: a path or pretrained:NAME")
    ap.add_argument("data", help="a data set with robot_obs, scene_obs and clean_actions")
    ap.add_argument("--frames", type=int, default=20_000, help="annotated frames drawn at random")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    torch.set_num_threads(1)
    model = build_model(load_checkpoint(checkpoint_file(args.checkpoint) or args.checkpoint)).eval()
    if model.name != "state":
        raise SystemExit(f"{args.checkpoint} holds a {model.name!r} model; this reads state policies")
    encoder = shared_encoder()
    data = StateDataset(open_store(args.data), encoder.encode, model.config.chunk, label=model.config.label)
    batch = {k: torch.as_tensor(np.asarray(v)) for k, v in
             data.sample(np.random.default_rng(args.seed), args.frames).items()}
    label = batch["actions"][:, 0, :3]
    print(f"{args.frames} frames of {args.data}; mean |label translation| {label.abs().mean():.3f}")
    print("| inputs | mean abs predicted translation | L1 to the label |")
    print("|---|---|---|")
    for name, key in INPUTS.items():
        step = {k: batch[k] for k in ("prev_action", "lag", "t")}
        if key is not None:
            step[key] = torch.zeros_like(step[key])
        with torch.no_grad():
            x = model.inputs({**batch, **step})
            pred = model.predict_chunk(x, batch["lang"].float())[:, 0, :3]
        print(f"| {name} | {pred.abs().mean():.3f} | {(pred - label).abs().mean():.3f} |", flush=True)


if __name__ == "__main__":
    main()
