"""Milliseconds per frame of each synthesis backend at the wrist size (84 x 84), on one core.

The process pins itself to one CPU core and limits every thread pool (BLAS, OpenCV, Mesa's
llvmpipe) to one thread before importing them. Inputs are wrist images and depths of seeded
random rollouts of ``nvs_envs/Desk-v0`` with the adaptive angle (the default wrapper setting),
and for ``fused`` the static camera's image and depth too; each backend runs ``--repeats``
times over all of them. ``viewpoint`` is the pose selection alone; ``static RGB-D render`` is
the extra render the wrapper makes for ``fused`` outside obs_mode ``rgbd``; ``render`` is the
simulator's GL render of the novel camera. Printed, never asserted (targets: ``warp`` <= 2 ms,
``fused`` <= 3 ms).

    python benchmarks/nvs_speed.py --states 20 --repeats 10
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "LP_NUM_THREADS"):
    os.environ[_var] = "1"
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})

import argparse  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import cv2  # noqa: E402
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import nvs_envs  # noqa: E402,F401  (registers the env ids)
from nvs_envs.nvs import ViewpointConfig, make_backend, select_viewpoint, static_view, uses_static  # noqa: E402


def timed(fn: Callable[[], object], repeats: int) -> np.ndarray:
    """Seconds per call of ``fn`` over ``repeats`` calls (after one warm-up call)."""
    fn()
    out = np.empty(repeats)
    for i in range(repeats):
        start = time.perf_counter()
        fn()
        out[i] = time.perf_counter() - start
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--states", type=int, default=20, help="rollout states used as inputs")
    parser.add_argument("--repeats", type=int, default=10, help="calls per backend and state")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.states < 1 or args.repeats < 1:
        parser.error("--states and --repeats must be >= 1")
    cv2.setNumThreads(1)
    env = gym.make("nvs_envs/Desk-v0", obs_mode="state")
    unwrapped = env.unwrapped
    rng = np.random.default_rng(args.seed)
    env.reset(seed=args.seed)
    backends = {
        "warp (hard, default)": make_backend("warp"),
        "warp (soft)": make_backend("warp", splat="soft"),
        "fused": make_backend("fused"),
        "blank": make_backend("blank"),
        "render": make_backend("render", env=unwrapped),
    }
    times: dict[str, list[np.ndarray]] = {"viewpoint": [], "static RGB-D render": [],
                                          **{name: [] for name in backends}}
    holes: dict[str, list[float]] = {"warp (hard, default)": [], "fused": []}
    for _ in range(args.states):
        for _ in range(3):
            env.step(rng.uniform(-1.0, 1.0, 7) * [1, 1, 1, 0.3, 0.3, 0.3, 1])
        rgb, depth = unwrapped.render_named("gripper", depth=True)
        cam = unwrapped.camera_info("gripper")
        vp = select_viewpoint(depth, cam.cam_to_world, rng, ViewpointConfig())
        times["viewpoint"].append(timed(lambda: select_viewpoint(depth, cam.cam_to_world, rng), args.repeats))
        times["static RGB-D render"].append(timed(lambda: unwrapped.render_named("static", depth=True),
                                                  args.repeats))
        static = static_view(unwrapped, vp.cam_to_world)
        for name, backend in backends.items():
            extra = {"static": static} if uses_static(backend) else {}
            times[name].append(timed(lambda b=backend, e=extra: b(rgb, depth, cam.K, vp.relative_pose, **e),
                                     args.repeats))
            if name in holes:
                holes[name].append(backend(rgb, depth, cam.K, vp.relative_pose, **extra)[1].mean())
    env.close()
    print(f"84x84, one core, {args.states} states x {args.repeats} calls, adaptive angle (mean hole fraction "
          + ", ".join(f"{name} {np.mean(h):.2f}" for name, h in holes.items()) + ")")
    print(f"{'step':<22} {'median ms':>10} {'mean ms':>9} {'p90 ms':>8} {'min ms':>8}")
    for name, runs in times.items():
        ms = np.concatenate(runs) * 1e3
        print(f"{name:<22} {np.median(ms):>10.3f} {ms.mean():>9.3f} {np.percentile(ms, 90):>8.3f} {ms.min():>8.3f}")
    print("targets: warp <= 2 ms, fused <= 3 ms per frame")


if __name__ == "__main__":
    main()
