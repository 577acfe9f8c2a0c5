"""Quality of the ``warp`` backend against the ground-truth ``render`` at the same novel pose.

For states of seeded random rollouts of ``nvs_envs/Desk-v0`` (random actions, each held for a
few steps so that the arm travels and the wrist view varies; rotations scaled down so that the
wrist camera keeps looking at the desk as in the tasks), the wrist image and depth are
taken, a novel viewpoint is chosen for every angle setting (fixed 0, 10, 20, 30, 40 deg and
the adaptive angle; azimuth with a random sign, no jitter, the same sign per state for every
setting), and ``warp`` is compared with the simulator's render of that camera:

- PSNR (dB) and SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03, per RGB
  channel, averaged) over the whole image;
- PSNR over the pixels that ``warp`` saw (mask 0) only, which separates warping error from
  hallucination;
- the hole fraction (share of pixels that ``warp`` had to inpaint).

Prints the table (mean +- std over states), writes it to ``OUT/table.md`` and writes
``OUT/grid.png``: per example state, one row per setting with input | warp | render | mask.

    python benchmarks/nvs_quality.py --states 200 --out outputs/nvs_quality/
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np

import nvs_envs  # noqa: F401  (registers the env ids)
from nvs_envs.nvs import RenderBackend, ViewpointConfig, WarpBackend, WarpConfig, select_viewpoint

SETTINGS: tuple[float | str, ...] = (0.0, 10.0, 20.0, 30.0, 40.0, "adaptive")
PSNR_CAP = 100.0  # dB reported for identical images (theta = 0)
ACTION_SCALE = np.array([1.0, 1.0, 1.0, 0.3, 0.3, 0.3, 1.0])  # random action multiplier per dimension


def psnr(a: np.ndarray, b: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Peak signal-to-noise ratio of two uint8 images in dB (over ``mask`` pixels if given)."""
    diff = (a.astype(np.float64) - b.astype(np.float64)) ** 2
    mse = diff[mask].mean() if mask is not None else diff.mean()
    return PSNR_CAP if mse <= 255.0 ** 2 * 10 ** (-PSNR_CAP / 10) else float(10 * np.log10(255.0 ** 2 / mse))


def ssim(a: np.ndarray, b: np.ndarray) -> float:
    """Mean structural similarity of two uint8 RGB images (Gaussian 11x11 window, sigma 1.5)."""
    x, y = a.astype(np.float64), b.astype(np.float64)
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2

    def blur(img: np.ndarray) -> np.ndarray:
        return cv2.GaussianBlur(img, (11, 11), 1.5, borderType=cv2.BORDER_REFLECT)

    mx, my = blur(x), blur(y)
    vx, vy, cxy = blur(x * x) - mx * mx, blur(y * y) - my * my, blur(x * y) - mx * my
    s = ((2 * mx * my + c1) * (2 * cxy + c2)) / ((mx * mx + my * my + c1) * (vx + vy + c2))
    return float(s.mean())


@dataclass
class Sample:
    """Inputs and results of one state."""

    rgb: np.ndarray
    results: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=list)
    # per setting: theta, warp image, render image, mask


def collect(n_states: int, stride: int, hold: int, scene: str, seed: int, warp: WarpBackend) -> list[Sample]:
    """Roll out random held actions from seeded resets; evaluate every setting every ``stride`` steps."""
    env = gym.make("nvs_envs/Desk-v0", scene=scene, obs_mode="state")
    unwrapped = env.unwrapped
    render = RenderBackend(unwrapped)
    rng = np.random.default_rng(seed)
    samples: list[Sample] = []
    episode = 0
    while len(samples) < n_states:
        env.reset(seed=seed + episode)
        episode += 1
        for t in range(stride * 20):
            if t % hold == 0:
                action = rng.uniform(-1.0, 1.0, 7) * ACTION_SCALE
            *_, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
            if t % stride != stride - 1:
                continue
            rgb, depth = unwrapped.render_named("gripper", depth=True)
            cam = unwrapped.camera_info("gripper")
            sample = Sample(rgb)
            state_seed = int(rng.integers(2 ** 32))
            for angle in SETTINGS:
                cfg = ViewpointConfig(angle=angle, jitter_deg=0.0, jitter_m=0.0)
                vp = select_viewpoint(depth, cam.cam_to_world, np.random.default_rng(state_seed), cfg)
                warped, mask = warp(rgb, depth, cam.K, vp.relative_pose)
                truth, _ = render(rgb, depth, cam.K, vp.relative_pose)
                sample.results.append((vp.theta_deg, warped, truth, mask))
            samples.append(sample)
            if len(samples) == n_states:
                break
    env.close()
    return samples


