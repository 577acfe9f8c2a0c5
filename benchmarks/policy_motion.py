"""How a checkpoint moves the arm on a few tasks, beside the scripted expert from the same starts.

A policy that scores 0 may stand still (e.g. one that copies its own previous action, which
starts at zero), creep, or move and miss; the per-task table does not tell these apart. Per
task and start this prints success, the mean |arm action| and the TCP's path length over the
first ``--steps`` steps, for the checkpoint and for the expert. Printed, never asserted.

    python benchmarks/policy_motion.py runs/nvs_D84/checkpoint.pt --tasks open_drawer,turn_on_led --starts 3
"""

from __future__ import annotations

import argparse

import numpy as np
import torch

from nvs_agents.agent import load_agent
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.evaluation.tasks_eval import start_seed
from nvs_envs.experts.expert import ExpertAgent
from nvs_envs.state import TCP_POS


def roll(env: DeskEnv, agent: object, task: str, seed: int, steps: int) -> tuple[bool, float, float]:
    """(success within ``steps``, mean |arm action|, TCP path length in m) of one start."""
    obs, _ = env.reset(seed=seed, options={"task": task})
    agent.reset()
    arm, path, success = [], 0.0, False
    for _ in range(steps):
        action = agent.act(obs)
        before = obs["robot_obs"][TCP_POS].copy()
        obs, _, _, _, info = env.step(action)
        arm.append(np.abs(action[:6]).mean())
        path += float(np.linalg.norm(obs["robot_obs"][TCP_POS] - before))
        if info["is_success"]:
            success = True
            break
    return success, float(np.mean(arm)), path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--tasks", default="open_drawer,close_drawer,move_slider_left,turn_on_led")
    p.add_argument("--starts", type=int, default=3)
    p.add_argument("--steps", type=int, default=120, help="steps per start (the protocol's episodes run 360)")
    p.add_argument("--scene", default="D")
    args = p.parse_args()
    torch.set_num_threads(1)
    env = DeskEnv(scene=args.scene, obs_mode="rgb", phrasing="eval")
    agents = {"policy": load_agent(args.checkpoint, env), "expert": ExpertAgent(env)}
    print("| task | start | agent | success | mean abs arm action | TCP path (m) |")
    print("|---|---|---|---|---|---|")
    for task in args.tasks.split(","):
        for k in range(args.starts):
            for name, agent in agents.items():
                success, arm, path = roll(env, agent, task, start_seed(0, task, k), args.steps)
                print(f"| {task} | {k} | {name} | {'yes' if success else 'no'} | {arm:.3f} | {path:.3f} |", flush=True)


if __name__ == "__main__":
    main()
