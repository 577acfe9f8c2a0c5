"""What a mixture-head state policy weighs at each step of one start, beside the expert's actions.

A policy that stops short of its target or never leaves its start is at a fixed point: it
picks "hold still" because that is its most likely mixture component, even where the expert
moves. From one start of the per-task protocol (``nvs-eval --protocol tasks``: the same task
and start seeds) this rolls the policy out and prints, at the chosen steps, the action it sent
and the four heaviest components (weight, mean) of each arm translation dimension for the
current step; then the expert's first actions from the same start. Printed, never asserted.

    python benchmarks/action_mixture.py pretrained:state lift_red_block_table --start 2
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np
import torch

from nvs_agents.agent import load_agent
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.evaluation.agents import checkpoint_file
from nvs_envs.evaluation.tasks_eval import start_seed
from nvs_envs.experts.expert import ExpertAgent

AXES = ("x", "y", "z")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint", help="a state policy with the mixture head: a path or pretrained:NAME")
    ap.add_argument("task", help="one of the 34 tasks, e.g. lift_red_block_table")
    ap.add_argument("--start", type=int, default=0, help="the per-task protocol's start index")
    ap.add_argument("--seed", type=int, default=0, help="the per-task protocol's run seed")
    ap.add_argument("--at", default="0,1,2,5,10,20,40", help="steps to print, comma-separated")
    ap.add_argument("--expert-steps", type=int, default=6, help="expert actions printed afterwards")
    args = ap.parse_args()
    torch.set_num_threads(1)
    np.set_printoptions(precision=2, suppress=True)
    env = DeskEnv(scene="D", obs_mode="state", phrasing="eval")
    agent = load_agent(checkpoint_file(args.checkpoint) or args.checkpoint, env)
    model = agent.model
    if model.name != "state" or model.config.head != "mixture":
        raise SystemExit(f"{args.checkpoint} is not a state policy with the mixture head")
    seen: list[dict[str, Any]] = []
    predict = model.predict_chunk

    def recording(inputs: torch.Tensor, lang: torch.Tensor) -> torch.Tensor:
        seen.append(model.mixture_params(inputs, lang))
        return predict(inputs, lang)

    model.predict_chunk = recording  # type: ignore[method-assign]
    at = sorted({int(s) for s in args.at.split(",")})
    reset = {"seed": start_seed(args.seed, args.task, args.start), "options": {"task": args.task}}
    obs, _ = env.reset(**reset)
    print(f"{args.task}, start {args.start}: {obs['instruction']!r}")
    agent.reset()
    for t in range(at[-1] + 1):
        action = agent.act(obs)
        if t in at:
            p = seen[-1]
            w = torch.softmax(p["logits"][0, 0], -1)  # the current step of the chunk: (6, components)
            print(f"step {t}: sent {action}")
            for d, axis in enumerate(AXES):
                top = w[d].argsort(descending=True)[:4]
                print(f"    {axis}: " + "  ".join(f"w {w[d, i]:.2f} at {p['means'][0, 0, d, i]:+.2f}" for i in top))
        obs, _, _, _, info = env.step(action)
        if info["is_success"]:
            print(f"solved at step {t}")
            break
    expert = ExpertAgent(env)
    obs, _ = env.reset(**reset)
    expert.reset()
    for t in range(args.expert_steps):
        action = expert.act(obs)
        print(f"expert step {t}: {action}")
        obs, *_ = env.step(action)


if __name__ == "__main__":
    main()
