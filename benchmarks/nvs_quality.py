"""Quality of the ``warp`` and ``fused`` backends against the ground-truth ``render`` at the same novel pose.

For states of seeded random rollouts of ``nvs_envs/Desk-v0`` (random actions, each held for a
few steps so that the arm travels and the wrist view varies; rotations scaled down so that the
wrist camera keeps looking at the desk as in the tasks), the wrist image and depth and the
static camera's image and depth are taken, a novel viewpoint is chosen for every angle setting
(fixed 0, 10, 20, 30, 40 deg and the adaptive angle; azimuth with a random sign, no jitter, the
same sign per state for every setting), and each backend (``warp``: the wrist RGB-D only;
``fused``: the wrist and the static RGB-D) is compared with the simulator's render of that camera:

- PSNR (dB) and SSIM (Wang et al. 2004: Gaussian window sigma 1.5, K1 0.01, K2 0.03, per RGB
  channel, averaged) over the whole image;
- PSNR over the pixels that the backend saw (mask 0) only, which separates warping error from
  hallucination;
- the hole fraction (share of pixels that the backend had to inpaint).

Prints the table (mean +- std over states), writes it to ``OUT/table.md`` and writes
``OUT/grid.png``: per example state, one row per setting with input | one image per backend |
render | one mask per backend.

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
from nvs_envs.nvs import (
    FusedBackend, FusedConfig, RenderBackend, SynthesisBackend, ViewpointConfig, WarpBackend, WarpConfig,
    select_viewpoint, static_view, uses_static,
)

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
class Result:
    """One setting of one state: the angle, the render and each backend's image and mask."""

    theta: float
    truth: np.ndarray
    images: dict[str, np.ndarray]
    masks: dict[str, np.ndarray]


@dataclass
class Sample:
    """Inputs and results of one state."""

    rgb: np.ndarray
    results: list[Result] = field(default_factory=list)  # per setting


def collect(n_states: int, stride: int, hold: int, scene: str, seed: int,
            backends: dict[str, SynthesisBackend]) -> list[Sample]:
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
            static_rgb, static_depth = unwrapped.render_named("static", depth=True)
            frames = {"rgb_static": static_rgb, "depth_static": static_depth}  # rendered once for every setting
            for angle in SETTINGS:
                cfg = ViewpointConfig(angle=angle, jitter_deg=0.0, jitter_m=0.0)
                vp = select_viewpoint(depth, cam.cam_to_world, np.random.default_rng(state_seed), cfg)
                truth, _ = render(rgb, depth, cam.K, vp.relative_pose)
                result = Result(vp.theta_deg, truth, {}, {})
                for name, backend in backends.items():
                    extra = {"static": static_view(unwrapped, vp.cam_to_world, frames)} if uses_static(backend) else {}
                    result.images[name], result.masks[name] = backend(rgb, depth, cam.K, vp.relative_pose, **extra)
                sample.results.append(result)
            samples.append(sample)
            if len(samples) == n_states:
                break
    env.close()
    return samples


def table(samples: list[Sample], backends: list[str]) -> tuple[str, dict[str, list[float]]]:
    """Markdown table of the metrics per backend and setting (mean +- std over states) and the mean
    PSNRs per backend."""
    lines = ["| backend | setting | theta (deg) | PSNR (dB) | SSIM | PSNR seen (dB) | hole fraction |",
             "|---|---|---|---|---|---|---|"]
    means: dict[str, list[float]] = {name: [] for name in backends}
    for i, angle in enumerate(SETTINGS):
        rows = [s.results[i] for s in samples]
        theta = np.array([r.theta for r in rows])
        name = angle if isinstance(angle, str) else f"fixed {angle:g}"
        for backend in backends:
            p = np.array([psnr(r.images[backend], r.truth) for r in rows])
            q = np.array([ssim(r.images[backend], r.truth) for r in rows])
            seen = np.array([psnr(r.images[backend], r.truth, ~r.masks[backend]) for r in rows
                             if (~r.masks[backend]).any()])
            holes = np.array([r.masks[backend].mean() for r in rows])
            means[backend].append(float(p.mean()))
            lines.append(f"| {backend} | {name} | {theta.mean():.1f} +- {theta.std():.1f} | "
                         f"{p.mean():.2f} +- {p.std():.2f} | {q.mean():.3f} +- {q.std():.3f} | "
                         f"{seen.mean():.2f} +- {seen.std():.2f} | {holes.mean():.3f} +- {holes.std():.3f} |")
    return "\n".join(lines), means


def grid(samples: list[Sample], backends: list[str], n_examples: int, scale: int = 2) -> np.ndarray:
    """Image grid (RGB): examples side by side; per setting a row input | backends | render | their masks."""
    picks = np.linspace(0, len(samples) - 1, n_examples).round().astype(int)
    blocks = []
    for k in picks:
        s = samples[k]
        rows = []
        for angle, r in zip(SETTINGS, s.results):
            masks = [np.repeat(r.masks[b][..., None].astype(np.uint8) * 255, 3, axis=2) for b in backends]
            row = np.concatenate([s.rgb.copy(), *(r.images[b] for b in backends), r.truth, *masks], axis=1)
            row = cv2.resize(row, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
            label = f"{r.theta:.1f}" + (" ad" if isinstance(angle, str) else "")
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
    backends: dict[str, SynthesisBackend] = {"warp": WarpBackend(WarpConfig(splat=args.splat)),
                                             "fused": FusedBackend(FusedConfig())}
    names = list(backends)
    samples = collect(args.states, args.stride, args.hold, args.scene, args.seed, backends)
    text, means = table(samples, names)
    zero = SETTINGS.index(0.0)
    for name in names:
        fixed = means[name][:-1]  # the fixed angles, increasing
        falls = all(a > b for a, b in zip(fixed, fixed[1:]))
        same = all(np.array_equal(s.results[zero].images[name], s.rgb) for s in samples)
        text += (f"\n\n{name}: PSNR falls strictly with the fixed angle: {'yes' if falls else 'NO'}; "
                 f"fixed 0 returns the wrist image bit for bit: {'yes' if same else 'NO'}")
    print(f"warp ({args.splat}) and fused vs render, {len(samples)} states, scene {args.scene}, seed {args.seed} "
          f"({time.perf_counter() - start:.0f} s)\n{text}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "table.md").write_text(text + "\n")
    cv2.imwrite(str(args.out / "grid.png"), grid(samples, names, min(args.examples, len(samples)))[..., ::-1])
    print(f"wrote {args.out / 'table.md'} and {args.out / 'grid.png'}")


if __name__ == "__main__":
    main()
