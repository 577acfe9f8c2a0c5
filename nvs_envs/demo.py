"""Demo: build a scene, run a short rollout, write a PNG of both cameras and an MP4.

    nvs-demo --scene D --steps 90 --out outputs/demo
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
from tqdm import tqdm

import nvs_envs  # noqa: F401  (registers the env ids)


def _wander(t: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth, seeded random walk of the gripper with a grip every 30 steps."""
    phase = 2 * np.pi * t / 90
    action = np.array([0.4 * np.sin(phase), 0.4 * np.cos(phase), -0.3 * np.sin(2 * phase), 0, 0, 0.2, 1.0])
    action[:3] += rng.normal(0, 0.1, 3)
    action[6] = 1.0 if (t // 30) % 2 == 0 else -1.0
    return np.clip(action, -1, 1)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="D", help="scene A, B, C or D")
    parser.add_argument("--steps", type=int, default=90, help="env steps to roll out (30 per second)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    args = parser.parse_args(argv)

    env = gym.make("nvs_envs/Desk-v0", scene=args.scene, render_mode="rgb_array")
    rng = np.random.default_rng(args.seed)
    obs, info = env.reset(seed=args.seed)
    args.out.mkdir(parents=True, exist_ok=True)
    png = args.out / f"scene_{args.scene}.png"
    imageio.imwrite(png, env.render())
    frames = [env.render()]
    for t in tqdm(range(args.steps), desc=f"scene {args.scene} rollout", unit="step"):
        obs, reward, terminated, truncated, info = env.step(_wander(t, rng))
        frames.append(env.render())
    mp4 = args.out / f"scene_{args.scene}.mp4"
    imageio.mimwrite(mp4, frames, fps=30, macro_block_size=8)
    env.close()
    print(f"instruction: {info['instruction']!r} (task {info['task']}, success {info['is_success']})")
    print(f"wrote {png} and {mp4} ({len(frames)} frames)")


if __name__ == "__main__":
    main()
