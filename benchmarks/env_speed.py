"""Env steps per second on one core for obs_mode rgb, rgbd and state (printed, not asserted).

    python benchmarks/env_speed.py --steps 1000

Targets from the issue (2-core machine): rgb >= 250, rgbd >= 150, state >= 2000 steps/s.
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "1")  # one core for Mesa's rasteriser as well

import gymnasium as gym
import numpy as np

import nvs_envs  # noqa: F401


def measure(obs_mode: str, steps: int, seed: int = 0) -> float:
    env = gym.make("nvs_envs/Desk-v0", obs_mode=obs_mode, max_episode_steps=None)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, 7)).astype(np.float32)
    for a in actions[:20]:  # warm-up: GL context, caches
        env.step(a)
    start = time.perf_counter()
    for i, a in enumerate(actions):
        env.step(a)
        if (i + 1) % 360 == 0:
            env.reset()
    elapsed = time.perf_counter() - start
    env.close()
    return steps / elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args()
    try:
        os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})  # pin to one core
    except (AttributeError, OSError):
        pass
    print(f"{'obs_mode':10s} {'steps/s':>9s}  target")
    for mode, target in (("rgb", 250), ("rgbd", 150), ("state", 2000)):
        print(f"{mode:10s} {measure(mode, args.steps):9.1f}  {target}")


if __name__ == "__main__":
    main()
