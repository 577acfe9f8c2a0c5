"""Read-only privileged access to the desk for scripted experts.

Experts may look at everything (object poses, joint states, contacts, the controller's target
pose) but change nothing: every method here copies out of the simulation, none writes to it.
"""

from __future__ import annotations

import numpy as np

from nvs_envs.rotations import euler_to_mat, mat_to_euler, quat_to_mat
from nvs_envs.scene.variants import BLOCKS, SceneVariant
from nvs_envs.sim import DeskSim
from nvs_envs.state import BUTTON, DRAWER, SLIDER, SWITCH, DeskSnapshot
from nvs_envs.tasks.symbolic import SymbolicState, symbolic_state


class DeskView:
    """What an expert may read of a :class:`~nvs_envs.sim.DeskSim` (or an env holding one)."""

    def __init__(self, sim_or_env: DeskSim | object) -> None:
        sim = getattr(sim_or_env, "unwrapped", sim_or_env)
        sim = getattr(sim, "sim", sim)
        if not isinstance(sim, DeskSim):
            raise TypeError(f"DeskView needs a DeskSim or a DeskEnv, got {type(sim_or_env).__name__}")
        self.sim = sim
        m = sim.model
        self._geom = {name: m.geom(name).id for name in
                      ("drawer_handle", "slider_handle", "button_cap", "switch_lever", "slider_door",
                       "drawer_side_l", "drawer_side_r", "led")}
        self.pos_step = sim.controller.config.pos_step
        self.rot_step = sim.controller.config.rot_step

    # -------------------------------------------------------------- robot
    @property
    def variant(self) -> SceneVariant:
        return self.sim.variant

    def tcp_pos(self) -> np.ndarray:
        return self.sim.data.site_xpos[self.sim.tcp_site].copy()

    def tcp_mat(self) -> np.ndarray:
        return self.sim.data.site_xmat[self.sim.tcp_site].reshape(3, 3).copy()

    def target_pos(self) -> np.ndarray:
        """The controller's persistent target position (what relative actions move)."""
        return self.sim.controller.target_pos.copy()

    def target_euler(self) -> np.ndarray:
        return self.sim.controller.target_euler.copy()

    def target_mat(self) -> np.ndarray:
        return euler_to_mat(self.sim.controller.target_euler)

    def gripper_width(self) -> float:
        return float(self.sim.data.qpos[self.sim.finger_qpos].sum())

    # -------------------------------------------------------------- objects
    def block_pos(self, block: str) -> np.ndarray:
        adr = self.sim.block_qpos[block]
        return self.sim.data.qpos[adr:adr + 3].copy()

    def block_mat(self, block: str) -> np.ndarray:
        adr = self.sim.block_qpos[block]
        return quat_to_mat(self.sim.data.qpos[adr + 3:adr + 7])

    def block_yaw(self, block: str) -> float:
        """Heading of the block's long (x) axis in the horizontal plane."""
        x_axis = self.block_mat(block)[:, 0]
        return float(np.arctan2(x_axis[1], x_axis[0]))

    def block_half_size(self, block: str) -> tuple[float, float, float]:
        return self.variant.block_half_size(block)

    def geom_pos(self, name: str) -> np.ndarray:
        """World position of one of the articulated parts' geoms (handles, button cap, lever)."""
        return self.sim.data.geom_xpos[self._geom[name]].copy()

    def geom_box(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """World corners (low, high) of one of those geoms that is an axis-aligned box (the drawer's walls, the LED)."""
        g = self._geom[name]
        half = self.sim.model.geom_size[g]
        return self.sim.data.geom_xpos[g] - half, self.sim.data.geom_xpos[g] + half

    def pose_error(self, pos: np.ndarray, rot: np.ndarray) -> tuple[float, float]:
        """How near (m, rad) the arm can bring the TCP to ``pos`` turned ``rot`` (an IK check
        on scratch data; the simulation and the controller's target are left as they are)."""
        return self.sim.controller.pose_error(np.asarray(pos, float), mat_to_euler(np.asarray(rot, float)))

    def joint(self, which: int) -> float:
        """Slider, drawer, button or switch joint (indices of :mod:`nvs_envs.state`)."""
        if which not in (SLIDER, DRAWER, BUTTON, SWITCH):
            raise ValueError(f"joint index must be one of {SLIDER, DRAWER, BUTTON, SWITCH}, got {which}")
        return float(self.sim.data.qpos[self.sim.art_qpos[which]])

    def led(self) -> int:
        return int(self.sim.led)

    def lightbulb(self) -> int:
        return int(self.sim.bulb)

    def snapshot(self) -> DeskSnapshot:
        return self.sim.snapshot()

    def symbolic(self) -> SymbolicState:
        return symbolic_state(self.sim.snapshot(), self.variant)

    def held_block(self) -> str | None:
        """The block held between the fingers: touching the robot only (or also the table
        while being lowered) and close to the TCP."""
        contacts = self.sim.contacts()
        tcp = self.tcp_pos()
        for b in BLOCKS:
            near = np.linalg.norm(self.block_pos(b) - tcp) < 0.04
            if "robot" in contacts[b] and near and self.gripper_width() > 0.02:
                if self.sim.gripper_action < 0:
                    return b
        return None

    def joint7(self) -> tuple[float, float, float]:
        """The wrist joint's value and limits (model convention): yaw about the approach axis."""
        c = self.sim.controller
        q = float(self.sim.data.qpos[self.sim.arm_qpos[6]])
        return q, float(c.lower[6]), float(c.upper[6])

