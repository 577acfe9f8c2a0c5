"""The interactive viewer (render_mode="human", under Xvfb), its headless error, and keyboard teleop."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from nvs_envs.data import open_dataset, teleop
from nvs_envs.data.replay import replay_episode
from nvs_envs.errors import ViewerUnavailableError
from teleop_person import ButtonPresser
from xtest_keys import press_keys, xtest_available

TESTS = Path(__file__).parent
ROOT = TESTS.parent
W, S, A, Q, E = (ord(c) for c in "WSAQE")


@pytest.fixture(scope="module")
def xvfb():
    """The environment of a subprocess that draws on a fresh Xvfb display (killed afterwards)."""
    exe = shutil.which("Xvfb")
    if exe is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb): the viewer needs a display")
    n = next(n for n in range(90, 400) if not Path(f"/tmp/.X11-unix/X{n}").exists()
             and not Path(f"/tmp/.X{n}-lock").exists())
    proc = subprocess.Popen([exe, f":{n}", "-screen", "0", "1280x1024x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 10
        while not Path(f"/tmp/.X11-unix/X{n}").exists():
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"Xvfb :{n} did not start")
            time.sleep(0.05)
        env = {**os.environ, "DISPLAY": f":{n}", "MUJOCO_GL": "glfw",
               "PYTHONPATH": os.pathsep.join([str(ROOT), str(TESTS)])}
        env.pop("WAYLAND_DISPLAY", None)
        yield env
    finally:
        proc.terminate()
        proc.wait(10)


def _run(script: str, env: dict[str, str]) -> str:
    done = subprocess.run([sys.executable, "-c", textwrap.dedent(script)], env=env, capture_output=True,
                          text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


def test_human_render_mode_opens_the_viewer_steps_50_times_and_closes(xvfb):
    out = _run("""
        import numpy as np, gymnasium as gym, nvs_envs
        env = gym.make("nvs_envs/Desk-v0", obs_mode="rgb", render_mode="human")
        obs, _ = env.reset(seed=0)
        viewer = env.unwrapped.viewer
        for _ in range(50):
            obs, *_ = env.step(np.array([0.3, 0, 0, 0, 0, 0, 1.0]))
            assert viewer.is_running()
        assert env.render() is None and obs["rgb_static"].std() > 0  # the cameras still render beside the window
        env.close()
        assert env.unwrapped.viewer is None and not viewer.is_running()
        print("closed")
    """, xvfb)
    assert out.strip().endswith("closed")


def test_demo_runs_an_expert_chain_in_the_viewer(xvfb):
    done = subprocess.run([sys.executable, "-m", "nvs_envs.demo", "--viewer", "--tasks", "1", "--seed", "0"],
                          env=xvfb, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.strip().splitlines()[-1] == "1 of 1 tasks succeeded", done.stdout



def test_human_render_mode_without_a_display_fails_fast_and_names_the_fix(monkeypatch):
    from nvs_envs.envs.desk_env import DeskEnv

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    t0 = time.monotonic()
    with pytest.raises(ViewerUnavailableError, match="xvfb-run"):
        DeskEnv(obs_mode="state", render_mode="human")
    assert time.monotonic() - t0 < 2.0


def test_a_display_that_is_not_there_fails_fast():
    env = {**os.environ, "DISPLAY": ":4999", "PYTHONPATH": str(ROOT)}
    t0 = time.monotonic()
    done = subprocess.run([sys.executable, "-m", "nvs_envs.demo", "--viewer"], env=env, capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 1 and "GLFW could not connect to the display ':4999'" in done.stderr, done.stderr
    assert time.monotonic() - t0 < 30  # the import of the package included; no hang


def test_motion_keys_latch_reverse_and_stop():
    cmd = teleop.apply_key(teleop.TeleopCommand(), W)
    assert cmd.motion == (1.0, 0, 0, 0, 0, 0)
    assert teleop.apply_key(cmd, W).motion == (0,) * 6  # the same key again stops
    assert teleop.apply_key(cmd, S).motion == (-1.0, 0, 0, 0, 0, 0)  # the opposite key reverses
    cmd = teleop.apply_key(teleop.apply_key(cmd, A), E)
    assert cmd.motion == (1.0, 1.0, 0, 0, 0, -1.0)
    assert teleop.apply_key(cmd, teleop.STOP_KEY).motion == (0,) * 6
    assert teleop.apply_key(cmd, ord("Z")) == cmd  # unmapped
    np.testing.assert_allclose(cmd.action(speed=0.5, turn_speed=0.25), [0.5, 0.5, 0, 0, 0, -0.25, 1.0])


def test_gripper_and_done_keys():
    cmd = teleop.TeleopCommand()
    closed = teleop.apply_key(cmd, teleop.GRIPPER_KEY)
    assert closed.gripper == -1.0 and teleop.apply_key(closed, teleop.GRIPPER_KEY).gripper == 1.0
    assert not cmd.done and teleop.apply_key(cmd, teleop.DONE_KEY).done


def test_scripted_teleop_session_writes_an_episode_that_replays(tmp_path):
    config = teleop.TeleopConfig(images=False, max_steps=200)
    env = teleop.make_env(config)
    out = tmp_path / "teleop.h5"
    (data,) = teleop.record(config, "turn_on_led", out, ButtonPresser(env), env=env)
    assert data.attempts == [("turn_on_led", True)]
    # a second session resumes the file: the next episode index, its own start; done ends it unlabelled
    (short,) = teleop.record(config, "turn_on_led", out, lambda t: [W] if t == 0 else [teleop.DONE_KEY] * (t == 5),
                             env=env)
    assert short.index == 1 and short.n_steps == 5 and not short.annotations and short.seed != data.seed
    ds = open_dataset(out)
    assert ds.config["source"] == "teleop" and len(ds.episodes) == 2
    (label,) = ds.annotations
    assert (label.task, label.start, label.stop) == ("turn_on_led", 0, data.n_steps)
    for episode in range(2):
        report = replay_episode(ds, episode)
        assert report.from_start_state and report.max_error == 0.0, report
    rel = ds.window(ds.episodes[1].start, ds.episodes[1].stop, ("rel_actions",))["rel_actions"]
    np.testing.assert_allclose(rel[:, 0], config.speed)  # W latched +x from the first step


def test_teleop_session_in_the_viewer_records_images_and_replays(xvfb, tmp_path):
    out = tmp_path / "teleop.h5"
    _run(f"""
        from nvs_envs.data import teleop
        from teleop_person import ButtonPresser
        config = teleop.TeleopConfig(max_steps=200)
        env = teleop.make_env(config)
        teleop.record(config, "turn_on_led", {str(out)!r}, ButtonPresser(env), env=env,
                      viewer_factory=teleop.open_viewer)
    """, xvfb)
    ds = open_dataset(out)
    assert len(ds.episodes) == 1 and [a.task for a in ds.annotations] == ["turn_on_led"]
    ep = ds.episodes[0]
    assert ds.window(ep.start, ep.stop, ("rgb_static",))["rgb_static"].std() > 0
    assert replay_episode(ds, 0).max_error == 0.0


def test_keys_pressed_in_the_teleop_window_drive_the_recording(xvfb, tmp_path):
    if not (xtest_available() and shutil.which("xwininfo")):
        pytest.skip("needs libXtst and xwininfo (x11-utils) to press keys in the window")
    out = tmp_path / "teleop.h5"
    cli = subprocess.Popen([sys.executable, "-m", "nvs_envs.data.teleop", "--task", "turn_on_led", "--out", str(out),
                            "--no-images", "--max-steps", "900"], env=xvfb, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while "MuJoCo" not in subprocess.run(["xwininfo", "-root", "-tree"], env=xvfb, capture_output=True,
                                             text=True).stdout:
            assert cli.poll() is None and time.monotonic() < deadline, "the teleop window did not open"
            time.sleep(0.2)
        time.sleep(1.0)  # the first frames drawn
        press_keys(xvfb["DISPLAY"], [("space", 0.3), ("w", 0.5), ("Return", 0.0)])
        log, _ = cli.communicate(timeout=60)
    finally:
        cli.kill()
    assert cli.returncode == 0, log
    ds = open_dataset(out)
    ep = ds.episodes[0]
    rel = ds.window(ep.start, ep.stop, ("rel_actions",))["rel_actions"]
    assert len(rel) < 900  # Enter ended it
    assert rel[-1, 0] == teleop.TeleopConfig.speed and rel[-1, 6] == -1.0  # moving +x, gripper closed
    assert replay_episode(ds, 0).max_error == 0.0


def test_a_session_ended_before_its_first_step_records_nothing(tmp_path):
    config = teleop.TeleopConfig(images=False)
    assert teleop.record(config, "open_drawer", tmp_path / "t.h5", lambda t: [teleop.DONE_KEY]) == []
    assert len(open_dataset(tmp_path / "t.h5").episodes) == 0


def test_teleop_without_a_display_exits_with_the_fix_and_writes_no_file(monkeypatch, tmp_path):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(SystemExit, match="nvs-teleop: .*xvfb-run"):
        teleop.main(["--task", "open_drawer", "--out", str(tmp_path / "t.h5"), "--no-images"])
    assert not (tmp_path / "t.h5").exists()
