"""The desk simulation without Gymnasium: physics, control, lights, contacts and state I/O.

One :class:`DeskSim` owns an ``MjModel``/``MjData`` pair. ``step`` applies one 30 Hz control
step (8 physics substeps at 240 Hz) and then updates the lights: the bulb is on exactly when
the switch is past half its travel (level-triggered); the LED toggles on each rising edge of
the button crossing 0.01 m (edge-triggered).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from nvs_envs.control import ControlConfig, EndEffectorController
from nvs_envs.errors import InvalidStateError
from nvs_envs.rotations import euler_to_quat, mat_to_euler
from nvs_envs.scene.builder import PARTS, build_model
from nvs_envs.scene.robot import RobotSpec
from nvs_envs.scene.variants import BLOCKS, SceneVariant, get_scene
from nvs_envs.state import (
    BUTTON, DRAWER, LED, LIGHTBULB, ROBOT_OBS_DIM, SCENE_OBS_DIM, SLIDER, SWITCH, DeskSnapshot,
    block_slice,
)

CONTROL_HZ = 30
SUBSTEPS = 8
BUTTON_THRESHOLD = 0.01
SWITCH_THRESHOLD = 0.044
CONTACT_TOLERANCE = 1e-3  # contacts with a gap below this count as touching (m)
ARTICULATIONS = ("slider", "drawer", "button", "switch")  # scene_obs[0:4] order


@dataclass
class SimState:
    """Everything needed to continue a simulation exactly: physics plus controller and lights."""

    physics: np.ndarray
    target_pos: np.ndarray
    target_euler: np.ndarray
    q_des: np.ndarray
    gripper_action: float
    led: int
    bulb: int
    button_pressed: bool


class DeskSim:
    """Physics, control and state of one desk scene."""

    def __init__(self, scene: str | SceneVariant = "D", robot: RobotSpec = RobotSpec(),
                 control: ControlConfig = ControlConfig()) -> None:
        self.variant = get_scene(scene)
        self.robot = robot
        self.model = build_model(self.variant)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.controller = EndEffectorController(m, robot, control)
        self.arm_qpos = self.controller.qpos_adr
        self.arm_dof = self.controller.dof_adr
        self.finger_qpos = np.array([m.jnt_qposadr[m.joint(robot.prefix + j).id] for j in robot.finger_joints])
        self.arm_act = np.array([m.actuator(f"{robot.prefix}act_{j}").id for j in robot.arm_joints])
        self.finger_act = np.array([m.actuator(f"{robot.prefix}act_{j}").id for j in robot.finger_joints])
        self.art_qpos = np.array([m.jnt_qposadr[m.joint(n).id] for n in ARTICULATIONS])
        self.art_dof = np.array([m.jnt_dofadr[m.joint(n).id] for n in ARTICULATIONS])
        self.art_range = m.jnt_range[[m.joint(n).id for n in ARTICULATIONS]].copy()
        self.block_qpos = {b: int(m.jnt_qposadr[m.joint(b).id]) for b in BLOCKS}
        self.block_dof = {b: int(m.jnt_dofadr[m.joint(b).id]) for b in BLOCKS}
        self.tcp_site = m.site(robot.prefix + robot.tcp_site).id
        self._geom_part = self._classify_geoms()
        self._part_names = PARTS + ("other",)
        self._led_geom = m.geom("led").id
        self._bulb_geom = m.geom("bulb_glass").id
        self._mat = {n: m.material(n).id for n in ("light_off", "led_on", "bulb_on")}
        self._state_spec = mujoco.mjtState.mjSTATE_INTEGRATION
        # Cached per-step lookups: the block coordinates as one gather, the contact part of
        # every geom by id, the CALVIN joint offsets, and the light materials as plain ints.
        self._block_rows = np.array([np.arange(self.block_qpos[b], self.block_qpos[b] + 7) for b in BLOCKS])
        self._block_vel_rows = np.array([np.arange(self.block_dof[b], self.block_dof[b] + 6) for b in BLOCKS])
        self._contact_keys = (*BLOCKS, "robot")
        self._geom_part_name = [self._part_names[i] for i in self._geom_part.tolist()]
        self._joint_offsets = np.asarray(robot.joint_offsets, dtype=float)
        self._light_mats = (self._mat["light_off"], self._mat["led_on"], self._mat["bulb_on"])
        self._integrate = _integrator(m)
        self._refreshed_time = -1.0
        self._refreshed_qpos = np.full(m.nq, np.nan)
        self.gripper_action = 1.0
        self.led = 0
        self.bulb = 0
        self._button_pressed = False

    # ----------------------------------------------------------------- setup
    def _classify_geoms(self) -> np.ndarray:
        """Part index of every geom (index into PARTS, len(PARTS) for unknown)."""
        m = self.model
        parts = np.full(m.ngeom, len(PARTS), dtype=np.int32)
        for g in range(m.ngeom):
            body = m.body(m.geom_bodyid[g]).name
            name = m.geom(g).name
            if body.startswith(self.robot.prefix):
                parts[g] = PARTS.index("robot")
            elif body in BLOCKS:
                parts[g] = PARTS.index(body)
            else:
                head = name.split("_")[0] if name else ""
                if head in PARTS:
                    parts[g] = PARTS.index(head)
        return parts

    # ----------------------------------------------------------------- stepping
    def step(self, action: np.ndarray, absolute: bool = False) -> None:
        """Apply one control step. ``action`` is 7-D, already validated and clipped."""
        self.actuate(action, absolute)
        self.advance()

    def actuate(self, action: np.ndarray, absolute: bool = False) -> None:
        """Set the arm's joint targets and the gripper force for ``action`` without moving the physics."""
        if absolute:
            self.controller.apply_absolute(action[:3], action[3:6])
        else:
            self.controller.apply_relative(action[:6])
        q = self.controller.solve()
        self.gripper_action = 1.0 if action[6] > 0 else -1.0
        self._sync_actuators(q)

    def advance(self, substeps: int = SUBSTEPS) -> None:
        """Run ``substeps`` physics steps under the current controls, then update the lights.

        The default is one control step; dm_control's Physics steps through here too.
        """
        if substeps < 1:
            raise ValueError(f"substeps must be at least 1, got {substeps}")
        self._physics(substeps)
        self._update_lights()

    def _physics(self, n: int) -> None:
        """``n`` mj_steps, then the position stage (poses, contacts) of the state reached.

        mj_step leaves poses and contacts from before its last integration, so they are
        refreshed for observations, images and contact sets to describe the returned state.
        mj_step would compute that same position stage again first thing next control step:
        when neither qpos nor time has changed since the refresh (nor a reset by mj_checkPos /
        mj_checkVel happened), the first substep runs mj_step's sequence without it, which is
        the same arithmetic on the same numbers.
        """
        m, d = self.model, self.data
        if self._integrate is not None:
            mujoco.mj_checkPos(m, d)
            mujoco.mj_checkVel(m, d)
            if d.time == self._refreshed_time and (d.qpos == self._refreshed_qpos).all():
                mujoco.mj_forwardSkip(m, d, mujoco.mjtStage.mjSTAGE_POS, 0)
            else:
                mujoco.mj_forward(m, d)
            mujoco.mj_checkAcc(m, d)
            self._integrate(m, d)
            n -= 1
        mujoco.mj_step(m, d, nstep=n)
        mujoco.mj_fwdPosition(m, d)
        self._refreshed_time = d.time
        np.copyto(self._refreshed_qpos, d.qpos)

    def _update_lights(self) -> None:
        qpos = self.data.qpos
        before = (self.led, self.bulb)
        self.bulb = int(qpos[self.art_qpos[3]] > SWITCH_THRESHOLD)
        pressed = bool(qpos[self.art_qpos[2]] > BUTTON_THRESHOLD)
        if pressed and not self._button_pressed:
            self.led ^= 1
        self._button_pressed = pressed
        if (self.led, self.bulb) != before:  # the materials already show the unchanged state
            self._apply_light_materials()

    def _apply_light_materials(self) -> None:
        off, led_on, bulb_on = self._light_mats
        matid = self.model.geom_matid
        matid[self._led_geom] = led_on if self.led else off
        matid[self._bulb_geom] = bulb_on if self.bulb else off

    # ----------------------------------------------------------------- observations
    def robot_obs(self) -> np.ndarray:
        """The 15-D robot observation (see :mod:`nvs_envs.state`)."""
        return self._robot_obs(_eulers([self.data.site_xmat[self.tcp_site].tolist()])[0])

    def scene_obs(self) -> np.ndarray:
        """The 24-D scene observation (see :mod:`nvs_envs.state`)."""
        blocks = self.data.qpos[self._block_rows]
        return self._scene_obs(blocks, _eulers(_block_mats(blocks)))

    def _robot_obs(self, tcp_euler: np.ndarray) -> np.ndarray:
        d = self.data
        out = np.empty(ROBOT_OBS_DIM)
        out[0:3] = d.site_xpos[self.tcp_site]
        out[3:6] = tcp_euler
        out[6] = d.qpos[self.finger_qpos].sum()
        out[7:14] = d.qpos[self.arm_qpos] + self._joint_offsets  # CALVIN's joint convention
        out[14] = self.gripper_action
        return out

    def _scene_obs(self, blocks: np.ndarray, block_euler: np.ndarray) -> np.ndarray:
        """scene_obs from the gathered block coordinates (rows of qpos) and their Euler angles."""
        out = np.empty(SCENE_OBS_DIM)
        out[0:4] = self.data.qpos[self.art_qpos]
        out[LIGHTBULB] = self.bulb
        out[LED] = self.led
        poses = out[block_slice(BLOCKS[0]).start:].reshape(len(BLOCKS), 6)
        poses[:, :3] = blocks[:, :3]
        poses[:, 3:] = block_euler
        return out

    def contacts(self) -> dict[str, frozenset[str]]:
        """Parts touching each block and the robot (gap below 1 mm counts as touching)."""
        out: dict[str, set[str]] = {k: set() for k in self._contact_keys}
        if self.data.ncon:
            con = self.data.contact
            part = self._geom_part_name
            for (g1, g2), dist in zip(con.geom.tolist(), con.dist.tolist()):
                a, b = part[g1], part[g2]
                if a != b and dist < CONTACT_TOLERANCE:
                    if a in out:
                        out[a].add(b)
                    if b in out:
                        out[b].add(a)
        return {k: frozenset(v) for k, v in out.items()}

    def snapshot(self) -> DeskSnapshot:
        """State vectors, contacts and block motion of this instant (for task oracles)."""
        d = self.data
        blocks = d.qpos[self._block_rows]
        # free-joint qvel: linear velocity (world) then angular velocity (local frame)
        vel = d.qvel[self._block_vel_rows]
        euler = _eulers([d.site_xmat[self.tcp_site].tolist(), *_block_mats(blocks)])
        quat = {b: blocks[i, 3:7] for i, b in enumerate(BLOCKS)}
        return DeskSnapshot(self._robot_obs(euler[0]), self._scene_obs(blocks, euler[1:]), self.contacts(), quat,
                            {b: vel[i] for i, b in enumerate(BLOCKS)})

    # ----------------------------------------------------------------- state I/O
    def get_state(self) -> SimState:
        """A copy of the full state (physics, controller, lights)."""
        size = mujoco.mj_stateSize(self.model, self._state_spec)
        phys = np.empty(size)
        mujoco.mj_getState(self.model, self.data, phys, self._state_spec)
        c = self.controller
        return SimState(phys, c.target_pos.copy(), c.target_euler.copy(), c.q_des.copy(),
                        self.gripper_action, self.led, self.bulb, self._button_pressed)

    def set_state(self, state: SimState) -> None:
        """Restore a state from :meth:`get_state` exactly."""
        size = mujoco.mj_stateSize(self.model, self._state_spec)
        if np.shape(state.physics) != (size,):
            raise InvalidStateError(f"physics state must have {size} values, got {np.shape(state.physics)}")
        mujoco.mj_setState(self.model, self.data, np.asarray(state.physics, float), self._state_spec)
        c = self.controller
        c.target_pos, c.target_euler, c.q_des = (np.array(state.target_pos, float), np.array(state.target_euler, float),
                                                 np.array(state.q_des, float))
        self.gripper_action = float(state.gripper_action)
        self.led, self.bulb, self._button_pressed = int(state.led), int(state.bulb), bool(state.button_pressed)
        self._sync_actuators()
        mujoco.mj_forward(self.model, self.data)
        self._apply_light_materials()

    def set_from_obs(self, robot_obs: np.ndarray, scene_obs: np.ndarray) -> None:
        """Reset to a (robot_obs, scene_obs) pair, at rest, with the target at the TCP.

        The arm takes the joints of robot_obs, the fingers half the gripper width each; the
        TCP pose entries are implied by the joints and therefore not used.
        """
        robot_obs = _vector(robot_obs, ROBOT_OBS_DIM, "robot_obs")
        scene_obs = _vector(scene_obs, SCENE_OBS_DIM, "scene_obs")
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q_arm = np.clip(self.robot.to_model_joints(robot_obs[7:14]), self.controller.lower, self.controller.upper)
        d.qpos[self.arm_qpos] = q_arm
        d.qpos[self.finger_qpos] = np.clip(robot_obs[6] / 2.0, 0.0, self.robot.finger_max)
        d.qpos[self.art_qpos] = np.clip(scene_obs[[SLIDER, DRAWER, BUTTON, SWITCH]], *self.art_range.T)
        for b in BLOCKS:
            sl = block_slice(b)
            adr = self.block_qpos[b]
            d.qpos[adr:adr + 3] = scene_obs[sl][:3]
            d.qpos[adr + 3:adr + 7] = euler_to_quat(scene_obs[sl][3:6])
        self.gripper_action = 1.0 if robot_obs[14] > 0 else -1.0
        self.led = int(scene_obs[LED] > 0.5)
        self.bulb = int(d.qpos[self.art_qpos[3]] > SWITCH_THRESHOLD)
        self._button_pressed = bool(d.qpos[self.art_qpos[2]] > BUTTON_THRESHOLD)
        self.controller.sync(q_arm)
        self._sync_actuators()
        mujoco.mj_forward(m, d)
        self._apply_light_materials()

    def _sync_actuators(self, q_arm: np.ndarray | None = None) -> None:
        """Arm position targets (default: the controller's) and the gripper force."""
        ctrl = self.data.ctrl
        ctrl[self.arm_act] = self.controller.q_des if q_arm is None else q_arm
        ctrl[self.finger_act] = self.robot.open_force if self.gripper_action > 0 else -self.robot.close_force

    def initial_robot_obs(self) -> np.ndarray:
        """robot_obs of CALVIN's fixed initial arm pose with the gripper open."""
        q = self.robot.to_model_joints(self.robot.initial_joints)
        pos, mat = self.controller.fk(q)
        return np.concatenate([pos, mat_to_euler(mat), [2 * self.robot.finger_max], self.robot.initial_joints, [1.0]])


