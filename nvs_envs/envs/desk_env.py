"""Gymnasium environments of the desk: language-conditioned multi-task and single-task.

``DeskEnv(task=None)`` is ``nvs_envs/Desk-v0``: each episode samples a start state, then a
task feasible from it (symbolic model), and puts an instruction for it in the observation.
``DeskEnv(task=name)`` is the single-task env behind the per-task ids: start states are
sampled until the task is feasible, the reward is sparse (1 on success) or shaped, and the
episode terminates on success.

Actions are 7-D: relative ``[dx, dy, dz, droll, dpitch, dyaw, gripper]`` in [-1, 1]
(out-of-range values are clipped) or absolute ``[x, y, z, roll, pitch, yaw, gripper]``.

``render_mode="human"`` shows the desk in MuJoCo's interactive viewer (:mod:`nvs_envs.viewer`):
the window opens on reset, each step shows its state at ``render_fps`` real time, ``close``
closes it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from nvs_envs.cameras import GRIPPER, STATIC, CameraSpec, Renderer, camera_pose, intrinsics
from nvs_envs.envs.reset import SURFACES, articulations, place_blocks
from nvs_envs.errors import InvalidActionError, InvalidStateError
from nvs_envs.scene.variants import BLOCKS, SCENES
from nvs_envs.sim import DeskSim, SimState
from nvs_envs.state import ROBOT_OBS_DIM, SCENE_OBS_DIM, DeskSnapshot, block_slice
from nvs_envs.tasks import (
    SymbolicState, feasible_tasks, get_task, sample_phrasing, symbolic_state,
)
from nvs_envs.envs.shaping import shaped_reward
from nvs_envs.viewer import Viewer, check_display

OBS_MODES = ("rgb", "rgbd", "state")
ACTION_MODES = ("relative", "absolute")
REWARDS = ("sparse", "shaped")
RESET_OPTIONS = ("robot_obs", "scene_obs", "task", "sim_state")
MAX_INSTRUCTION = 128
START_TRIES = 50  # sampled start layouts tried before reset gives up


@dataclass(frozen=True)
class CameraInfo:
    """Intrinsics and current pose (camera-to-world, OpenCV axes) of one camera."""

    name: str
    width: int
    height: int
    fovy: float
    K: np.ndarray
    cam_to_world: np.ndarray
    near: float
    far: float


class DeskEnv(gym.Env):
    """The CALVIN desk in MuJoCo as a Gymnasium env (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 30}

    def __init__(self, scene: str = "D", obs_mode: str = "rgb", render_mode: str | None = None,
                 task: str | None = None, action_mode: str = "relative", reward: str = "sparse",
                 phrasing: str = "train", language: bool = True) -> None:
        if str(scene).upper() not in SCENES:
            raise ValueError(f"unknown scene {scene!r}; valid scenes: {', '.join(SCENES)}")
        for value, valid, what in ((obs_mode, OBS_MODES, "obs_mode"), (action_mode, ACTION_MODES, "action_mode"),
                                   (reward, REWARDS, "reward"), (phrasing, ("train", "eval"), "phrasing")):
            if value not in valid:
                raise ValueError(f"unknown {what} {value!r}; valid: {', '.join(valid)}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"unknown render_mode {render_mode!r}; valid: rgb_array, human or None")
        if task is not None:
            get_task(task)  # raises with the list of valid names
        if render_mode == "human":
            check_display()  # a headless machine fails here, before any work
        self.scene = str(scene).upper()
        self.obs_mode = obs_mode
        self.render_mode = render_mode
        self.task = task
        self.action_mode = action_mode
        self.reward_mode = reward
        self.phrasing = phrasing
        self.language = language and task is None
        self.sim = DeskSim(self.scene)
        self._renderer: Renderer | None = None
        self._viewer: Viewer | None = None
        self._cam_ids = {
            "static": self.sim.model.cam(STATIC.name).id,
            "gripper": self.sim.model.cam(GRIPPER.name).id,
        }
        self._cams: dict[str, CameraSpec] = {"static": STATIC, "gripper": GRIPPER}
        self.current_task: str | None = task
        self.instruction = ""
        self._start: DeskSnapshot | None = None

        if action_mode == "relative":
            self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)
        else:
            cfg = self.sim.controller.config
            lo = np.array([*cfg.workspace_lo, -np.pi, -np.pi, -np.pi, -1.0], np.float32)
            hi = np.array([*cfg.workspace_hi, np.pi, np.pi, np.pi, 1.0], np.float32)
            self.action_space = spaces.Box(lo, hi, dtype=np.float32)
        obs: dict[str, spaces.Space] = {}
        if obs_mode in ("rgb", "rgbd"):
            obs["rgb_static"] = spaces.Box(0, 255, (STATIC.height, STATIC.width, 3), np.uint8)
            obs["rgb_gripper"] = spaces.Box(0, 255, (GRIPPER.height, GRIPPER.width, 3), np.uint8)
        if obs_mode == "rgbd":
            obs["depth_static"] = spaces.Box(0.0, STATIC.far, (STATIC.height, STATIC.width), np.float32)
            obs["depth_gripper"] = spaces.Box(0.0, GRIPPER.far, (GRIPPER.height, GRIPPER.width), np.float32)
        obs["robot_obs"] = spaces.Box(-np.inf, np.inf, (ROBOT_OBS_DIM,), np.float32)
        obs["scene_obs"] = spaces.Box(-np.inf, np.inf, (SCENE_OBS_DIM,), np.float32)
        if self.language:
            obs["instruction"] = spaces.Text(MAX_INSTRUCTION, min_length=0, charset=_CHARSET)
        self.observation_space = spaces.Dict(obs)

    # ---------------------------------------------------------------- gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - set(RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}; valid: {', '.join(RESET_OPTIONS)}")
        task = options.get("task", self.task)
        if task is not None:
            get_task(task)
        if self.task is not None and task != self.task:
            raise ValueError(f"this env is bound to task {self.task!r}; got task {task!r}")
        if "sim_state" in options:
            if not isinstance(options["sim_state"], SimState):
                raise InvalidStateError("options['sim_state'] must be a SimState from env.unwrapped.get_state()")
            self.sim.set_state(options["sim_state"])
        elif "robot_obs" in options or "scene_obs" in options:
            robot_obs = options.get("robot_obs", self.sim.initial_robot_obs())
            scene_obs = options.get("scene_obs")
            if scene_obs is None:
                scene_obs = self._sample_start(task)[0]
            self.sim.set_from_obs(robot_obs, scene_obs)
        else:
            # a sampled layout can fail to be what it was drawn as once the blocks settle (a
            # stacked block overhanging onto the door, a base landing on a table block): draw
            # again until the task is feasible from the start the physics made of it
            for _ in range(START_TRIES):
                scene_obs, grasped, settle = self._sample_start(task)
                self._apply_start(scene_obs, grasped, settle)
                if task is None or task in feasible_tasks(symbolic_state(self.sim.snapshot(), self.sim.variant)):
                    break
            else:
                raise RuntimeError(f"{START_TRIES} sampled starts for {task!r} all settled where it is not feasible")
        self._start = self.sim.snapshot()
        if task is None:
            sym = symbolic_state(self._start, self.sim.variant)
            choices = feasible_tasks(sym)
            if not choices:
                raise RuntimeError(f"no task is feasible from the start state {sym}")
            task = choices[int(self.np_random.integers(len(choices)))]
        self.current_task = task
        self.instruction = sample_phrasing(task, self.np_random, split=self.phrasing)
        if self.render_mode == "human":
            self.render()
        return self._observation(self._start), self._info(False)

    def step(self, action):
        self.apply_action(action)
        self.sim.advance()
        if self.render_mode == "human":
            self.render()
        return self.outcome()

    def apply_action(self, action) -> None:
        """Validate and clip ``action`` and set the controls of the next step; the physics stays put.

        ``step`` is this, one control step of ``sim.advance`` and :meth:`outcome`; the
        dm_control environment (:mod:`nvs_envs.dm`) makes the same three calls.
        """
        self.sim.actuate(self._validate_action(action), absolute=self.action_mode == "absolute")

    def outcome(self) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """What ``step`` returns for the state the simulation is in now."""
        now = self.sim.snapshot()
        success = bool(get_task(self.current_task).success(self._start, now))
        if self.reward_mode == "shaped":
            reward = shaped_reward(self.current_task, self._start, now, self.sim.variant) + 10.0 * success
        else:
            reward = float(success)
        terminated = success and self.task is not None
        return self._observation(now), float(reward), terminated, False, self._info(success)

    def render(self):
        """Static view with the wrist view beside it (both 200 px high), for videos; in human
        mode, show the current state in the viewer window (opened on first use) and return None."""
        if self.render_mode is None:
            gym.logger.warn("render() called without render_mode='rgb_array' or 'human'")
            return None
        if self.render_mode == "human":
            if self._viewer is None:
                self._viewer = Viewer(self.sim.model, self.sim.data, fps=self.metadata["render_fps"])
            self._viewer.sync()
            return None
        static, _ = self.render_named("static")
        wrist, _ = self.render_named("gripper")
        import cv2

        wrist = cv2.resize(wrist, (STATIC.height, STATIC.height), interpolation=cv2.INTER_NEAREST)
        return np.concatenate([static, wrist], axis=1)

    @property
    def viewer(self) -> Viewer | None:
        """The viewer window of human mode (None before the first render and after close)."""
        return self._viewer

    def close(self) -> None:
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_renderer"] = None  # GL contexts and windows do not pickle; made again on first render
        state["_viewer"] = None
        return state

    # ---------------------------------------------------------------- cameras
    def camera_info(self, name: str) -> CameraInfo:
        """Intrinsics and current world pose of camera ``static`` or ``gripper``."""
        cam = self._camera(name)
        fovy = float(self.sim.model.cam_fovy[self._cam_ids[name]])
        return CameraInfo(name, cam.width, cam.height, fovy, intrinsics(fovy, cam.width, cam.height),
                          camera_pose(self.sim.data, self._cam_ids[name]), cam.near, cam.far)

    def render_named(self, name: str, depth: bool = False) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB (and depth in metres) of camera ``static`` or ``gripper`` at its own size."""
        cam = self._camera(name)
        return self._get_renderer().render(self.sim.data, self._cam_ids[name], cam.width, cam.height,
                                           depth=depth, far=cam.far)

    def render_pose(self, cam_to_world: np.ndarray, fovy_deg: float, width: int, height: int,
                    depth: bool = False, far: float = GRIPPER.far) -> tuple[np.ndarray, np.ndarray | None]:
        """RGB (and depth) from an extra camera at any pose (OpenCV axes) and size."""
        return self._get_renderer().render_pose(self.sim.data, cam_to_world, fovy_deg, width, height,
                                                depth=depth, far=far)

    def _camera(self, name: str) -> CameraSpec:
        if name not in self._cams:
            raise ValueError(f"unknown camera {name!r}; valid: {', '.join(self._cams)}")
        return self._cams[name]

    def _get_renderer(self) -> Renderer:
        if self._renderer is None:
            self._renderer = Renderer(self.sim.model)
        return self._renderer

    # ---------------------------------------------------------------- state
    def get_state(self) -> SimState:
        """The full simulator state (restore with ``set_state`` or ``reset(options={'sim_state': s})``)."""
        return self.sim.get_state()

    def set_state(self, state: SimState) -> None:
        """Restore a state from :meth:`get_state`."""
        self.sim.set_state(state)

    # ---------------------------------------------------------------- internals
    def _validate_action(self, action) -> np.ndarray:
        arr = np.asarray(action)
        if arr.dtype.kind not in "fiu" or arr.dtype == np.bool_:
            raise InvalidActionError(f"action must be a real numeric array, got dtype {arr.dtype}")
        if arr.shape != (7,):
            raise InvalidActionError(f"action must have shape (7,), got {arr.shape}")
        arr = arr.astype(np.float64)
        if not np.all(np.isfinite(arr)):
            raise InvalidActionError(f"action contains NaN or inf: {arr}")
        return np.clip(arr, self.action_space.low, self.action_space.high)

    def _observation(self, snap: DeskSnapshot) -> dict[str, Any]:
        obs: dict[str, Any] = {}
        if self.obs_mode != "state":
            depth = self.obs_mode == "rgbd"
            obs["rgb_static"], ds = self.render_named("static", depth)
            obs["rgb_gripper"], dg = self.render_named("gripper", depth)
            if depth:
                obs["depth_static"], obs["depth_gripper"] = ds, dg
        obs["robot_obs"] = snap.robot_obs.astype(np.float32)
        obs["scene_obs"] = snap.scene_obs.astype(np.float32)
        if self.language:
            obs["instruction"] = self.instruction
        return obs

    def _info(self, success: bool) -> dict[str, Any]:
        return {"is_success": bool(success), "task": self.current_task, "instruction": self.instruction,
                "scene": self.scene}

    def _sample_start(self, task: str | None) -> tuple[np.ndarray, str | None, bool]:
        """A random start scene_obs with ``task`` feasible, the held block (if any), and
        whether the blocks must settle (a stack) before the start state is read."""
        rng = self.np_random
        for _ in range(2000):
            sym = _random_symbolic(rng)
            if task is None or task in feasible_tasks(sym):
                break
        else:
            raise RuntimeError(f"could not sample a start state where {task!r} is feasible")
        scene_obs = np.zeros(SCENE_OBS_DIM)
        scene_obs[:6] = articulations(self.sim.variant, slider_left=sym.slider == "left",
                                      drawer_open=sym.drawer == "open", bulb=bool(sym.lightbulb), led=bool(sym.led))
        locations = dict(sym.blocks)
        place_blocks(self.sim.variant, rng, locations, scene_obs)
        grasped = next((b for b in BLOCKS if locations[b] == "grasped"), None)
        return scene_obs, grasped, "stacked_top" in locations.values()

    def _apply_start(self, scene_obs: np.ndarray, grasped: str | None, settle: bool) -> None:
        robot_obs = self.sim.initial_robot_obs()
        if grasped is None:
            self.sim.set_from_obs(robot_obs, scene_obs)
            for _ in range(5 if settle else 0):
                self.sim.step(np.array([0, 0, 0, 0, 0, 0, 1.0]))
            return
        # Put the block between the fingers, close them on it and let the grasp settle.
        sl = block_slice(grasped)
        half_y = self.sim.variant.block_half_size(grasped)[1]
        scene_obs[sl] = [*robot_obs[:3], 0.0, 0.0, robot_obs[5]]
        robot_obs = robot_obs.copy()
        robot_obs[6] = 2 * half_y
        robot_obs[14] = -1.0
        self.sim.set_from_obs(robot_obs, scene_obs)
        hold = np.array([0, 0, 0, 0, 0, 0, -1.0])
        for _ in range(5):
            self.sim.step(hold)


def _random_symbolic(rng: np.random.Generator) -> SymbolicState:
    """A random start: discrete doors and lights, blocks on surfaces, sometimes stacked,
    in the open drawer, or held (so that every task can be sampled)."""
    slider = "left" if rng.random() < 0.5 else "right"
    drawer = "open" if rng.random() < 0.5 else "closed"
    locations = {b: SURFACES[int(rng.integers(len(SURFACES)))] for b in BLOCKS}
    for compartment in ("slider_left", "slider_right"):  # at most one block per compartment
        inside = [b for b in BLOCKS if locations[b] == compartment]
        for b in inside[1:]:
            locations[b] = "table"
    order = list(rng.permutation(len(BLOCKS)))
    u = rng.random()
    if u < 0.15:
        locations[BLOCKS[order[0]]] = "grasped"
    elif u < 0.3:
        locations[BLOCKS[order[0]]], locations[BLOCKS[order[1]]] = "stacked_top", "stacked_bottom"
    elif u < 0.45 and drawer == "open":
        locations[BLOCKS[order[0]]] = "drawer"
    grasped = int(any(v == "grasped" for v in locations.values()))
    return SymbolicState(led=int(rng.random() < 0.5), lightbulb=int(rng.random() < 0.5), slider=slider,
                         drawer=drawer, blocks=locations, grasped=grasped)


_CHARSET = "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789 .,;:'!?-"
