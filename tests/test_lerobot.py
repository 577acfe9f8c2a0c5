"""LeRobotDataset v3.0 export and import (nvs_envs.data.lerobot), checked against LeRobot's layout."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pa = pytest.importorskip("pyarrow")
pq = pytest.importorskip("pyarrow.parquet")

from test_data import TINY, ButtonPresser, write_synthetic  # noqa: E402

from nvs_envs.data import Annotation, DatasetError, DatasetWriter, open_dataset  # noqa: E402
from nvs_envs.data.cli import main as cli_main  # noqa: E402
from nvs_envs.data.collector import CollectConfig, collect  # noqa: E402
from nvs_envs.data.lerobot import LeRobotExportConfig, export_lerobot, import_lerobot  # noqa: E402
from nvs_envs.data.replay import replay_episode  # noqa: E402
from nvs_envs.data.store import frame_keys, frame_spec  # noqa: E402

SIZE = 32  # the test images' side
IMAGE_TOLERANCE = 10.0  # mean |decoded - original| of a 32 x 32 frame in grey levels (H.264 yuv420p, crf 18)
CHECK_SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "lerobot_check.py"
# LeRobot 0.4.4's layout (src/lerobot/datasets/utils.py), written out here to test against
LEROBOT_DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
LEROBOT_VIDEO_PATH = "videos/{video_key}/chunk-{chunk_index:03d}/file-{file_index:03d}.mp4"
LEROBOT_EPISODE_COLUMNS = {"episode_index", "tasks", "length", "data/chunk_index", "data/file_index",
                           "dataset_from_index", "dataset_to_index", "meta/episodes/chunk_index",
                           "meta/episodes/file_index"}
LEROBOT_DEFAULT_FEATURES = {"timestamp": "float32", "frame_index": "int64", "episode_index": "int64",
                            "index": "int64", "task_index": "int64"}
LEROBOT_STATS = {"min", "max", "mean", "std", "count", "q01", "q10", "q50", "q90", "q99"}
CAMERAS = {"rgb_static": "observation.images.static", "rgb_gripper": "observation.images.gripper"}


@pytest.fixture(scope="module")
def played(tmp_path_factory) -> Path:
    """Two short LED episodes (scenes A and D) with 32 x 32 images and annotations mid-episode."""
    path = tmp_path_factory.mktemp("play") / "d.h5"
    collect(CollectConfig(**{**TINY.__dict__, "image_size": SIZE}), path, episodes=2, expert_factory=ButtonPresser,
            progress=False)
    with open_dataset(path) as ds:
        assert any(a.start > ds.episodes[a.episode].start for a in ds.annotations)  # replayed start states
    return path


def _decode(path: Path) -> np.ndarray:
    import imageio_ffmpeg

    frames = imageio_ffmpeg.read_frames(str(path))
    width, height = next(frames)["size"]
    return np.stack([np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in frames])


def _episodes(root: Path) -> list[dict]:
    return pa.concat_tables([pq.read_table(p) for p in sorted((root / "meta/episodes").glob("*/*.parquet"))]
                            ).to_pylist()


def _data(root: Path) -> pa.Table:
    return pa.concat_tables([pq.read_table(p) for p in sorted((root / "data").glob("*/*.parquet"))])


def _tasks(root: Path) -> list[str]:
    """The task strings by task_index, read as pandas would restore LeRobot's DataFrame index."""
    table = pq.read_table(root / "meta/tasks.parquet")
    index = json.loads(table.schema.metadata[b"pandas"])["index_columns"]
    assert index == ["__index_level_0__"] and table.column_names == ["task_index", "__index_level_0__"]
    return [t for _, t in sorted(zip(table["task_index"].to_pylist(), table["__index_level_0__"].to_pylist()))]