def _integrator(m: mujoco.MjModel) -> Callable[[mujoco.MjModel, mujoco.MjData], None] | None:
    """The integration function mj_step uses for ``m`` (None where it does more than integrate)."""
    if m.opt.enableflags & mujoco.mjtEnableBit.mjENBL_FWDINV:
        return None
    return {mujoco.mjtIntegrator.mjINT_EULER: mujoco.mj_Euler,
            mujoco.mjtIntegrator.mjINT_IMPLICIT: mujoco.mj_implicit,
            mujoco.mjtIntegrator.mjINT_IMPLICITFAST: mujoco.mj_implicit}.get(m.opt.integrator)


def _block_mats(blocks: np.ndarray) -> list[list[float]]:
    """Row-major rotation matrices of the blocks' quaternions (qpos rows), as quat_to_mat."""
    mats = []
    for row, quat in zip(blocks.tolist(), blocks[:, 3:7]):
        n = math.sqrt(quat.dot(quat))  # np.linalg.norm's dot, so the same rounding
        w, x, y, z = row[3] / n, row[4] / n, row[5] / n, row[6] / n
        mats.append([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                     2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                     2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)])
    return mats


def _eulers(mats: list[list[float]]) -> np.ndarray:
    """Extrinsic xyz Euler angles of row-major rotation matrices, one row each.

    The same arithmetic and NumPy functions as :func:`nvs_envs.rotations.mat_to_euler`, so
    the values are identical, but with one arcsin and one arctan2 call for all matrices.
    """
    n = len(mats)
    sin_pitch, num, den = [0.0] * n, [0.0] * (2 * n), [1.0] * (2 * n)
    for i, (m00, m01, _, m10, m11, _, m20, m21, m22) in enumerate(mats):
        sin_pitch[i] = min(max(-m20, -1.0), 1.0)
        if abs(m20) < 1.0 - 1e-9:
            num[i], den[i], num[n + i], den[n + i] = m21, m22, m10, m00
        else:  # gimbal lock: roll = arctan2(0, 1) = 0, everything in yaw
            num[n + i], den[n + i] = -m01, m11
    out = np.empty((n, 3))
    out[:, 1] = np.arcsin(sin_pitch)
    angles = np.arctan2(num, den)
    out[:, 0] = angles[:n]
    out[:, 2] = angles[n:]
    return out


def _vector(x: np.ndarray, n: int, name: str) -> np.ndarray:
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise InvalidStateError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InvalidStateError(f"{name} contains NaN or inf")
    return arr
