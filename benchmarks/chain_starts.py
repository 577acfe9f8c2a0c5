"""A checkpoint's success on tasks from fresh starts against from where the expert has just
finished another task, as every subtask of a chain after the first starts.

Per start: the expert solves a random feasible task from a sampled layout; each listed task
feasible there is then given to the checkpoint from that state, and from a fresh start of that
task (the per-task protocol's, arm at its initial pose). A policy that solves the fresh starts
but not the others has learnt the demonstrations that start at the initial pose only.
Printed, never asserted.

    python benchmarks/chain_starts.py runs/nvs_noprev_c10/checkpoint.pt --starts 8
    python benchmarks/chain_starts.py pretrained:state --starts 16
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from nvs_agents.agent import load_agent
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.evaluation.agents import checkpoint_file
from nvs_envs.evaluation.tasks_eval import start_seed
from nvs_envs.experts.expert import ExpertAgent
from nvs_envs.tasks.symbolic import feasible_tasks, symbolic_state


def run(env: DeskEnv, agent: object, obs: dict, steps: int) -> int | None:
    """The step at which ``agent`` succeeds from ``obs`` within ``steps`` (None: it does not)."""
    agent.reset()
    for i in range(steps):
        obs, _, _, _, info = env.step(agent.act(obs))
        if info["is_success"]:
            return i + 1
    return None


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint", help="a checkpoint file or pretrained:NAME")
    p.add_argument("--tasks", default="turn_on_led,turn_off_led,move_slider_left,move_slider_right")
    p.add_argument("--starts", type=int, default=8, help="layouts on which the expert solves a first task")
    p.add_argument("--steps", type=int, default=150, help="steps allowed per task (the protocols allow 360)")
    p.add_argument("--scene", default="D")
    args = p.parse_args()
    torch.set_num_threads(1)
    tasks = args.tasks.split(",")
    env = DeskEnv(scene=args.scene, obs_mode="rgb", phrasing="eval")
    policy, expert = load_agent(checkpoint_file(args.checkpoint) or args.checkpoint, env), ExpertAgent(env)
    wins = {"fresh start": [], "after the expert's task": []}
    print("| start | expert's task | task | fresh start | after the expert's task |\n|---|---|---|---|---|")
    for k in range(args.starts):
        obs, _ = env.reset(seed=10_000 + k)
        first = env.current_task
        if run(env, expert, obs, 360) is None:
            print(f"| {k} | {first} | (the expert failed) | | |")
            continue
        state, sim = env.get_state(), env.sim
        feasible = [t for t in feasible_tasks(symbolic_state(sim.snapshot(), sim.variant)) if t in tasks]
        if not feasible:  # e.g. a block still held after a lift
            print(f"| {k} | {first} | (none of the tasks is feasible after it) | | |")
        for task in feasible:
            obs, _ = env.reset(options={"sim_state": state, "task": task})
            after = run(env, policy, obs, args.steps)
            obs, _ = env.reset(seed=start_seed(0, task, k), options={"task": task})
            fresh = run(env, policy, obs, args.steps)
            wins["fresh start"].append(fresh is not None)
            wins["after the expert's task"].append(after is not None)
            shown = [f"yes ({s} steps)" if s else "no" for s in (fresh, after)]
            print(f"| {k} | {first} | {task} | {shown[0]} | {shown[1]} |", flush=True)
    for name, hits in wins.items():
        print(f"{name}: {sum(hits)}/{len(hits)} ({np.mean(hits) if hits else float('nan'):.0%})")


if __name__ == "__main__":
    main()