# ---------------------------------------------------------------- layout
def test_export_writes_lerobots_v3_layout(played, tmp_path):
    out = export_lerobot(played, tmp_path / "lr", LeRobotExportConfig(episodes="whole"), progress=False)
    info = json.loads((out / "meta/info.json").read_text())
    with open_dataset(played) as ds:
        n = ds.n_frames
        assert info["codebase_version"] == "v3.0" and info["fps"] == ds.fps == 30
        assert (info["total_episodes"], info["total_frames"]) == (2, n)
        assert info["data_path"] == LEROBOT_DATA_PATH and info["video_path"] == LEROBOT_VIDEO_PATH
        assert info["chunks_size"] == 1000 and info["splits"] == {"train": "0:2"}
        features = info["features"]
        assert {k: f["dtype"] for k, f in features.items() if k in LEROBOT_DEFAULT_FEATURES} == LEROBOT_DEFAULT_FEATURES
        assert features["observation.state"] == {"dtype": "float32", "shape": [15], "fps": 30,
                                                 "names": features["observation.state"]["names"]}
        assert len(features["observation.state"]["names"]) == 15
        assert features["observation.environment_state"]["shape"] == [24]
        assert features["action"]["shape"] == features["absolute_action"]["shape"] == [7]
        for key in CAMERAS.values():
            ft = features[key]
            assert ft["dtype"] == "video" and ft["shape"] == [SIZE, SIZE, 3]
            assert ft["names"] == ["height", "width", "channels"]
            assert ft["info"]["video.codec"] == "h264" and ft["info"]["video.fps"] == 30
        assert not any(k.startswith(("observation", "action")) for k in features
                       if k not in ("observation.state", "observation.environment_state", "action")
                       and features[k]["dtype"] != "video")  # LeRobot's policies take no extra input or output

        data = _data(out)
        assert set(data.column_names) == {k for k, f in features.items() if f["dtype"] != "video"}
        assert data.schema.field("observation.state").type == pa.list_(pa.float32(), 15)
        assert data.schema.field("timestamp").type == pa.float32()
        assert data["index"].to_pylist() == list(range(n))
        lens = [len(e) for e in ds.episodes]
        np.testing.assert_array_equal(data["frame_index"].to_numpy(), np.concatenate([np.arange(k) for k in lens]))
        np.testing.assert_allclose(data["timestamp"].to_numpy(), data["frame_index"].to_numpy() / 30, atol=1e-6)
        np.testing.assert_array_equal(np.stack(data["action"].to_numpy(zero_copy_only=False)),
                                      ds.read("rel_actions", 0, n))
        np.testing.assert_array_equal(np.stack(data["observation.environment_state"].to_numpy(zero_copy_only=False)),
                                      ds.read("scene_obs", 0, n))

        tasks = _tasks(out)  # each frame's task: its annotation's phrasing, else the unlabelled task
        assert info["total_tasks"] == len(tasks)
        frame_tasks = [tasks[i] for i in data["task_index"].to_pylist()]
        for a in ds.annotations:
            assert set(frame_tasks[a.start:a.stop]) == {a.phrasing}
        covered = {t for a in ds.annotations for t in range(a.start, a.stop)}
        assert {frame_tasks[t] for t in range(n) if t not in covered} == {"play"}

        episodes = _episodes(out)
        assert LEROBOT_EPISODE_COLUMNS <= set(episodes[0])
        assert [(e["dataset_from_index"], e["dataset_to_index"]) for e in episodes] == \
            [(e.start, e.stop) for e in ds.episodes]
        for key in CAMERAS.values():
            assert [(e[f"videos/{key}/from_timestamp"], e[f"videos/{key}/to_timestamp"]) for e in episodes] == \
                [(e.start / 30, e.stop / 30) for e in ds.episodes]
        assert set(episodes[1]["tasks"]) == set(frame_tasks[lens[0]:])

        stats = json.loads((out / "meta/stats.json").read_text())
        assert set(stats) == set(features)
        assert set(stats["observation.state"]) == LEROBOT_STATS
        robot = ds.read("robot_obs", 0, n).astype(np.float64)
        np.testing.assert_allclose(stats["observation.state"]["mean"], robot.mean(0), rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(stats["observation.state"]["std"], robot.std(0), rtol=1e-5, atol=1e-9)
        assert stats["observation.state"]["count"] == [n]
        image = np.asarray(stats[CAMERAS["rgb_static"]]["mean"])
        assert image.shape == (3, 1, 1) and 0 < image.min() and image.max() < 1  # per channel, in [0, 1]


def test_videos_decode_back_to_the_recorded_frames(played, tmp_path):
    out = export_lerobot(played, tmp_path / "lr", LeRobotExportConfig(episodes="whole"), progress=False)
    with open_dataset(played) as ds:
        for key, video in CAMERAS.items():
            decoded = _decode(out / LEROBOT_VIDEO_PATH.format(video_key=video, chunk_index=0, file_index=0))
            original = ds.read(key, 0, ds.n_frames).astype(np.float64)
            assert decoded.shape == original.shape
            error = np.abs(decoded - original).mean(axis=(1, 2, 3))
            assert error.max() < IMAGE_TOLERANCE
            shifted = np.abs(decoded[1:] - original[:-1]).mean(axis=(1, 2, 3))
            assert error[1:].mean() < shifted.mean()  # frame t is frame t, not its neighbour


# ---------------------------------------------------------------- round trips
def _assert_same_frames(a, ea_start, ea_stop, b, eb) -> None:
    for key in a.keys:
        x, y = a.read(key, ea_start, ea_stop), b.read(key, eb.start, eb.stop)
        if key in CAMERAS:
            assert np.abs(x.astype(np.float64) - y).mean() < IMAGE_TOLERANCE, key
        else:
            np.testing.assert_array_equal(y, x, err_msg=key)


def test_whole_episodes_round_trip_and_replay_exactly(played, tmp_path):
    out = export_lerobot(played, tmp_path / "lr", LeRobotExportConfig(episodes="whole"), progress=False)
    import_lerobot(out, tmp_path / "back.h5", progress=False)
    with open_dataset(played) as a, open_dataset(tmp_path / "back.h5") as b:
        assert b.keys == a.keys and b.image_size == a.image_size == SIZE
        assert [(e.start, e.stop, e.scene, e.seed) for e in b.episodes] == \
            [(e.start, e.stop, e.scene, e.seed) for e in a.episodes]
        assert b.annotations == a.annotations
        for ea, eb in zip(a.episodes, b.episodes):
            _assert_same_frames(a, ea.start, ea.stop, b, eb)
            np.testing.assert_array_equal(b.start_state(eb.index), a.start_state(ea.index))
            report = replay_episode(b, eb.index)
            assert report.from_start_state and report.max_error == 0.0


def test_annotation_episodes_round_trip_and_replay_from_their_own_start(played, tmp_path):
    out = export_lerobot(played, tmp_path / "lr", progress=False)  # the default: one episode per annotation
    with open_dataset(played) as a:
        anns = a.annotations
        assert json.loads((out / "meta/info.json").read_text())["total_episodes"] == len(anns)
        assert [e["tasks"] for e in _episodes(out)] == [[x.phrasing] for x in anns]
        import_lerobot(out, tmp_path / "back.h5", progress=False)
        with open_dataset(tmp_path / "back.h5") as b:
            assert b.n_episodes == len(anns)
            for x, eb in zip(anns, b.episodes):
                ea = a.episodes[x.episode]
                assert (len(eb), eb.scene, eb.seed) == (x.stop - x.start, ea.scene, ea.seed)
                assert [y for y in b.annotations if y.episode == eb.index] == \
                    [Annotation(eb.start, eb.stop, x.task, x.phrasing, eb.index)]
                _assert_same_frames(a, x.start, x.stop, b, eb)
                report = replay_episode(b, eb.index)  # its start state was replayed from the episode's own
                assert report.from_start_state and report.max_error == 0.0


def test_overlapping_annotations_novel_views_and_no_depth(tmp_path):
    src = tmp_path / "d.h5"
    write_synthetic(src, depth=True, novel=True, clean=True)  # annotations [1, n - 1) and [0, 2) overlap
    out = export_lerobot(src, tmp_path / "lr", LeRobotExportConfig(episodes="whole", unlabelled_task="idle"),
                         progress=False)
    features = json.loads((out / "meta/info.json").read_text())["features"]
    assert features["observation.images.novel"]["dtype"] == "video" and features["novel_theta"]["shape"] == [1]
    assert not any("depth" in k for k in features)
    tasks = _tasks(out)
    frame_tasks = [tasks[i] for i in _data(out)["task_index"].to_pylist()]
    # a frame under both annotations takes the later-starting one
    assert frame_tasks[:5] == ["press 0", "pull the drawer 0", "pull the drawer 0", "pull the drawer 0", "idle"]
    import_lerobot(out, tmp_path / "back.h5", progress=False)
    with open_dataset(src) as a, open_dataset(tmp_path / "back.h5") as b:
        assert b.keys == frame_keys(False, True, clean=True) and not b.has_depth
        assert b.annotations == a.annotations
        for key in ("robot_obs", "clean_actions", "novel_theta"):
            np.testing.assert_array_equal(b.read(key, 0, b.n_frames), a.read(key, 0, a.n_frames))
        assert b.read("rgb_static", 0, 1).shape == (1, *frame_spec("rgb_static")[0])  # the cameras' own size


def test_files_roll_over_past_their_size_limits(played, tmp_path):
    config = LeRobotExportConfig(episodes="whole", data_file_mb=1e-4)  # the videos follow the data files
    out = export_lerobot(played, tmp_path / "lr", config, progress=False)
    episodes = _episodes(out)
    assert [e["data/file_index"] for e in episodes] == [0, 1]
    key = CAMERAS["rgb_static"]
    assert [(e[f"videos/{key}/file_index"], e[f"videos/{key}/from_timestamp"]) for e in episodes] == [(0, 0), (1, 0)]
    assert len(list((out / "videos" / key / "chunk-000").glob("*.mp4"))) == 2
    import_lerobot(out, tmp_path / "back.h5", progress=False)
    with open_dataset(played) as a, open_dataset(tmp_path / "back.h5") as b:
        for ea, eb in zip(a.episodes, b.episodes, strict=True):
            _assert_same_frames(a, ea.start, ea.stop, b, eb)


def _strip_to_lerobot_made(root: Path) -> None:
    """Make an export look recorded by LeRobot from this desk: no nvs/ columns, no absolute_action."""
    for path in (root / "meta/episodes").glob("*/*.parquet"):
        table = pq.read_table(path)
        pq.write_table(table.select([c for c in table.column_names if not c.startswith("nvs/")]), path)
    for path in (root / "data").glob("*/*.parquet"):
        pq.write_table(pq.read_table(path).drop_columns(["absolute_action"]), path)
    info = json.loads((root / "meta/info.json").read_text())
    del info["features"]["absolute_action"]
    (root / "meta/info.json").write_text(json.dumps(info))


def test_import_of_a_dataset_lerobot_recorded(played, tmp_path):
    out = export_lerobot(played, tmp_path / "lr", progress=False)
    _strip_to_lerobot_made(out)
    with pytest.raises(DatasetError, match="pass a scene"):
        import_lerobot(out, tmp_path / "none.h5", progress=False)
    import_lerobot(out, tmp_path / "back.h5", scene="d", progress=False)
    with open_dataset(played) as a, open_dataset(tmp_path / "back.h5") as b:
        assert {e.scene for e in b.episodes} == {"D"} and b.start_state(0) is None
        for x, eb in zip(a.annotations, b.episodes, strict=True):
            # one annotation per run of a task, its string as task and phrasing
            assert [(y.start, y.stop, y.task, y.phrasing) for y in b.annotations if y.episode == eb.index] == \
                [(eb.start, eb.stop, x.phrasing, x.phrasing)]
            # the absolute action is the TCP pose the step reached: the next frame's, the last repeats its own
            want = a.read("actions", x.start, x.stop)
            got = b.read("actions", eb.start, eb.stop)
            np.testing.assert_array_equal(got[:-1], want[:-1])
            np.testing.assert_array_equal(got[-1, :6], b.read("robot_obs", eb.stop - 1, eb.stop)[0, :6])
        assert not replay_episode(b, 0).from_start_state  # replay falls back to the observation vectors


# ---------------------------------------------------------------- errors and the CLI
def test_bad_inputs_are_refused_with_a_reason(played, tmp_path):
    with pytest.raises(ValueError, match="episodes must be one of"):
        LeRobotExportConfig(episodes="frames")
    with pytest.raises(ValueError, match="crf"):
        LeRobotExportConfig(crf=60)
    out = export_lerobot(played, tmp_path / "lr", progress=False)
    with pytest.raises(ValueError, match="not empty"):
        export_lerobot(played, out, progress=False)
    odd = tmp_path / "odd.h5"
    with open_dataset(played) as ds, DatasetWriter(odd, {}, clean=True, image_size=33) as w:
        w.append_episode(ds.window(0, 4) | {k: np.zeros((4, 33, 33, 3), np.uint8) for k in CAMERAS},
                         [Annotation(0, 4, "turn_on_led", "press")])
    with pytest.raises(ValueError, match="even sides"):
        export_lerobot(odd, tmp_path / "odd", progress=False)
    with pytest.raises(DatasetError, match="info.json"):
        import_lerobot(tmp_path / "nowhere", tmp_path / "x.h5", progress=False)
    info_path = out / "meta/info.json"
    info = json.loads(info_path.read_text())
    info_path.write_text(json.dumps({**info, "codebase_version": "v2.1"}))
    with pytest.raises(DatasetError, match="v2.1.*convert"):
        import_lerobot(out, tmp_path / "x.h5", progress=False)
    info["features"]["observation.state"]["shape"] = [14]
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetError, match=r"observation.state has shape \[14\]"):
        import_lerobot(out, tmp_path / "x.h5", progress=False)
    del info["features"]["action"]
    info["features"]["observation.state"]["shape"] = [15]
    info_path.write_text(json.dumps(info))
    with pytest.raises(DatasetError, match="no action"):
        import_lerobot(out, tmp_path / "x.h5", progress=False)


