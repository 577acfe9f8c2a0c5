"""Keyboard teleoperation in the viewer, recorded as play data: people add their own demos.

    xvfb-run -a nvs-teleop --task open_drawer --out data/teleop.h5     (or on a desktop, without xvfb-run)

Each session is one episode of the chosen task, from a start where it is feasible, recorded with
the collector's conventions (frame t is the observation before step t, ``rel_actions``,
``actions``, the packed start state) and appended to ``--out`` (an existing file is resumed).
The session ends when the task's oracle reports success, on the done key, when the window is
closed, or after ``max_steps``; a successful episode is labelled with the task over all its
frames, any other stays unlabelled play. The viewer reports key presses only, so motion keys
latch: a press starts moving along that axis, the same key again (or the stop key) stops it,
the opposite key reverses it. Mouse-drag forces in the window are dropped, so that a recording
replays exactly.
"""

from __future__ import annotations

import argparse
import dataclasses
import queue
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from nvs_envs import EP_LEN
from nvs_envs.data.collector import EpisodeData, _Recorder, _sendable, episode_seeds
from nvs_envs.data.replay import pack_state
from nvs_envs.data.store import Annotation, frame_keys
from nvs_envs.data.writer import DatasetWriter
from nvs_envs.errors import NvsEnvsError, ViewerUnavailableError
from nvs_envs.provenance import package_version
from nvs_envs.tasks import TASK_NAMES, sample_phrasing

if TYPE_CHECKING:
    from nvs_envs.envs.desk_env import DeskEnv

KEY_ENTER = 257  # GLFW_KEY_ENTER
# GLFW key code -> (action component, direction); letters are their upper-case ASCII codes
MOTION_KEYS: dict[int, tuple[int, float]] = {
    ord("W"): (0, 1.0), ord("S"): (0, -1.0),  # x
    ord("A"): (1, 1.0), ord("D"): (1, -1.0),  # y
    ord("R"): (2, 1.0), ord("F"): (2, -1.0),  # z
    ord("Q"): (5, 1.0), ord("E"): (5, -1.0),  # yaw
}
GRIPPER_KEY = ord(" ")  # toggle open / closed
STOP_KEY = ord("X")  # stop every motion
DONE_KEY = KEY_ENTER  # end the episode


@dataclass(frozen=True)
class TeleopCommand:
    """What the keys have set so far: a direction per arm component, the gripper, done."""

    motion: tuple[float, ...] = (0.0,) * 6  # -1, 0 or +1 per [x, y, z, roll, pitch, yaw]
    gripper: float = 1.0  # +1 open, -1 closed
    done: bool = False

    def action(self, speed: float, turn_speed: float) -> np.ndarray:
        """The 7-D relative action of this command at the given speeds (fractions of the full action)."""
        scale = np.array([speed] * 3 + [turn_speed] * 3)
        return np.array([*(np.array(self.motion) * scale), self.gripper], dtype=np.float32)


def apply_key(cmd: TeleopCommand, key: int) -> TeleopCommand:
    """The command after pressing ``key`` (unmapped keys change nothing)."""
    if key in MOTION_KEYS:
        axis, sign = MOTION_KEYS[key]
        motion = list(cmd.motion)
        motion[axis] = 0.0 if motion[axis] == sign else sign
        return dataclasses.replace(cmd, motion=tuple(motion))
    if key == GRIPPER_KEY:
        return dataclasses.replace(cmd, gripper=-cmd.gripper)
    if key == STOP_KEY:
        return dataclasses.replace(cmd, motion=(0.0,) * 6)
    if key == DONE_KEY:
        return dataclasses.replace(cmd, done=True)
    return cmd


