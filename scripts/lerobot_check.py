"""Check ``nvs-collect export --format lerobot`` against the real ``lerobot`` package, both ways.

Runs in a venv with lerobot installed (scripts/lerobot_check.sh builds one), not in ours:

    VENV/bin/python scripts/lerobot_check.py check EXPORT_DIR EXPECTED.npz [--train]
    VENV/bin/python scripts/lerobot_check.py record FRAMES.npz OUT_DIR

``check`` loads an export with LeRobotDataset; EXPECTED.npz holds what it must read as, frame by
frame (tests/test_lerobot.py writes it from the source HDF5 file): fps, episode_index, task,
action, observation.state, observation.environment_state, camera images at the indices
``image_index``. With ``--train`` one ACT and one Diffusion Policy training step run on it.
``record`` writes the frames of FRAMES.npz (the same keys, images for every frame) with
LeRobot's own recorder (AV1 videos), for our import to read. Exits non-zero with the first mismatch.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
import torch
from lerobot.configs.types import FeatureType
from lerobot.datasets.lerobot_dataset import LeRobotDataset, LeRobotDatasetMetadata
from lerobot.datasets.utils import dataset_to_policy_features

REPO_ID = "nvs-desk/export"  # a name only: root points at the folder, nothing is downloaded
VECTOR_FEATURES = ("action", "observation.state", "observation.environment_state")
IMAGE_TOLERANCE = 10 / 255  # mean |decoded - original| of a frame, in LeRobot's [0, 1] scale


def video_backend() -> str:
    """LeRobot's default decoder, torchcodec, where its FFmpeg libraries load; else LeRobot's pyav one."""
    try:
        import torchcodec.decoders  # noqa: F401  (raises where the system lacks FFmpeg's shared libraries)
    except (ImportError, OSError, RuntimeError):
        return "pyav"
    return "torchcodec"


def check_frames(root: str, expected: dict[str, np.ndarray], backend: str) -> LeRobotDataset:
    ds = LeRobotDataset(REPO_ID, root=root, video_backend=backend)
    print(ds)
    fps = int(expected["fps"])
    assert ds.fps == fps, f"fps {ds.fps} != {fps}"
    assert len(ds) == len(expected["action"]), f"{len(ds)} frames != {len(expected['action'])}"
    assert ds.num_episodes == len(np.unique(expected["episode_index"])), "episode count"
    columns = ds.hf_dataset.with_format(None)
    for name in VECTOR_FEATURES:
        got = np.asarray(columns[name], np.float32)
        np.testing.assert_array_equal(got, expected[name], err_msg=name)
    np.testing.assert_array_equal(np.asarray(columns["episode_index"]), expected["episode_index"])
    tasks = [ds.meta.tasks.iloc[i].name for i in columns["task_index"]]
    assert tasks == list(expected["task"]), "tasks differ"
    camera_keys = [str(k) for k in expected["camera_keys"]]
    assert sorted(ds.meta.video_keys) == sorted(camera_keys), f"video keys {ds.meta.video_keys}"
    worst = 0.0
    for n, idx in enumerate(expected["image_index"]):
        item = ds[int(idx)]
        assert item["task"] == expected["task"][idx], f"frame {idx}: task {item['task']!r}"
        np.testing.assert_array_equal(item["action"].numpy(), expected["action"][idx])
        for key in camera_keys:
            image = item[key].numpy()  # (C, H, W) float32 in [0, 1]
            original = expected[key][n].transpose(2, 0, 1) / 255.0
            assert image.shape == original.shape, f"{key}: shape {image.shape} != {original.shape}"
            error = float(np.abs(image - original).mean())
            assert error < IMAGE_TOLERANCE, f"frame {idx} {key}: mean error {error:.4f}"
            worst = max(worst, error)
    print(f"frames: {len(ds)} frames, {ds.num_episodes} episodes, {len(ds.meta.tasks)} tasks, fps {ds.fps}, "
          f"actions, states and tasks equal; {len(expected['image_index'])} frames of {camera_keys} decoded "
          f"by {backend}, largest mean error {worst * 255:.2f} grey levels")
    return ds


def check_chunks(root: str, expected: dict[str, np.ndarray], backend: str) -> None:
    """Action chunks (what ACT trains on) stay in their episode and pad past its end."""
    fps = int(expected["fps"])
    ds = LeRobotDataset(REPO_ID, root=root, delta_timestamps={"action": [k / fps for k in range(5)]},
                        video_backend=backend)
    episodes = expected["episode_index"]
    last = int(np.flatnonzero(episodes == episodes[0])[-1])  # the first episode's last frame
    item = ds[last - 1]
    pad = item["action_is_pad"].numpy()
    assert pad.tolist() == [False, False, True, True, True], f"padding {pad}"
    np.testing.assert_array_equal(item["action"].numpy()[:2], expected["action"][last - 1:last + 1])
    print("chunks: action chunks pad at the episode's end")


def train_steps(root: str, backend: str) -> None:
    """One ACT and one Diffusion Policy training step on the export, from its features and stats."""
    from lerobot.policies.act.configuration_act import ACTConfig
    from lerobot.policies.act.modeling_act import ACTPolicy
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy
    from lerobot.policies.factory import make_pre_post_processors

    meta = LeRobotDatasetMetadata(REPO_ID, root=root)
    features = dataset_to_policy_features(meta.features)
    outputs = {k: f for k, f in features.items() if f.type is FeatureType.ACTION}
    inputs = {k: f for k, f in features.items() if k not in outputs}
    configs = [ACTConfig(input_features=inputs, output_features=outputs, chunk_size=8, n_action_steps=8,
                         dim_model=64, dim_feedforward=128, n_heads=4, n_encoder_layers=1, n_decoder_layers=1,
                         pretrained_backbone_weights=None, device="cpu"),
               DiffusionConfig(input_features=inputs, output_features=outputs, n_obs_steps=2, horizon=8,
                               n_action_steps=4, down_dims=(32, 64), crop_shape=None, device="cpu")]
    for cfg, policy_class in zip(configs, (ACTPolicy, DiffusionPolicy)):
        deltas = {"action": [i / meta.fps for i in cfg.action_delta_indices]}
        if cfg.observation_delta_indices is not None:
            deltas.update({k: [i / meta.fps for i in cfg.observation_delta_indices] for k in inputs})
        ds = LeRobotDataset(REPO_ID, root=root, delta_timestamps=deltas, video_backend=backend)
        policy = policy_class(cfg)
        pre, _ = make_pre_post_processors(cfg, dataset_stats=meta.stats)
        batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4, shuffle=True)))
        loss, _ = policy.forward(pre(batch))
        loss.backward()
        assert torch.isfinite(loss), f"{policy_class.__name__}: loss {loss}"
        print(f"train: one {policy_class.__name__} step, loss {loss.item():.3f}")


def record(frames: dict[str, np.ndarray], out: str) -> None:
    """Write ``frames`` as LeRobot's recorder does, one frame at a time (the features of this desk)."""
    camera_keys = [str(k) for k in frames["camera_keys"]]
    features = {k: {"dtype": "float32", "shape": frames[k].shape[1:], "names": None} for k in VECTOR_FEATURES}
    features.update({k: {"dtype": "video", "shape": frames[k].shape[1:], "names": ["height", "width", "channels"]}
                     for k in camera_keys})
    ds = LeRobotDataset.create(REPO_ID, fps=int(frames["fps"]), features=features, root=out, use_videos=True)
    episodes = frames["episode_index"]
    for t in range(len(episodes)):
        ds.add_frame({**{k: frames[k][t] for k in (*VECTOR_FEATURES, *camera_keys)}, "task": str(frames["task"][t])})
        if t + 1 == len(episodes) or episodes[t + 1] != episodes[t]:
            ds.save_episode()
    ds.finalize()
    codec = ds.meta.features[camera_keys[0]]["info"]["video.codec"]
    print(f"record: {ds.meta.total_episodes} episodes, {ds.meta.total_frames} frames, {codec} videos in {out}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("check", help="load an export with LeRobotDataset and compare it")
    c.add_argument("root")
    c.add_argument("expected")
    c.add_argument("--train", action="store_true", help="also run one ACT and one Diffusion Policy step")
    r = sub.add_parser("record", help="write frames with LeRobot's recorder")
    r.add_argument("frames")
    r.add_argument("out")
    a = p.parse_args()
    with np.load(a.expected if a.command == "check" else a.frames, allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files}
    if a.command == "record":
        record(arrays, a.out)
        return
    torch.manual_seed(0)
    backend = video_backend()
    check_frames(a.root, arrays, backend)
    check_chunks(a.root, arrays, backend)
    if a.train:
        train_steps(a.root, backend)
    print("lerobot check passed")


if __name__ == "__main__":
    sys.exit(main())
