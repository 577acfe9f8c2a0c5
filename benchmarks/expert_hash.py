"""A fingerprint of the scripted experts' actions, to show that a refactor leaves them unchanged.

    python benchmarks/expert_hash.py [--scenes A B C D] [--seeds 2] [--tasks ...]

Runs every task's expert from ``--seeds`` start states (the single-task env's sampler, seeds
0..N-1) per scene, once regular and once with the play-data noise (``ExpertConfig.noisy()``),
each episode until success or EP_LEN steps, and prints the sha256 over the float32 bytes of
every executed and clean action in that order, with the episode count and the successes.

The digest is bit-exact only under the same numerics: numpy's AVX-512 kernels and OpenBLAS's
per-CPU kernels round some last bits differently from their AVX2 ones, and contact physics
grows those bits into other actions. ``--reference-numerics`` reruns the script on the AVX2
kernels (:data:`REFERENCE_NUMERICS`), which any x86-64 CPU with AVX2 has, so that digests
from different machines compare.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import sys
import time
from collections.abc import Iterable, Sequence

import numpy as np

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.experts import ExpertConfig, make_expert
from nvs_envs.tasks import TASK_NAMES

CONFIGS: dict[str, ExpertConfig] = {"clean": ExpertConfig(), "noisy": ExpertConfig.noisy()}

# the environment that keeps numpy and OpenBLAS on their AVX2 kernels (read when they load)
REFERENCE_NUMERICS: dict[str, str] = {
    "NPY_DISABLE_CPU_FEATURES": "AVX512F,AVX512CD,AVX512_SKX,AVX512_CLX,AVX512_CNL,AVX512_ICL,AVX512_SPR,X86_V4",
    "OPENBLAS_CORETYPE": "Haswell",
}


def reference_numerics_available() -> bool:
    """Whether this machine can run the reference numerics (an x86-64 CPU with AVX2)."""
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_features__
    return bool(__cpu_features__.get("AVX2"))


def episode_actions(env: DeskEnv, task: str, seed: int, config: ExpertConfig) -> tuple[bytes, bool]:
    """The float32 bytes of one episode's executed and clean actions, and whether it succeeded."""
    env.reset(seed=seed, options={"task": task})
    expert = make_expert(task, env, np.random.default_rng(seed), config)
    chunks: list[bytes] = []
    for _ in range(EP_LEN):
        action = expert.act()
        chunks += [action.tobytes(), expert.clean_action.tobytes()]
        *_, info = env.step(action)
        if info["is_success"]:
            return b"".join(chunks), True
    return b"".join(chunks), False


def expert_hash(scenes: Iterable[str], tasks: Sequence[str], seeds: Iterable[int],
                configs: Iterable[str] = tuple(CONFIGS)) -> tuple[str, int, int]:
    """sha256 (hex) over the actions of every (scene, config, task, seed) episode, in that order;
    with the number of episodes and of successes."""
    digest, episodes, wins = hashlib.sha256(), 0, 0
    seeds = tuple(seeds)
    for scene in scenes:
        env = DeskEnv(scene=scene, obs_mode="state", language=False)
        for name in configs:
            for task in tasks:
                for seed in seeds:
                    actions, success = episode_actions(env, task, seed, CONFIGS[name])
                    digest.update(actions)
                    episodes += 1
                    wins += success
        env.close()
    return digest.hexdigest(), episodes, wins


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenes", nargs="+", default=["A", "B", "C", "D"])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--tasks", nargs="+", default=list(TASK_NAMES))
    parser.add_argument("--reference-numerics", action="store_true",
                        help="run on numpy's and OpenBLAS's AVX2 kernels, so that machines compare")
    args = parser.parse_args()
    if args.reference_numerics and any(os.environ.get(k) != v for k, v in REFERENCE_NUMERICS.items()):
        if not reference_numerics_available():
            parser.error("--reference-numerics needs an x86-64 CPU with AVX2")
        os.execve(sys.executable, [sys.executable, *sys.argv], {**os.environ, **REFERENCE_NUMERICS})
    t0 = time.perf_counter()
    digest, episodes, wins = expert_hash(args.scenes, args.tasks, range(args.seeds))
    print(f"{digest}  {episodes} episodes, {wins} successes, {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
