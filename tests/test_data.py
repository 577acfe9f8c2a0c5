"""The play-data store, collector, replay, CLI and CALVIN export/import (nvs_envs.data)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import h5py
import numpy as np
import pytest

from nvs_envs.data import (Annotation, ConcatDataset, DatasetError, DatasetWriter, PlayDataset, open_dataset,
                           open_datasets)
from nvs_envs.data.calvin import export_calvin, import_calvin
from nvs_envs.data.cli import main as cli_main
from nvs_envs.data.collector import CollectConfig, collect, collect_episode
from nvs_envs.data.replay import pack_state, replay_episode, unpack_state
from nvs_envs.data.store import FRAME_SPECS, frame_keys
from nvs_envs.tasks.language import train_phrasings

LED_AND_DRAWER = ("turn_on_led", "turn_off_led", "open_drawer", "close_drawer")


class ButtonPresser:
    """Stand-in expert: moves the closed gripper above the button, presses it, rises again.

    It succeeds at the LED tasks and fails the others, so episodes have labelled and unlabelled parts.
    """

    def __init__(self, task: str, env, rng: np.random.Generator, config=None) -> None:
        self.sim, self.rng = env.sim, rng
        top = self.sim.data.body("button").xpos.copy()
        self.waypoints = [top + [0, 0, 0.08], top + [0, 0, -0.02], top + [0, 0, 0.08]]
        self.done, self._i, self._t = False, 0, 0

    def act(self) -> np.ndarray:
        if self._i >= len(self.waypoints):
            self.done = True
            return np.array([0, 0, 0, 0, 0, 0, -1.0])
        d = self.waypoints[self._i] - self.sim.data.site_xpos[self.sim.tcp_site]
        self._t += 1
        if np.linalg.norm(d) < 0.01 or self._t > 30:
            self._i, self._t = self._i + 1, 0
        a = np.zeros(7)
        a[:3] = np.clip(d / 0.02, -1, 1) + self.rng.normal(0, 0.05, 3)
        a[6] = -1.0
        return a


class DyingButtonPresser(ButtonPresser):
    """A ButtonPresser whose process dies the first time one is made while $NVS_TEST_DIE_MARKER does not exist."""

    def __init__(self, task: str, env, rng: np.random.Generator, config=None) -> None:
        marker = os.environ.get("NVS_TEST_DIE_MARKER")
        if marker and not os.path.exists(marker):
            open(marker, "w").close()
            os._exit(3)
        super().__init__(task, env, rng, config)


TINY = CollectConfig(scenes=("A", "D"), seed=3, tasks=LED_AND_DRAWER, tasks_per_episode=3, subtask_steps=40,
                     done_patience=2)


def synthetic_episode(i: int, n: int, depth: bool = False, novel: bool = False,
                      clean: bool = False) -> dict[str, np.ndarray]:
    """Frames whose values encode (episode, frame), so any misplaced row shows."""
    rng = np.random.default_rng(i)
    out = {}
    for k in frame_keys(depth, novel, clean=clean):
        shape, dtype = FRAME_SPECS[k]
        base = (np.arange(n) + 100 * i).reshape((n,) + (1,) * len(shape))
        noise = rng.integers(0, 4, (n, *shape))
        out[k] = ((base + noise) % 256).astype(dtype) if dtype.kind == "u" else (base + noise / 8).astype(dtype)
    return out


def write_synthetic(path, lens=(5, 7), scenes=("D", "A"), depth=False, novel=False, config=None, clean=False):
    with DatasetWriter(path, config or {"kind": "synthetic"}, depth=depth, novel=novel, clean=clean) as w:
        for i, (n, scene) in enumerate(zip(lens, scenes)):
            anns = [Annotation(1, n - 1, "open_drawer", f"pull the drawer {i}"), {"start": 0, "stop": 2,
                    "task": "turn_on_led", "phrasing": f"press {i}"}]
            w.append_episode(synthetic_episode(i, n, depth, novel, clean), anns, scene=scene, seed=10 + i,
                             start_state=np.arange(20.0) + i)


# ---------------------------------------------------------------- store
def test_round_trip_and_windows(tmp_path):
    path = tmp_path / "d.h5"
    write_synthetic(path, depth=True, novel=True, clean=True)
    with open_dataset(path) as ds:
        assert ds.n_frames == 12 and ds.n_episodes == 2 and ds.has_depth and ds.has_novel
        assert set(ds.keys) == set(FRAME_SPECS)
        assert [(e.start, e.stop, e.scene, e.seed) for e in ds.episodes] == [(0, 5, "D", 10), (5, 12, "A", 11)]
        assert ds.annotations[2] == Annotation(6, 11, "open_drawer", "pull the drawer 1", 1)
        assert ds.annotations[3] == Annotation(5, 7, "turn_on_led", "press 1", 1)
        full = {k: np.concatenate([synthetic_episode(0, 5, True, True, True)[k],
                                   synthetic_episode(1, 7, True, True, True)[k]])
                for k in ds.keys}
        win = ds.window(3, 9)  # crosses the episode boundary
        for k in ds.keys:
            assert win[k].dtype == FRAME_SPECS[k][1]
            np.testing.assert_array_equal(win[k], full[k][3:9])
        np.testing.assert_array_equal(ds.read("rgb_static", 11, 12), full["rgb_static"][11:12])
        assert ds.episode_of(5).index == 1 and ds.episode_of(4).index == 0
        np.testing.assert_array_equal(ds.start_state(1), np.arange(20.0) + 1)
        with pytest.raises(IndexError):
            ds.read("robot_obs", 10, 13)
        with pytest.raises(KeyError, match="unknown key"):
            ds.read("rgb_tactile", 0, 1)
        assert ds.config == {"kind": "synthetic"}


def test_several_files_read_as_one_dataset(tmp_path):
    write_synthetic(tmp_path / "a.h5", lens=(5, 7), depth=True, novel=True)
    with DatasetWriter(tmp_path / "b.h5", {"kind": "later"}, novel=True) as w:
        w.append_episode(synthetic_episode(2, 6, novel=True), [Annotation(0, 4, "turn_off_led", "press again")],
                         scene="D", seed=12)
    a, b = open_dataset(tmp_path / "a.h5"), open_dataset(tmp_path / "b.h5")
    both = open_datasets([tmp_path / "a.h5", tmp_path / "b.h5"])
    assert isinstance(both, ConcatDataset) and both.n_frames == 18 and both.n_episodes == 3
    assert set(both.keys) == set(b.keys) and "depth_static" not in both.keys  # what every file has
    assert [(e.index, e.start, e.stop, e.seed) for e in both.episodes] == [(0, 0, 5, 10), (1, 5, 12, 11),
                                                                           (2, 12, 18, 12)]
    assert both.annotations[:4] == a.annotations
    assert both.annotations[4] == Annotation(12, 16, "turn_off_led", "press again", 2)
    for key in both.keys:  # a window across the files' boundary, and ranges inside either file
        whole = np.concatenate([a.read(key, 0, 12), b.read(key, 0, 6)])
        for start, stop in ((9, 15), (0, 18), (13, 17), (2, 4), (12, 12)):
            np.testing.assert_array_equal(both.read(key, start, stop), whole[start:stop])
    assert both.configs == [{"kind": "synthetic"}, {"kind": "later"}] and both.members[1][1] == 12
    with pytest.raises(IndexError):
        both.read("robot_obs", 10, 19)
    with pytest.raises(KeyError, match="every member"):
        both.read("depth_static", 0, 1)
    assert isinstance(open_datasets([tmp_path / "a.h5"]), PlayDataset)
    with pytest.raises(ValueError, match="given twice"):
        open_datasets([tmp_path / "a.h5", tmp_path / "." / "a.h5"])
    with pytest.raises(DatasetError, match="no such"):
        open_datasets([tmp_path / "a.h5", tmp_path / "missing.h5"])


def test_writer_rejects_bad_episodes(tmp_path):
    with DatasetWriter(tmp_path / "d.h5", {}) as w:
        frames = synthetic_episode(0, 4)
        with pytest.raises(ValueError, match="missing"):
            w.append_episode({k: v for k, v in frames.items() if k != "actions"})
        with pytest.raises(ValueError, match="shape"):
            w.append_episode({**frames, "robot_obs": frames["robot_obs"][:, :14]})
        with pytest.raises(ValueError, match="outside the episode"):
            w.append_episode(frames, [Annotation(2, 5, "open_drawer", "x")])
        with pytest.raises(ValueError, match="unknown scene"):
            w.append_episode(frames, scene="E")
        assert w.n_episodes == 0


def test_resume_truncates_a_partial_write(tmp_path):
    path = tmp_path / "d.h5"
    write_synthetic(path)
    with h5py.File(path, "r+") as f:  # what a writer killed mid-episode leaves: rows past the committed counts
        for k in frame_keys(False, False):
            f[k].resize(20, axis=0)
        for k in ("start", "stop", "seed"):
            f["episodes"][k].resize(3, axis=0)
        f["lang/start"].resize(9, axis=0)
    with open_dataset(path) as ds:
        assert (ds.n_frames, ds.n_episodes, len(ds.annotations)) == (12, 2, 4)
    with DatasetWriter(path, {"kind": "synthetic"}) as w:
        assert (w.n_frames, w.n_episodes) == (12, 2)
        w.append_episode(synthetic_episode(2, 3), [Annotation(0, 3, "open_drawer", "x")], scene="B", seed=12)
    with open_dataset(path) as ds, h5py.File(path, "r") as f:
        assert f["robot_obs"].shape[0] == 15 and f["lang/start"].shape[0] == 5
        assert ds.episodes[2].start == 12 and ds.annotations[-1] == Annotation(12, 15, "open_drawer", "x", 2)
        np.testing.assert_array_equal(ds.read("rgb_static", 12, 15), synthetic_episode(2, 3)["rgb_static"])
        assert ds.start_state(2) is None  # an episode without a start state reads as None


KILL_WRITER = textwrap.dedent("""
    import sys
    sys.path.insert(0, sys.argv[2])
    from test_data import synthetic_episode
    from nvs_envs.data import DatasetWriter
    w = DatasetWriter(sys.argv[1], {"kind": "synthetic"})
    i = w.n_episodes
    while True:
        w.append_episode(synthetic_episode(i, 40 + i % 7), scene="D", seed=i)
        print(i, flush=True)
        i += 1