def test_cli_exports_and_imports_the_lerobot_format(played, tmp_path, capsys):
    out, back = tmp_path / "lr", tmp_path / "back.h5"
    cli_main(["export", "--format", "lerobot", str(played), str(out), "--episodes", "whole", "--crf", "0"])
    assert f"wrote {out}" in capsys.readouterr().out
    cli_main(["import", "--format", "lerobot", str(out), str(back)])
    import_lerobot(export_lerobot(played, tmp_path / "lr18", LeRobotExportConfig(episodes="whole"), progress=False),
                   tmp_path / "back18.h5", progress=False)
    with open_dataset(played) as a, open_dataset(back) as b, open_dataset(tmp_path / "back18.h5") as c:
        assert b.annotations == a.annotations
        frames = a.read("rgb_gripper", 0, a.n_frames).astype(np.float64)
        lossless, default = (np.abs(frames - x.read("rgb_gripper", 0, x.n_frames)).mean() for x in (b, c))
        assert lossless < default  # --crf 0 reached the encoder (what is left is yuv420p's colour sampling)
    with pytest.raises(SystemExit, match="episodes must be one of"):
        cli_main(["export", "--format", "lerobot", str(played), str(tmp_path / "x"), "--episodes", "frames"])
    with pytest.raises(SystemExit):
        cli_main(["export", "--format", "lerobot", str(played), str(tmp_path / "y"), "--compress"])
    assert "--compress applies to --format calvin only" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli_main(["export", str(played), str(tmp_path / "z"), "--episodes", "whole"])
    assert "--episodes applies to --format lerobot only" in capsys.readouterr().err