def table(samples: list[Sample]) -> tuple[str, list[float]]:
    """Markdown table of the metrics per setting (mean +- std over states) and the mean PSNRs."""
    lines = ["| setting | theta (deg) | PSNR (dB) | SSIM | PSNR seen (dB) | hole fraction |",
             "|---|---|---|---|---|---|"]
    means = []
    for i, angle in enumerate(SETTINGS):
        rows = [s.results[i] for s in samples]
        theta = np.array([r[0] for r in rows])
        p = np.array([psnr(w, t) for _, w, t, _ in rows])
        q = np.array([ssim(w, t) for _, w, t, _ in rows])
        seen = np.array([psnr(w, t, ~m) for _, w, t, m in rows if (~m).any()])
        holes = np.array([m.mean() for *_, m in rows])
        means.append(float(p.mean()))
        name = angle if isinstance(angle, str) else f"fixed {angle:g}"
        lines.append(f"| {name} | {theta.mean():.1f} +- {theta.std():.1f} | {p.mean():.2f} +- {p.std():.2f} | "
                     f"{q.mean():.3f} +- {q.std():.3f} | {seen.mean():.2f} +- {seen.std():.2f} | "
                     f"{holes.mean():.3f} +- {holes.std():.3f} |")
    return "\n".join(lines), means


def grid(samples: list[Sample], n_examples: int, scale: int = 2) -> np.ndarray:
    """Image grid (RGB): examples side by side; per setting a row input | warp | render | mask."""
    picks = np.linspace(0, len(samples) - 1, n_examples).round().astype(int)
    blocks = []
    for k in picks:
        s = samples[k]
        rows = []
        for angle, (theta, warped, truth, mask) in zip(SETTINGS, s.results):
            tiles = [s.rgb.copy(), warped, truth, np.repeat(mask[..., None].astype(np.uint8) * 255, 3, axis=2)]
            row = np.concatenate(tiles, axis=1)
            row = cv2.resize(row, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            label = f"{theta:.1f}" + (" ad" if isinstance(angle, str) else "")
            cv2.putText(row, label, (3, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 0), 1, cv2.LINE_AA)
            rows.append(row)
        block = np.concatenate(rows, axis=0)
        blocks.append(np.pad(block, ((0, 0), (0, 6), (0, 0)), constant_values=255))
    return np.concatenate(blocks, axis=1)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=200, help="number of states evaluated (>= 1)")
    parser.add_argument("--stride", type=int, default=3, help="steps between evaluated states")
    parser.add_argument("--hold", type=int, default=6, help="steps each random action is held")
    parser.add_argument("--scene", default="D", help="scene A..D")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--examples", type=int, default=4, help="example states in the PNG grid")
    parser.add_argument("--splat", choices=("hard", "soft"), default="hard", help="warp splatting")
    parser.add_argument("--out", type=Path, default=Path("outputs/nvs_quality"))
    args = parser.parse_args()
    if args.states < 1 or args.stride < 1 or args.hold < 1 or args.examples < 1:
        parser.error("--states, --stride, --hold and --examples must be >= 1")
    start = time.perf_counter()
    samples = collect(args.states, args.stride, args.hold, args.scene, args.seed,
                      WarpBackend(WarpConfig(splat=args.splat)))
    text, means = table(samples)
    fixed = means[:-1]  # the fixed angles, increasing
    falls = all(a > b for a, b in zip(fixed, fixed[1:]))
    text += f"\n\nPSNR falls strictly with the fixed angle: {'yes' if falls else 'NO'}"
    print(f"warp ({args.splat}) vs render, {len(samples)} states, scene {args.scene}, seed {args.seed} "
          f"({time.perf_counter() - start:.0f} s)\n{text}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(text + "\n")
    cv2.imwrite(str(args.out / "grid.png"), grid(samples, min(args.examples, len(samples)))[..., ::-1])
    print(f"wrote {args.out / 'table.md'} and {args.out / 'grid.png'}")


if __name__ == "__main__":
    main()
