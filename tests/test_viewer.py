"""The interactive viewer (render_mode="human", under Xvfb) and its headless error."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from nvs_envs.errors import ViewerUnavailableError

TESTS = Path(__file__).parent
ROOT = TESTS.parent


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