# ---------------------------------------------------------------- the real lerobot package
@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("NVS_LEROBOT_VENV"),
                    reason="set NVS_LEROBOT_VENV to a venv with lerobot (scripts/lerobot_check.sh builds one)")
@pytest.mark.parametrize("mode", ["annotations", "whole"])
def test_lerobots_own_loader_reads_the_export(played, tmp_path, mode):
    """LeRobotDataset loads the export: frames, actions, tasks, fps, decoded video; ACT and Diffusion train on it."""
    out = export_lerobot(played, tmp_path / "lr", LeRobotExportConfig(episodes=mode), progress=False)
    with open_dataset(played) as ds:
        if mode == "whole":  # each LeRobot frame's source frame, task and episode
            rows = np.arange(ds.n_frames)
            tasks = ["play"] * ds.n_frames
            for a in ds.annotations:
                tasks[a.start:a.stop] = [a.phrasing] * (a.stop - a.start)
            episode = np.concatenate([np.full(len(e), e.index) for e in ds.episodes])
        else:
            rows = np.concatenate([np.arange(a.start, a.stop) for a in ds.annotations])
            tasks = [a.phrasing for a in ds.annotations for _ in range(a.start, a.stop)]
            episode = np.concatenate([np.full(a.stop - a.start, i) for i, a in enumerate(ds.annotations)])
        n = len(rows)
        first_stop = int(np.flatnonzero(episode == episode[0])[-1]) + 1
        picks = np.unique([0, 1, first_stop - 1, first_stop, n // 2, n - 1])
        full = ds.window(0, ds.n_frames)
        expected = {"fps": np.array(ds.fps), "action": full["rel_actions"][rows],
                    "observation.state": full["robot_obs"][rows],
                    "observation.environment_state": full["scene_obs"][rows],
                    "episode_index": episode, "task": np.array(tasks), "image_index": picks,
                    "camera_keys": np.array(list(CAMERAS.values())),
                    **{video: full[key][rows[picks]] for key, video in CAMERAS.items()}}
    np.savez(tmp_path / "expected.npz", **expected)
    assert "lerobot check passed" in _in_lerobot_venv("check", out, tmp_path / "expected.npz", "--train")


def _in_lerobot_venv(*args) -> str:
    """Run scripts/lerobot_check.py in the lerobot venv; its stdout."""
    python = Path(os.environ["NVS_LEROBOT_VENV"]) / "bin" / "python"
    run = subprocess.run([str(python), str(CHECK_SCRIPT), *map(str, args)], check=False, capture_output=True,
                         text=True, timeout=900, env={**os.environ, "HF_HUB_OFFLINE": "1"})
    sys.stdout.write(run.stdout)
    assert run.returncode == 0, run.stderr[-4000:]
    return run.stdout


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("NVS_LEROBOT_VENV"),
                    reason="set NVS_LEROBOT_VENV to a venv with lerobot (scripts/lerobot_check.sh builds one)")
def test_a_dataset_lerobots_recorder_wrote_imports(played, tmp_path):
    """LeRobot's own recorder (AV1 videos, none of our columns) writes our frames; the import reads them back."""
    with open_dataset(played) as ds:
        full = ds.window(0, ds.n_frames)
        tasks = ["play"] * ds.n_frames
        for a in ds.annotations:
            tasks[a.start:a.stop] = [a.phrasing] * (a.stop - a.start)
        np.savez(tmp_path / "frames.npz", fps=np.array(ds.fps), action=full["rel_actions"],
                 **{"observation.state": full["robot_obs"], "observation.environment_state": full["scene_obs"]},
                 episode_index=np.concatenate([np.full(len(e), e.index) for e in ds.episodes]),
                 task=np.array(tasks), camera_keys=np.array(list(CAMERAS.values())),
                 **{video: full[key] for key, video in CAMERAS.items()})
        _in_lerobot_venv("record", tmp_path / "frames.npz", tmp_path / "recorded")
        import_lerobot(tmp_path / "recorded", tmp_path / "back.h5", scene="D", progress=False)
        with open_dataset(tmp_path / "back.h5") as b:
            assert [len(e) for e in b.episodes] == [len(e) for e in ds.episodes]
            for key in ("robot_obs", "scene_obs", "rel_actions"):
                np.testing.assert_array_equal(b.read(key, 0, b.n_frames), full[key])
            for key in CAMERAS:
                error = np.abs(b.read(key, 0, b.n_frames).astype(np.float64) - full[key]).mean(axis=(1, 2, 3))
                assert error.max() < IMAGE_TOLERANCE, key
            labelled = [(x.start, x.stop, x.phrasing) for x in b.annotations if x.phrasing != "play"]
            assert labelled == [(x.start, x.stop, x.phrasing) for x in ds.annotations]
