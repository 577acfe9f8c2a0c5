"""The observation vectors in CALVIN's order and the snapshot that task predicates read.

robot_obs (15): TCP xyz, TCP Euler xyz, gripper width, 7 arm joints (CALVIN convention),
last gripper action (+1 open / -1 close).
scene_obs (24): slider, drawer, button, switch joints, lightbulb, LED, then the red, blue
and pink block poses (xyz + Euler xyz), always in that block order.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from nvs_envs.scene.variants import BLOCKS

ROBOT_OBS_DIM = 15
SCENE_OBS_DIM = 24

# robot_obs slices
TCP_POS = slice(0, 3)
TCP_EULER = slice(3, 6)
GRIPPER_WIDTH = 6
ARM_JOINTS = slice(7, 14)
GRIPPER_ACTION = 14

# scene_obs indices
SLIDER, DRAWER, BUTTON, SWITCH, LIGHTBULB, LED = range(6)


def block_slice(block: str) -> slice:
    """Slice of ``block``'s pose (xyz + Euler xyz) in scene_obs."""
    i = BLOCKS.index(block)
    return slice(6 + 6 * i, 12 + 6 * i)


ROBOT_OBS_NAMES: tuple[str, ...] = (
    "tcp_x", "tcp_y", "tcp_z", "tcp_roll", "tcp_pitch", "tcp_yaw", "gripper_width",
    *(f"joint{i}" for i in range(1, 8)), "gripper_action",
)
SCENE_OBS_NAMES: tuple[str, ...] = (
    "slider", "drawer", "button", "switch", "lightbulb", "led",
    *(f"{b}_{k}" for b in BLOCKS for k in ("x", "y", "z", "roll", "pitch", "yaw")),
)


@dataclass(frozen=True)
class DeskSnapshot:
    """What the task oracles need of one instant: state vectors, contacts, block motion.

    ``contacts[name]`` is the set of parts touching ``name`` (a block or ``"robot"``); parts
    are those of :data:`nvs_envs.scene.builder.PARTS` (``table`` is the work surface,
    ``shelf`` the floor of the slider compartments, ``drawer`` the drawer).
    """

    robot_obs: np.ndarray
    scene_obs: np.ndarray
    contacts: Mapping[str, frozenset[str]]
    block_quat: Mapping[str, np.ndarray] = field(default_factory=dict)  # (w, x, y, z)
    block_vel: Mapping[str, np.ndarray] = field(default_factory=dict)  # linear (3) + angular (3)

    def block_pos(self, block: str) -> np.ndarray:
        """World position of a block's centre."""
        return self.scene_obs[block_slice(block)][:3]