""")


def test_resume_after_a_killed_writer(tmp_path):
    path = tmp_path / "d.h5"
    rng = np.random.default_rng(0)
    for _ in range(2):
        proc = subprocess.Popen([sys.executable, "-c", KILL_WRITER, str(path), os.path.dirname(__file__)],
                                stdout=subprocess.PIPE, text=True)
        for _ in range(2):  # two more episodes committed, then a kill at a random moment of the next
            assert proc.stdout.readline(), "the writer died"
        time.sleep(float(rng.uniform(0.0, 0.3)))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        with open_dataset(path) as ds:
            assert ds.n_episodes >= 2
            for ep in ds.episodes:
                want = synthetic_episode(ep.index, 40 + ep.index % 7)
                np.testing.assert_array_equal(ds.read("rgb_static", ep.start, ep.stop), want["rgb_static"])
                np.testing.assert_array_equal(ds.read("actions", ep.start, ep.stop), want["actions"])


def test_corrupt_foreign_and_missing_files(tmp_path):
    good = tmp_path / "good.h5"
    write_synthetic(good)
    truncated = tmp_path / "truncated.h5"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"not an hdf5 file" * 100)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    broken = tmp_path / "broken.h5"
    write_synthetic(broken)
    with h5py.File(broken, "r+") as f:
        f.attrs["n_frames"] = 99  # counts that claim more than the file holds
    for path, match in ((truncated, "cannot open"), (garbage, "cannot open"), (foreign, "not an nvs-desk-play"),
                        (broken, "corrupt"), (tmp_path / "absent.h5", "no such")):
        with pytest.raises(DatasetError, match=match) as err:
            open_dataset(path)
        assert str(path) in str(err.value)
        if path.exists():
            with pytest.raises(DatasetError, match=str(path.name)):
                DatasetWriter(path, {"kind": "synthetic"})


def test_config_and_flags_mismatch(tmp_path):
    path = tmp_path / "d.h5"
    write_synthetic(path, config={"seed": 0, "scenes": ["D"]})
    with pytest.raises(DatasetError, match="seed: file 0 vs now 1"):
        DatasetWriter(path, {"seed": 1, "scenes": ["D"]})
    with pytest.raises(DatasetError, match="depth"):
        DatasetWriter(path, {"seed": 0, "scenes": ["D"]}, depth=True)


# ---------------------------------------------------------------- collector
def test_collect_episode_records_and_labels():
    data = collect_episode(TINY, 1, ButtonPresser)
    f = data.frames
    assert data.scene == "D" and set(f) == set(frame_keys(False, False, clean=True))
    np.testing.assert_array_equal(f["clean_actions"], f["rel_actions"])  # the stand-in has no noise to leave out
    n = data.n_steps
    assert f["rgb_static"].shape == (n, 200, 200, 3) and f["rgb_gripper"].shape == (n, 84, 84, 3)
    moved = np.abs(np.diff(f["rgb_gripper"].astype(np.int16), axis=0)).sum(axis=(1, 2, 3))
    assert np.mean(moved > 0) > 0.8  # each frame its own image (no reused render buffer)
    # absolute action t = the TCP pose of frame t + 1, gripper = the sent one
    np.testing.assert_array_equal(f["actions"][:-1, :6], f["robot_obs"][1:, :6])
    np.testing.assert_array_equal(f["actions"][:, 6], f["rel_actions"][:, 6])
    assert set(np.unique(f["rel_actions"][:, 6])) <= {-1.0, 1.0}
    assert len(data.attempts) == 3 and any(ok for _, ok in data.attempts)
    labelled = [t for t, ok in data.attempts if ok]
    assert [a.task for a in data.annotations] == labelled
    assert all(a.task.endswith("led") for a in data.annotations)  # the stand-in only presses the button
    led = f["scene_obs"][:, 5]
    for a in data.annotations:  # a labelled window is where the LED flipped, ending at the flip
        assert led[a.start] == float(a.task == "turn_off_led") and a.stop <= n
        assert np.all(led[a.start:a.stop] == led[a.start]) and (a.stop == n or led[a.stop] != led[a.start])


def test_a_lead_in_agent_acts_first_and_only_the_experts_part_is_labelled(tmp_path):
    plain = CollectConfig(**{**TINY.__dict__, "images": False, "tasks": ("turn_on_led", "turn_off_led")})
    led = CollectConfig(**{**plain.__dict__, "lead_in": "random", "lead_in_steps": 12})
    assert (collect_episode(plain, 2, ButtonPresser).frames["rel_actions"][:, 6] == -1.0).all()
    data = collect_episode(led, 2, ButtonPresser)
    grip = data.frames["rel_actions"][:, 6]
    opened = np.flatnonzero(grip == 1.0)  # only the random agent opens the gripper; the stand-in holds it closed
    assert 0 < len(opened) <= 12 * led.tasks_per_episode and data.annotations
    for a in data.annotations:
        assert (grip[a.start:a.stop] == -1.0).all() and a.phrasing in train_phrasings(a.task)
    collect(led, tmp_path / "led.h5", episodes=1, expert_factory=ButtonPresser, progress=False)
    with open_dataset(tmp_path / "led.h5") as ds:
        assert ds.config["lead_in"] == "random" and ds.config["lead_in_steps"] == 12
    other = CollectConfig(**{**led.__dict__, "lead_in": "expert"})
    with pytest.raises(DatasetError, match="lead_in"):
        collect(other, tmp_path / "led.h5", episodes=2, expert_factory=ButtonPresser, progress=False)
    assert "lead_in" not in TINY.to_dict()  # files collected without one still resume
    with pytest.raises(ValueError, match="lead_in_steps must be >= 1"):
        CollectConfig(lead_in="random", lead_in_steps=0)
    with pytest.raises(FileNotFoundError, match="no/such.pt"):
        CollectConfig(lead_in="no/such.pt")
    with pytest.raises(SystemExit, match="--lead-in-steps needs --lead-in"):
        cli_main(["--out", str(tmp_path / "x.h5"), "--episodes", "1", "--lead-in-steps", "5"])


@pytest.mark.parametrize("backend", ["warp", "fused"])
def test_depth_and_novel_view_recording(tmp_path, backend):
    config = CollectConfig(**{**TINY.__dict__, "depth": True, "novel_view": True, "novel_backend": backend,
                              "tasks_per_episode": 1})
    collect(config, tmp_path / "d.h5", episodes=1, expert_factory=ButtonPresser, progress=False)
    with open_dataset(tmp_path / "d.h5") as ds:
        assert ds.has_depth and ds.has_novel
        assert ds.config.get("novel_backend", "warp") == backend  # the default is left out of the file's config
        w = ds.window(0, ds.n_frames)
        assert w["depth_static"].dtype == np.float32 and 0.5 < float(w["depth_static"].min()) < 10.0
        assert w["rgb_novel"][0].any() and np.all(w["novel_theta"] > 0)  # frame 0 is a keyframe
    with pytest.raises(ValueError, match="unknown novel_backend 'genwarp'"):
        CollectConfig(novel_view=True, novel_backend="genwarp")


def test_a_noisy_expert_records_its_clean_actions_beside_the_executed_ones(tmp_path):
    config = CollectConfig(scenes=("D",), seed=0, tasks=("open_drawer",), tasks_per_episode=1, images=False,
                           expert={"action_noise": 0.1})
    data = collect_episode(config, 0)
    f = data.frames
    assert set(f) == {"robot_obs", "scene_obs", "actions", "rel_actions", "clean_actions"}  # no images
    noise = f["rel_actions"][:, :6] - f["clean_actions"][:, :6]
    assert 0.05 < noise.std() < 0.15  # the DART noise, off the label
    np.testing.assert_array_equal(f["clean_actions"][:, 6], f["rel_actions"][:, 6])
    assert np.abs(f["clean_actions"]).max() <= 1.0


def test_per_task_collection_reaches_every_task_in_turn_and_resumes(tmp_path):
    tasks = ("turn_on_led", "turn_off_led", "open_drawer")
    config = CollectConfig(scenes=("D",), seed=0, tasks=tasks, tasks_per_episode=1, cycle_tasks=True, images=False)
    path = tmp_path / "p.h5"
    summary = collect(config, path, per_task=1, progress=False)
    with open_dataset(path) as ds:
        firsts = [a.task for a in ds.annotations]
        assert summary.n_episodes == 3 and firsts == list(tasks)  # episode i starts with task i mod 3
    collect(config, path, per_task=2, progress=False)
    with open_dataset(path) as ds:
        counts = {t: sum(a.task == t for a in ds.annotations) for t in tasks}
        assert counts == {t: 2 for t in tasks} and ds.n_episodes == 6
    parallel = tmp_path / "q.h5"
    collect(config, parallel, per_task=2, workers=2, progress=False)
    with open_dataset(path) as a, open_dataset(parallel) as b:
        assert a.n_frames == b.n_frames
        np.testing.assert_array_equal(a.read("rel_actions", 0, a.n_frames), b.read("rel_actions", 0, b.n_frames))
    with pytest.raises(ValueError, match="cycle_tasks"):
        collect(CollectConfig(scenes=("D",), images=False), tmp_path / "x.h5", per_task=1, progress=False)


def test_a_per_task_run_names_the_tasks_it_cannot_demonstrate(tmp_path):
    config = CollectConfig(scenes=("D",), seed=0, tasks=("turn_on_led", "open_drawer"), tasks_per_episode=1,
                           cycle_tasks=True, images=False, subtask_steps=5)  # 5 steps: nothing succeeds
    with pytest.raises(RuntimeError, match=r"open_drawer \(0\).*turn_on_led \(0\)"):
        collect(config, tmp_path / "p.h5", per_task=1, progress=False)
    with open_dataset(tmp_path / "p.h5") as ds:  # what was collected is kept
        assert ds.n_episodes == 3 * 2


def test_worker_count_invariance(tmp_path):
    one, two = tmp_path / "one.h5", tmp_path / "two.h5"
    s1 = collect(TINY, one, episodes=2, workers=1, expert_factory=ButtonPresser, progress=False)
    s2 = collect(TINY, two, episodes=2, workers=2, expert_factory=ButtonPresser, progress=False)
    assert s1.new_steps == s2.new_steps > 0 and s1.successes == s2.successes
    with open_dataset(one) as a, open_dataset(two) as b:
        assert a.episodes == b.episodes and a.annotations == b.annotations and a.config == b.config
        assert [e.scene for e in a.episodes] == ["A", "D"]
        for k in a.keys:
            np.testing.assert_array_equal(a.read(k, 0, a.n_frames), b.read(k, 0, b.n_frames))


def test_a_worker_that_dies_mid_episode_is_replaced_and_the_file_is_unchanged(tmp_path, monkeypatch):
    monkeypatch.setenv("NVS_TEST_DIE_MARKER", str(tmp_path / "died"))
    two, one = tmp_path / "two.h5", tmp_path / "one.h5"
    s2 = collect(TINY, two, episodes=3, workers=2, expert_factory=DyingButtonPresser, progress=False)
    assert (tmp_path / "died").exists()  # one episode killed its worker and was collected again
    s1 = collect(TINY, one, episodes=3, workers=1, expert_factory=DyingButtonPresser, progress=False)
    assert s1.new_episodes == s2.new_episodes == 3 and s1.new_steps == s2.new_steps
    with open_dataset(one) as a, open_dataset(two) as b:
        assert a.episodes == b.episodes and a.annotations == b.annotations and a.config == b.config
        for k in a.keys:
            np.testing.assert_array_equal(a.read(k, 0, a.n_frames), b.read(k, 0, b.n_frames))


def test_resume_continues_without_duplicates(tmp_path):
    whole, parts = tmp_path / "whole.h5", tmp_path / "parts.h5"
    collect(TINY, whole, episodes=3, expert_factory=ButtonPresser, progress=False)
    collect(TINY, parts, episodes=1, expert_factory=ButtonPresser, progress=False)
    collect(TINY, parts, episodes=3, expert_factory=ButtonPresser, progress=False)
    assert collect(TINY, parts, episodes=3, expert_factory=ButtonPresser, progress=False).new_episodes == 0
    with open_dataset(whole) as a, open_dataset(parts) as b:
        assert a.episodes == b.episodes and a.annotations == b.annotations
        np.testing.assert_array_equal(a.read("rgb_gripper", 0, a.n_frames), b.read("rgb_gripper", 0, b.n_frames))
    by_steps = tmp_path / "steps.h5"  # --steps N stops at the first episode that reaches N
    with open_dataset(whole) as a:
        target = a.episodes[1].stop - 1
    collect(TINY, by_steps, steps=target, expert_factory=ButtonPresser, progress=False)
    with open_dataset(whole) as a, open_dataset(by_steps) as b:
        assert b.episodes == a.episodes[:2]
    other = CollectConfig(**{**TINY.__dict__, "seed": 4})
    with pytest.raises(DatasetError, match="seed"):
        collect(other, parts, episodes=4, expert_factory=ButtonPresser, progress=False)


def test_replay_reproduces_states(tmp_path):
    path = tmp_path / "d.h5"
    collect(TINY, path, episodes=2, expert_factory=ButtonPresser, progress=False)
    with open_dataset(path) as ds:
        for i in range(ds.n_episodes):
            report = replay_episode(ds, i)
            assert report.from_start_state and report.steps == len(ds.episodes[i])
            assert report.max_error == 0.0
        from nvs_envs.envs.desk_env import DeskEnv

        ep = ds.episodes[1]
        env = DeskEnv(scene=ep.scene, obs_mode="rgb", language=False)  # the images belong to the states
        obs, _ = env.reset(options={"sim_state": unpack_state(ds.start_state(1))})
        for t in range(3):
            np.testing.assert_array_equal(obs["rgb_static"], ds.read("rgb_static", ep.start + t, ep.start + t + 1)[0])
            np.testing.assert_array_equal(obs["rgb_gripper"], ds.read("rgb_gripper", ep.start + t, ep.start + t + 1)[0])
            obs, *_ = env.step(ds.read("rel_actions", ep.start + t, ep.start + t + 1)[0])
        env.close()
    with h5py.File(path, "r+") as f:  # a corrupted action is caught: the replay then drifts from the recording
        f["rel_actions"][3, 0] = 1.0 if f["rel_actions"][3, 0] < 0 else -1.0
    with open_dataset(path) as ds:
        assert replay_episode(ds, 0).max_error > 1e-4


def test_pack_state_round_trip():
    from nvs_envs.envs.desk_env import DeskEnv

    env = DeskEnv(obs_mode="state", language=False)
    env.reset(seed=5)
    state = env.get_state()
    back = unpack_state(pack_state(state))
    for field in ("physics", "target_pos", "target_euler", "q_des"):
        np.testing.assert_array_equal(getattr(back, field), getattr(state, field))
    assert (back.gripper_action, back.led, back.bulb, back.button_pressed) == \
        (state.gripper_action, state.led, state.bulb, state.button_pressed)


# ---------------------------------------------------------------- CALVIN layout
def test_export_import_round_trip(tmp_path):
    src, out, back = tmp_path / "d.h5", tmp_path / "calvin", tmp_path / "back.h5"
    write_synthetic(src, lens=(5, 7, 4), scenes=("D", "A", "D"), depth=True)
    export_calvin(src, out, max_window=None, progress=False)
    ids = np.load(out / "ep_start_end_ids.npy")
    np.testing.assert_array_equal(ids, [[0, 6], [7, 11], [12, 15]])  # grouped by scene: A, then D, D
    np.testing.assert_array_equal(np.load(out / "ep_lens.npy"), [7, 5, 4])
    assert np.load(out / "scene_info.npy", allow_pickle=True).item() == {"calvin_scene_A": [0, 6],
                                                                        "calvin_scene_D": [7, 15]}
    frame = np.load(out / "episode_0000008.npz")
    assert set(frame.files) == set(frame_keys(True, False)) and frame["rgb_static"].shape == (200, 200, 3)
    lang = np.load(out / "lang_annotations" / "auto_lang_ann.npy", allow_pickle=True).item()
    assert set(lang["language"]) == {"ann", "task"} and lang["info"]["indx"][:2] == [(0, 1), (1, 5)]  # no encoder
    yaml = pytest.importorskip("yaml")  # a reader CALVIN code would use
    stats = yaml.safe_load((out / "statistics.yaml").read_text())
    with open_dataset(src) as a:
        np.testing.assert_allclose(stats["robot_obs"]["mean"], a.read("robot_obs", 0, a.n_frames).mean(0), rtol=1e-6)
        np.testing.assert_allclose(stats["act_max_bound"], a.read("actions", 0, a.n_frames).max(0), rtol=1e-6)
    import_calvin(out, back, progress=False)
    with open_dataset(src) as a, open_dataset(back) as b:
        order = [1, 0, 2]
        assert [(e.scene, e.seed, len(e)) for e in b.episodes] == [(a.episodes[i].scene, a.episodes[i].seed,
                                                                    len(a.episodes[i])) for i in order]
        for new, old in enumerate(order):
            ea, eb = a.episodes[old], b.episodes[new]
            for k in a.keys:
                np.testing.assert_array_equal(b.read(k, eb.start, eb.stop), a.read(k, ea.start, ea.stop))
            np.testing.assert_array_equal(b.start_state(new), a.start_state(old))
            def local(ds, i, e):
                return sorted((x.start - e.start, x.stop - e.start, x.task, x.phrasing)
                              for x in ds.annotations if x.episode == i)

            assert local(b, new, eb) == local(a, old, ea)


def test_export_clips_windows_to_calvin_length(tmp_path):
    src = tmp_path / "d.h5"
    write_synthetic(src, lens=(10,), scenes=("D",))
    export_calvin(src, tmp_path / "c", max_window=3, progress=False)
    lang = np.load(tmp_path / "c" / "lang_annotations" / "auto_lang_ann.npy", allow_pickle=True).item()
    assert lang["info"]["indx"] == [(0, 1), (6, 8)]  # [0, 2) stays, [1, 9) keeps its last 3 frames
    with pytest.raises(ValueError, match="not empty"):
        export_calvin(src, tmp_path / "c", progress=False)


def _hash_encoder(texts):
    """A stand-in sentence encoder: a fixed 8-d vector per text, from its characters."""
    return np.array([[(sum(map(ord, t)) * (k + 1)) % 97 / 97 for k in range(8)] for t in texts], np.float32)


def test_export_writes_language_embeddings_as_calvins_loader_reads_them(tmp_path):
    from nvs_envs.tasks import TASK_NAMES
    from nvs_envs.tasks.language import eval_phrasing

    src, out, back = tmp_path / "d.h5", tmp_path / "calvin", tmp_path / "back.h5"
    write_synthetic(src, lens=(5, 7), scenes=("D", "D"))
    export_calvin(src, out, progress=False, encoder=_hash_encoder)
    lang = np.load(out / "lang_annotations" / "auto_lang_ann.npy", allow_pickle=True).item()
    # what calvin_agent/datasets/disk_dataset.py reads: info.indx, and language.emb[i][0] per window
    indx, emb, ann = lang["info"]["indx"], lang["language"]["emb"], lang["language"]["ann"]
    assert isinstance(emb, np.ndarray) and emb.dtype == np.float32 and emb.shape == (len(indx), 1, 8)
    assert len(ann) == len(lang["language"]["task"]) == len(indx) == 4
    for i, text in enumerate(ann):
        np.testing.assert_array_equal(emb[i][0], _hash_encoder([text])[0])
    # what CALVIN's rollouts read (load_lang_embeddings): {task: {"emb", "ann"}}, ann[0] the phrasing
    embeddings = np.load(out / "lang_annotations" / "embeddings.npy", allow_pickle=True).item()
    assert set(embeddings) == set(TASK_NAMES)
    for task, entry in embeddings.items():
        assert entry["ann"] == [eval_phrasing(task)] and entry["emb"].shape == (1, 1, 8)
        np.testing.assert_array_equal(entry["emb"][0, 0], _hash_encoder(entry["ann"])[0])
    yaml = pytest.importorskip("yaml")
    validation = yaml.safe_load((out / "lang_annotations" / "new_playtable_validation.yaml").read_text())
    assert validation == {t: [eval_phrasing(t)] for t in TASK_NAMES}
    import_calvin(out, back, progress=False)  # the embeddings do not stop an import, the texts come back
    with open_dataset(src) as a, open_dataset(back) as b:
        assert sorted(x.phrasing for x in b.annotations) == sorted(x.phrasing for x in a.annotations)


def test_export_cli_embeds_with_the_installed_encoder_or_says_why_not(tmp_path, capsys, monkeypatch):
    from nvs_envs.data import calvin

    src = tmp_path / "d.h5"
    write_synthetic(src, lens=(5,), scenes=("D",))
    monkeypatch.setattr(calvin, "find_text_encoder", lambda: None)
    cli_main(["export", str(src), str(tmp_path / "plain")])
    err = capsys.readouterr().err
    said = [line for line in err.splitlines() if "language.emb" in line]
    assert len(said) == 1 and "nvs-desk[agents]" in said[0]  # one clear line
    lang = np.load(tmp_path / "plain" / "lang_annotations" / "auto_lang_ann.npy", allow_pickle=True).item()
    assert "emb" not in lang["language"]
    monkeypatch.setattr(calvin, "find_text_encoder", lambda: ("hash", _hash_encoder))
    cli_main(["export", str(src), str(tmp_path / "embedded")])
    assert "language embeddings: hash" in capsys.readouterr().out
    assert (tmp_path / "embedded" / "lang_annotations" / "embeddings.npy").exists()


def test_the_agents_package_offers_its_minilm_encoder_to_the_export():
    pytest.importorskip("sentence_transformers")
    from nvs_envs.data.calvin import find_text_encoder

    name, encoder = find_text_encoder()
    emb = encoder(["open the drawer", "push the button"])
    assert name == "minilm" and emb.shape == (2, 384) and emb.dtype == np.float32


# ---------------------------------------------------------------- CLI
def test_cli_collects_resumes_and_reports_errors(tmp_path, capsys):
    out = tmp_path / "cli.h5"
    args = ["--scenes", "D", "--tasks", "turn_on_led,turn_off_led", "--tasks-per-episode", "1", "--out", str(out),
            "--seed", "1", "--no-progress"]
    cli_main([*args, "--episodes", "1"])
    cli_main([*args, "--episodes", "2"])
    with open_dataset(out) as ds:
        assert ds.n_episodes == 2 and ds.config["expert_factory"] == "nvs_envs.experts:make_expert"
        assert ds.annotations and all(a.task in ("turn_on_led", "turn_off_led") for a in ds.annotations)
    with pytest.raises(SystemExit, match="seed: file 1 vs now 2"):
        cli_main([*args[:-3], "--seed", "2", "--episodes", "3"])
    bad = tmp_path / "bad.h5"
    bad.write_bytes(b"\0" * 1000)
    with pytest.raises(SystemExit, match="bad.h5"):
        cli_main(["--out", str(bad), "--episodes", "1"])
    with pytest.raises(SystemExit, match="unknown scene"):
        cli_main(["--out", str(tmp_path / "x.h5"), "--episodes", "1", "--scenes", "E"])
    with pytest.raises(SystemExit, match="unknown novel_backend 'genwarp'"):
        cli_main(["--out", str(tmp_path / "x.h5"), "--episodes", "1", "--novel-view", "--novel-backend", "genwarp"])
    with pytest.raises(SystemExit, match="novel_backend 'fused' needs the novel views"):
        cli_main(["--out", str(tmp_path / "x.h5"), "--episodes", "1", "--novel-backend", "fused"])
    cli_main(["replay", str(out)])
    assert "max |error| over the episodes: 0" in capsys.readouterr().out


def test_info_counts_each_tasks_demos_at_an_episode_start_and_after_other_play(tmp_path, capsys):
    write_synthetic(tmp_path / "d.h5")  # per episode: turn_on_led from its first frame, open_drawer from its second
    cli_main(["info", str(tmp_path / "d.h5")])
    rows = {line.split()[0]: line.split()[1:] for line in capsys.readouterr().out.splitlines()[3:]}
    assert rows == {"open_drawer": ["2", "0", "2"], "turn_on_led": ["2", "2", "0"], "all": ["4", "2", "2"]}


@pytest.mark.slow
def test_expert_play_replays_exactly_in_every_scene(tmp_path):
    """Real experts, whole play episodes (grasps, stacks, drawers): replay matches bit for bit."""
    path = tmp_path / "play.h5"
    config = CollectConfig(scenes=("A", "B", "C", "D"), seed=7, tasks_per_episode=4)
    summary = collect(config, path, episodes=4, workers=2, progress=False)
    assert summary.success_rate > 0.5  # expert quality is tested elsewhere; here it only must do real work
    with open_dataset(path) as ds:
        for i in range(ds.n_episodes):
            assert replay_episode(ds, i).max_error == 0.0


@pytest.mark.slow
def test_killed_parallel_cli_run_resumes_identically(tmp_path):
    """SIGKILL nvs-collect (2 workers) mid-run twice; rerunning gives the uninterrupted file."""
    args = ["--scenes", "A,D", "--episodes", "6", "--workers", "2", "--seed", "2", "--tasks-per-episode", "2",
            "--no-progress", "--tasks", "turn_on_led,turn_off_led,open_drawer,close_drawer"]
    cli_main([*args, "--out", str(tmp_path / "whole.h5")])
    cmd = [sys.executable, "-m", "nvs_envs.data.cli", *args, "--out", str(tmp_path / "killed.h5")]
    for delay in (6.0, 9.0):
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(delay)
        proc.kill()
        proc.wait()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    with open_dataset(tmp_path / "whole.h5") as a, open_dataset(tmp_path / "killed.h5") as b:
        assert a.episodes == b.episodes and a.annotations == b.annotations
        for k in a.keys:
            np.testing.assert_array_equal(a.read(k, 0, a.n_frames), b.read(k, 0, b.n_frames))
