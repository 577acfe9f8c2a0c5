"""Demo: build a scene, run a short rollout, write a PNG of both cameras and an MP4; or, with
``--viewer``, watch the scripted experts chain feasible tasks in MuJoCo's interactive viewer.

    nvs-demo --scene D --steps 90 --out outputs/demo
    nvs-demo --viewer --tasks 5        (needs a display; headless: xvfb-run -a nvs-demo --viewer)
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import imageio.v2 as imageio
import numpy as np
from tqdm import tqdm

from nvs_envs import EP_LEN
from nvs_envs.tasks import feasible_tasks, get_task, symbolic_state

DONE_PATIENCE = 15  # steps the chain waits for the oracle after an expert's script ends


def _wander(t: int, rng: np.random.Generator) -> np.ndarray:
    """A smooth, seeded random walk of the gripper with a grip every 30 steps."""
    phase = 2 * np.pi * t / 90
    action = np.array([0.4 * np.sin(phase), 0.4 * np.cos(phase), -0.3 * np.sin(2 * phase), 0, 0, 0.2, 1.0])
    action[:3] += rng.normal(0, 0.1, 3)
    action[6] = 1.0 if (t // 30) % 2 == 0 else -1.0
    return np.clip(action, -1, 1)


def expert_chain(env, rng: np.random.Generator, n_tasks: int) -> list[tuple[str, bool]]:
    """Run the experts of ``n_tasks`` randomly chosen feasible tasks one after another in
    ``env`` (a reset DeskEnv); returns (task, succeeded) per attempt."""
    from nvs_envs.experts import make_expert

    sim = env.unwrapped.sim
    attempts: list[tuple[str, bool]] = []
    for _ in range(n_tasks):
        start = sim.snapshot()
        choices = feasible_tasks(symbolic_state(start, sim.variant))
        if not choices:
            break
        task = choices[int(rng.integers(len(choices)))]
        oracle, expert = get_task(task), make_expert(task, env.unwrapped, rng)
        success, idle = False, 0
        for _ in range(EP_LEN):
            env.step(expert.act())
            success = bool(oracle.success(start, sim.snapshot()))
            idle = idle + 1 if expert.done else 0
            if success or idle > DONE_PATIENCE:
                break
        attempts.append((task, success))
        print(f"{task}: {'success' if success else 'failed'}")
    return attempts


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scene", default="D", help="scene A, B, C or D")
    parser.add_argument("--steps", type=int, default=90, help="env steps to roll out (30 per second)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("outputs/demo"))
    parser.add_argument("--viewer", action="store_true", help="run an expert chain in the interactive viewer")
    parser.add_argument("--tasks", type=int, default=5, help="tasks the expert chain attempts (with --viewer)")
    args = parser.parse_args(argv)
    if args.viewer:
        from nvs_envs.envs.desk_env import DeskEnv
        from nvs_envs.errors import ViewerUnavailableError

        try:
            env = DeskEnv(scene=args.scene, obs_mode="state", render_mode="human", language=False)
        except ViewerUnavailableError as exc:
            raise SystemExit(f"nvs-demo: {exc}") from None
        try:
            env.reset(seed=args.seed)
            attempts = expert_chain(env, np.random.default_rng(args.seed), args.tasks)
        finally:
            env.close()
        print(f"{sum(ok for _, ok in attempts)} of {len(attempts)} tasks succeeded")
        return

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