@dataclass(frozen=True)
class TeleopConfig:
    """How a teleop file is recorded; stored in the file (with ``source: teleop``) and checked on resume."""

    scene: str = "D"
    seed: int = 0  # episode i resets from episode_seeds(seed, i), as the collector's episodes do
    images: bool = True  # record the camera images (False: state only)
    speed: float = 0.5  # relative translation action of a latched key (1 = 2 cm a step)
    turn_speed: float = 0.5  # relative yaw action of a latched key
    max_steps: int = 5 * EP_LEN  # steps a session may take

    def __post_init__(self) -> None:
        from nvs_envs.scene.variants import SCENES

        object.__setattr__(self, "scene", str(self.scene).upper())
        if self.scene not in SCENES:
            raise ValueError(f"unknown scene {self.scene!r}; valid scenes: {', '.join(SCENES)}")
        for name in ("speed", "turn_speed"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {getattr(self, name)}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")

    def file_config(self) -> dict[str, Any]:
        """The dataset file's config: where the data came from, and the mujoco that made it."""
        return {"source": "teleop", **dataclasses.asdict(self), "mujoco": package_version("mujoco")}


class SessionAborted(NvsEnvsError, RuntimeError):
    """A teleop session's recording cannot be kept (the viewer changed the simulation)."""


KeySource = Callable[[int], Iterable[int]]  # step index -> GLFW key codes pressed before that step


class ViewerKeys:
    """Key presses from the viewer window (its key callback runs on the viewer's thread)."""

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[int] = queue.SimpleQueue()

    def press(self, key: int) -> None:
        self._queue.put(key)

    def __call__(self, step: int) -> list[int]:
        keys = []
        while not self._queue.empty():
            keys.append(self._queue.get_nowait())
        return keys


def make_env(config: TeleopConfig) -> DeskEnv:
    """The DeskEnv a teleop session runs in (no viewer of its own: the session opens one)."""
    from nvs_envs.envs.desk_env import DeskEnv

    return DeskEnv(scene=config.scene, obs_mode="rgb" if config.images else "state", language=False)


def run_session(env: Any, task: str, keys: KeySource, config: TeleopConfig, index: int,
                viewer: Any = None) -> EpisodeData | None:
    """Record one teleoperated episode of ``task`` (episode ``index`` of the file); None where
    the session ended before its first step.

    ``keys`` gives the keys pressed before each step; ``viewer`` (a :class:`nvs_envs.viewer.Viewer`
    on the env's simulation, or None) shows each step and ends the session when it is closed.
    """
    if task not in TASK_NAMES:
        raise ValueError(f"unknown task {task!r}; valid: {', '.join(TASK_NAMES)}")
    env_seed, rng = episode_seeds(config.seed, index)
    obs, info = env.reset(seed=env_seed, options={"task": task})
    sim = env.unwrapped.sim
    start_state = pack_state(env.unwrapped.get_state())
    rec = _Recorder(frame_keys(False, False, images=config.images))
    rec.observe(obs, info)
    cmd, success, steps = TeleopCommand(), False, 0
    if viewer is not None:
        viewer.sync()
    while steps < config.max_steps and not success:
        for key in keys(steps):
            cmd = apply_key(cmd, key)
        if cmd.done or (viewer is not None and not viewer.is_running()):
            break
        action = _sendable(cmd.action(config.speed, config.turn_speed))
        obs, _, _, _, info = env.step(action)
        rec.step(action, action, sim.snapshot().robot_obs)
        rec.observe(obs, info)
        steps += 1
        success = bool(info["is_success"])
        if viewer is not None:
            sim_time = sim.data.time
            viewer.sync()
            if sim.data.time < sim_time:
                raise SessionAborted("the viewer reset the simulation (its Backspace key): this episode is "
                                     "lost, the ones before it are in the file")
    if not steps:
        return None
    annotations = [Annotation(0, steps, task, sample_phrasing(task, rng, split="train"))] if success else []
    return EpisodeData(index, config.scene, env_seed, rec.frames(), annotations, start_state, [(task, success)])


def record(config: TeleopConfig, task: str, out: str | Path, keys: KeySource, *, episodes: int = 1,
           viewer_factory: Callable[[Any, ViewerKeys | None], Any] | None = None, env: Any = None
           ) -> list[EpisodeData]:
    """Run ``episodes`` sessions of ``task`` and append each to ``out``; returns what was written.

    ``viewer_factory(env, keys)`` opens the window (None: no window, e.g. scripted keys in tests);
    ``env`` is :func:`make_env`'s (made, and closed at the end, if not given).
    """
    own = env is None
    if own:
        env = make_env(config)
    written: list[EpisodeData] = []
    viewer = None
    try:
        if viewer_factory is not None:  # before the file, so that a headless machine leaves none
            viewer = viewer_factory(env, keys if isinstance(keys, ViewerKeys) else None)
        with DatasetWriter(out, config.file_config(), images=config.images) as writer:
            for _ in range(episodes):
                data = run_session(env, task, keys, config, writer.n_episodes, viewer)
                if data is None:
                    print("the session ended before its first step: nothing recorded")
                else:
                    writer.append_episode(data.frames, data.annotations, data.scene, data.seed, data.start_state)
                    written.append(data)
                    print(f"episode {data.index}: {data.n_steps} steps, {task} "
                          f"{'succeeded (labelled)' if data.annotations else 'not achieved (unlabelled play)'}")
                if viewer is not None and not viewer.is_running():
                    break  # the window was closed: the person is done
    finally:
        if viewer is not None:
            viewer.close()
        if own:
            env.close()
    return written


def open_viewer(env: Any, keys: ViewerKeys | None) -> Any:
    """The teleop window: paced to the env's real time, keys to ``keys``, mouse forces dropped."""
    from nvs_envs.viewer import Viewer

    return Viewer(env.unwrapped.sim.model, env.unwrapped.sim.data, fps=env.metadata["render_fps"],
                  key_callback=None if keys is None else keys.press, perturb=False)


KEY_HELP = ("W/S: +x/-x   A/D: +y/-y   R/F: up/down   Q/E: yaw   (a motion key latches; press it again to stop)\n"
            "X: stop all motion   Space: open/close the gripper   Enter: end the episode   closing the window: quit")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog=KEY_HELP)
    parser.add_argument("--task", required=True, choices=TASK_NAMES, metavar="TASK", help="the task you will show")
    parser.add_argument("--out", type=Path, required=True, help="dataset file (appended to if it exists)")
    parser.add_argument("--episodes", type=int, default=1, help="sessions to record")
    parser.add_argument("--scene", default=TeleopConfig.scene)
    parser.add_argument("--seed", type=int, default=TeleopConfig.seed)
    parser.add_argument("--no-images", action="store_true", help="record the state only")
    parser.add_argument("--speed", type=float, default=TeleopConfig.speed)
    parser.add_argument("--turn-speed", type=float, default=TeleopConfig.turn_speed)
    parser.add_argument("--max-steps", type=int, default=TeleopConfig.max_steps)
    args = parser.parse_args(argv)
    config = TeleopConfig(scene=args.scene, seed=args.seed, images=not args.no_images, speed=args.speed,
                          turn_speed=args.turn_speed, max_steps=args.max_steps)
    print(KEY_HELP)
    try:
        record(config, args.task, args.out, ViewerKeys(), episodes=args.episodes, viewer_factory=open_viewer)
    except (ViewerUnavailableError, SessionAborted) as exc:
        raise SystemExit(f"nvs-teleop: {exc}") from None


if __name__ == "__main__":
    main()
