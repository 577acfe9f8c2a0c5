"""End-effector control: 7-D relative or absolute actions -> target pose -> IK -> joint targets.

CALVIN's relative action adds ``a[:3] * 0.02`` m and ``a[3:6] * 0.05`` rad (extrinsic xyz
Euler) to a persistent target pose, which is re-synced to the measured TCP at reset. The
target is reached by damped least-squares IK with a posture term that pulls toward the
initial arm pose in the Jacobian's null space; every iterate is clipped to the joint limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from nvs_envs.rotations import euler_to_mat, euler_to_quat, mat_to_euler, rotation_angle
from nvs_envs.scene.robot import RobotSpec


@dataclass(frozen=True)
class ControlConfig:
    """Action scaling and IK settings."""

    pos_step: float = 0.02  # metres per unit of relative action
    rot_step: float = 0.05  # radians per unit of relative action
    ik_iterations: int = 3
    ik_damping: float = 0.03  # lambda of damped least squares
    posture_gain: float = 0.1
    max_joint_step: float = 0.3  # rad per IK iteration
    # The target position is kept inside this box (no wind-up far outside the reach).
    workspace_lo: tuple[float, float, float] = (-0.75, -0.85, 0.25)
    workspace_hi: tuple[float, float, float] = (0.75, 0.45, 1.10)


class EndEffectorController:
    """Keeps the persistent TCP target and turns it into arm joint position targets."""

    def __init__(self, model: mujoco.MjModel, robot: RobotSpec, config: ControlConfig = ControlConfig()) -> None:
        self.model = model
        self.robot = robot
        self.config = config
        self._ik = mujoco.MjData(model)  # scratch data: IK never touches the simulation
        ids = [model.joint(robot.prefix + j).id for j in robot.arm_joints]
        self.qpos_adr = np.array([model.jnt_qposadr[i] for i in ids])
        self.dof_adr = np.array([model.jnt_dofadr[i] for i in ids])
        self.site_id = model.site(robot.prefix + robot.tcp_site).id
        self.lower = model.jnt_range[ids, 0].copy()
        self.upper = model.jnt_range[ids, 1].copy()
        self.rest = robot.to_model_joints(robot.initial_joints)
        self.target_pos = np.zeros(3)
        self.target_euler = np.zeros(3)
        self.q_des = self.rest.copy()
        self._jacp = np.zeros((3, model.nv))
        self._jacr = np.zeros((3, model.nv))
        # Scratch arrays and constants of solve(), made once: it runs every control step.
        self._jac = np.empty((6, len(ids)))
        self._err = np.empty(6)
        self._cur_quat = np.empty(4)
        self._rot_err = np.empty(3)
        self._eye6, self._eye7 = np.eye(6), np.eye(len(ids))
        self._damping = config.ik_damping**2 * np.eye(6)

    def fk(self, q_arm: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP position and rotation matrix for arm joints ``q_arm`` (model convention)."""
        self._ik.qpos[self.qpos_adr] = q_arm
        mujoco.mj_kinematics(self.model, self._ik)
        return self._ik.site_xpos[self.site_id].copy(), self._ik.site_xmat[self.site_id].reshape(3, 3).copy()

    def sync(self, q_arm: np.ndarray) -> None:
        """Reset the target pose to the TCP pose of ``q_arm`` and the joint targets to it."""
        pos, mat = self.fk(q_arm)
        self.target_pos = pos
        self.target_euler = mat_to_euler(mat)
        self.q_des = np.clip(np.asarray(q_arm, dtype=float), self.lower, self.upper)

    def apply_relative(self, delta: np.ndarray) -> None:
        """Add a clipped 6-D relative action (units of pos_step / rot_step) to the target."""
        self.target_pos = self.target_pos + delta[:3] * self.config.pos_step
        self.target_euler = self.target_euler + delta[3:6] * self.config.rot_step
        self._clip_target()

    def apply_absolute(self, pos: np.ndarray, euler: np.ndarray) -> None:
        """Set the target pose to an absolute TCP position and Euler xyz orientation."""
        self.target_pos = np.asarray(pos, dtype=float).copy()
        self.target_euler = np.asarray(euler, dtype=float).copy()
        self._clip_target()

    def _clip_target(self) -> None:
        np.clip(self.target_pos, self.config.workspace_lo, self.config.workspace_hi, out=self.target_pos)

    def solve(self) -> np.ndarray:
        """Joint targets for the current target pose, warm-started from the last solution."""
        self.q_des = self._iterate(self.q_des.copy(), self.target_pos, euler_to_quat(self.target_euler),
                                   self.config.ik_iterations)
        return self.q_des

    def pose_error(self, pos: np.ndarray, euler: np.ndarray, iterations: int = 100) -> tuple[float, float]:
        """How near (m, rad) the arm's joints, within their limits, bring the TCP to the pose
        ``pos``, ``euler`` (IK from the current joint targets, on scratch data): a planner's
        check that a pose is within reach. Leaves the target and the joint targets as they are."""
        q = self._iterate(self.q_des.copy(), np.asarray(pos, float), euler_to_quat(np.asarray(euler, float)),
                          iterations)
        got, mat = self.fk(q)
        return float(np.linalg.norm(got - pos)), rotation_angle(euler_to_mat(np.asarray(euler, float)).T @ mat)

    def _iterate(self, q: np.ndarray, target_pos: np.ndarray, target_quat: np.ndarray, iterations: int) -> np.ndarray:
        """Damped least-squares IK steps from joints ``q`` toward the target pose (with a pull
        toward the rest posture in the null space), each step clipped, joints kept in range."""
        cfg = self.config
        m, d = self.model, self._ik
        cur_quat, rot_err, err, jac = self._cur_quat, self._rot_err, self._err, self._jac
        site_xpos, site_xmat = d.site_xpos[self.site_id], d.site_xmat[self.site_id]
        for _ in range(iterations):
            d.qpos[self.qpos_adr] = q
            mujoco.mj_kinematics(m, d)
            mujoco.mj_comPos(m, d)
            np.subtract(target_pos, site_xpos, out=err[:3])
            mujoco.mju_mat2Quat(cur_quat, site_xmat)
            mujoco.mju_subQuat(rot_err, target_quat, cur_quat)  # in the current TCP frame
            np.matmul(site_xmat.reshape(3, 3), rot_err, out=err[3:])
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, self.site_id)
            jac[:3] = self._jacp[:, self.dof_adr]
            jac[3:] = self._jacr[:, self.dof_adr]
            jjt = jac @ jac.T + self._damping
            pinv = jac.T @ np.linalg.solve(jjt, self._eye6)
            dq = pinv @ err
            dq += (self._eye7 - pinv @ jac) @ (cfg.posture_gain * (self.rest - q))
            # clip by minimum/maximum: the same values as np.clip at a fraction of its overhead
            np.minimum(dq, cfg.max_joint_step, out=dq)
            np.maximum(dq, -cfg.max_joint_step, out=dq)
            q = np.minimum(q + dq, self.upper)
            np.maximum(q, self.lower, out=q)
        return q
