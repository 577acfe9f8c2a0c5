"""Images stored at a chosen size, and images rendered afterwards for a state-only dataset."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from nvs_envs.data import DatasetError, DatasetWriter, open_dataset
from nvs_envs.data.cli import main as cli_main
from nvs_envs.data.collector import CollectConfig, collect
from nvs_envs.data.render import RenderConfig, render_dataset
from nvs_envs.images import resize_images

LED = CollectConfig(scenes=("D",), seed=1, tasks=("turn_on_led", "turn_off_led"), tasks_per_episode=2,
                    subtask_steps=90, cycle_tasks=True, expert={"action_noise": 0.05})


def _state_only(tmp_path, episodes: int = 2):
    path = tmp_path / "state.h5"
    collect(replace(LED, images=False), path, episodes=episodes, progress=False)
    return path


def test_rendering_a_state_only_file_gives_what_collecting_with_images_records(tmp_path):
    sized = tmp_path / "sized.h5"
    collect(replace(LED, image_size=32), sized, episodes=2, progress=False)
    rendered = render_dataset(_state_only(tmp_path), tmp_path / "rendered.h5", RenderConfig(image_size=32),
                              workers=2, progress=False)
    assert rendered.n_episodes == 2
    with open_dataset(sized) as a, open_dataset(rendered.path) as b:
        assert a.image_size == b.image_size == 32 and a.keys == b.keys
        for key in a.keys:
            np.testing.assert_array_equal(a.read(key, 0, a.n_frames), b.read(key, 0, b.n_frames), err_msg=key)
        assert a.annotations == b.annotations and a.episodes == b.episodes
        assert b.read("rgb_static", 0, b.n_frames).shape[1:] == (32, 32, 3)
        assert b.read("rgb_static", 0, 1).std() > 10  # a rendered desk, not a blank frame


def test_stored_images_are_the_models_resize_of_the_full_render(tmp_path):
    full, sized = tmp_path / "full.h5", tmp_path / "sized.h5"
    collect(LED, full, episodes=1, progress=False)
    collect(replace(LED, image_size=40), sized, episodes=1, progress=False)
    with open_dataset(full) as a, open_dataset(sized) as b:
        assert a.image_size is None
        for key in ("rgb_static", "rgb_gripper"):
            np.testing.assert_array_equal(resize_images(a.read(key, 0, 20), 40), b.read(key, 0, 20))
    config = {"made": "by hand"}
    with pytest.raises(DatasetError, match="images at side 40"):  # a resume at another size is refused
        DatasetWriter(sized, open_dataset(sized).config, clean=True, image_size=64)
    with pytest.raises(ValueError, match="depth"):
        DatasetWriter(tmp_path / "d.h5", config, depth=True, image_size=64)
    with pytest.raises(ValueError, match="image_size must be from 16"):
        DatasetWriter(tmp_path / "big.h5", config, image_size=200)


def test_render_resumes_and_refuses_what_it_cannot_replay(tmp_path):
    src = _state_only(tmp_path)
    out = tmp_path / "out.h5"
    first = render_dataset(src, out, RenderConfig(image_size=24), episodes=1, progress=False)
    assert (first.new_episodes, first.n_episodes) == (1, 1)
    again = render_dataset(src, out, RenderConfig(image_size=24), progress=False)
    assert (again.new_episodes, again.n_episodes) == (1, 2)
    with pytest.raises(DatasetError, match="another config"):
        render_dataset(src, out, RenderConfig(image_size=32), progress=False)
    with pytest.raises(ValueError, match="already has camera images"):
        render_dataset(out, tmp_path / "twice.h5", progress=False)

    with open_dataset(src) as ds:  # the same episode with its states moved off what its actions reach
        frames = ds.window(ds.episodes[0].start, ds.episodes[0].stop)
        frames["robot_obs"][5:, 0] += 0.01
        state, config, keys = ds.start_state(0), ds.config, ds.keys
    with DatasetWriter(tmp_path / "moved.h5", config, images=False, clean="clean_actions" in keys) as w:
        w.append_episode(frames, scene="D", start_state=state)
    with pytest.raises(DatasetError, match="episode 0 does not replay: at frame 5"):
        render_dataset(tmp_path / "moved.h5", tmp_path / "m.h5", progress=False)
    with DatasetWriter(tmp_path / "bare.h5", config, images=False, clean="clean_actions" in keys) as w:
        w.append_episode(frames, scene="D")  # no start state, as imported data
    with pytest.raises(DatasetError, match="episode 0 has no start state"):
        render_dataset(tmp_path / "bare.h5", tmp_path / "b.h5", progress=False)


def test_render_cli(tmp_path, capsys):
    src = _state_only(tmp_path, episodes=1)
    cli_main(["render", str(src), str(tmp_path / "r.h5"), "--image-size", "20", "--no-progress"])
    assert "now 1 episodes" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="image_size must be from 16"):
        cli_main(["render", str(src), str(tmp_path / "r2.h5"), "--image-size", "8", "--no-progress"])


def test_render_adds_novel_views_of_the_backend_asked_for(tmp_path):
    src = _state_only(tmp_path, episodes=1)
    cli_main(["render", str(src), str(tmp_path / "fused.h5"), "--image-size", "20", "--novel-view",
              "--novel-backend", "fused",
              "--no-progress"])
    with open_dataset(tmp_path / "fused.h5") as ds:
        assert ds.has_novel and ds.config["novel_backend"] == "fused"
        novel = ds.read("rgb_novel", 0, ds.n_frames)
        assert novel.shape[1:] == (20, 20, 3) and novel[0].std() > 10  # frame 0 is a keyframe
    rendered = render_dataset(src, tmp_path / "warp.h5", RenderConfig(image_size=20, novel_view=True), progress=False)
    with open_dataset(rendered.path) as ds:
        assert ds.has_novel and "novel_backend" not in ds.config  # the default is left out
    with pytest.raises(ValueError, match="unknown novel_backend 'genwarp'"):
        RenderConfig(novel_view=True, novel_backend="genwarp")
