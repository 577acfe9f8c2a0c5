"""Load an ``nvs-collect export`` with CALVIN's own dataset code (calvin_models' ``DiskDataset``).

CALVIN's package is not a dependency of this project; run this in an environment that has
torch, numpy and omegaconf, with CALVIN's source on disk (a clone of mees/calvin):

    nvs-collect --scenes D --episodes 3 --out d.h5
    nvs-collect export d.h5 calvin/training           # language.emb needs nvs-desk[agents]
    python examples/calvin_loader.py calvin/training --calvin /path/to/calvin/calvin_models

It builds CALVIN's stock ``lang_rgb_static_gripper_rel_act`` observation space, opens the
export with ``key="vis"`` and ``key="lang"``, and prints the windows each holds and the shapes
of one sample. ``pyhash`` (imported by CALVIN's base dataset for shared-memory loading, not used
by ``DiskDataset``) no longer builds on current Pythons, so a stand-in is put in its place.
"""

from __future__ import annotations

import argparse
import sys
import types
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("split", type=Path, help="an exported split folder (its path must contain 'training' or "
                                            "'validation', as CALVIN asserts)")
    p.add_argument("--calvin", type=Path, required=True, help="CALVIN's calvin_models folder")
    p.add_argument("--window", type=int, default=32, help="CALVIN's max_window_size (default 32)")
    args = p.parse_args()
    sys.path.insert(0, str(args.calvin.resolve()))
    if "pyhash" not in sys.modules:
        stand_in = types.ModuleType("pyhash")
        stand_in.fnv1_32 = lambda: (lambda text: hash(text) & 0xFFFFFFFF)
        sys.modules["pyhash"] = stand_in
    from omegaconf import OmegaConf

    from calvin_agent.datasets.disk_dataset import DiskDataset

    obs_space = OmegaConf.create({"rgb_obs": ["rgb_static", "rgb_gripper"], "depth_obs": [],
                                  "state_obs": ["robot_obs"], "actions": ["rel_actions"], "language": ["language"]})
    proprio = OmegaConf.create({"n_state_obs": 15, "keep_indices": [[0, 15]], "robot_orientation_idx": [3, 6],
                                "normalize": False, "normalize_robot_orientation": False})
    for key in ("vis", "lang"):
        data = DiskDataset(datasets_dir=args.split.resolve(), obs_space=obs_space, proprio_state=proprio, key=key,
                           lang_folder="lang_annotations", num_workers=0, min_window_size=args.window // 2,
                           max_window_size=args.window)
        sample = data[0]
        shapes = {k: tuple(v.shape) for k, v in sample["rgb_obs"].items()}
        shapes["rel_actions"] = tuple(sample["actions"].shape)
        shapes["robot_obs"] = tuple(sample["robot_obs"].shape)
        if key == "lang":
            shapes["lang"] = tuple(sample["lang"].shape)
        print(f'key="{key}": {len(data)} windows; sample 0: {shapes}')


if __name__ == "__main__":
    main()
