"""Optional dense reward for single-task RL: reach the object of interest, then make progress.

``shaped = -distance(TCP, object) + progress``, where progress in [0, 1] is the fraction of
the success threshold achieved (joint travel, light switch travel, block lift / push / turn).
The success bonus is added by the env. This is a shaping aid, not part of CALVIN.
"""

from __future__ import annotations

import numpy as np

from nvs_envs.rotations import euler_to_mat, mat_to_euler
from nvs_envs.scene.variants import BLOCKS, SceneVariant
from nvs_envs.state import BUTTON, DRAWER, SLIDER, SWITCH, DeskSnapshot, block_slice

SWITCH_AXIS = np.array([0.0, 0.5, 0.866])


def _handle(task: str, s: DeskSnapshot, v: SceneVariant) -> np.ndarray | None:
    q = s.scene_obs
    if task in ("open_drawer", "close_drawer"):
        return np.array([v.drawer_x, -0.205 - q[DRAWER], 0.33])
    if task.startswith("move_slider"):
        return np.array([v.slider_x + v.slider_travel / 2 - q[SLIDER], -0.03, 0.535])
    if task.endswith("led"):
        return np.array([v.button_x, -0.12, 0.472 - q[BUTTON]])
    if task.endswith("lightbulb"):
        return np.array([v.switch_x, 0.045, 0.49]) + SWITCH_AXIS * q[SWITCH]
    return None


def _block(task: str, start: DeskSnapshot) -> str:
    for b in BLOCKS:
        if b.split("_")[0] in task:
            return b
    # tasks without a colour: the block the robot holds or the lowest-numbered one on the table
    touching = [b for b in BLOCKS if "robot" in start.contacts.get(b, frozenset())]
    return touching[0] if touching else BLOCKS[0]


def shaped_reward(task: str, start: DeskSnapshot, now: DeskSnapshot, variant: SceneVariant) -> float:
    """Dense reward of ``task`` between the start snapshot and now (without success bonus)."""
    tcp = now.robot_obs[:3]
    handle = _handle(task, now, variant)
    d0, d1 = start.scene_obs, now.scene_obs
    if handle is not None:
        target = {"open_drawer": (DRAWER, 0.12), "close_drawer": (DRAWER, -0.12),
                  "move_slider_left": (SLIDER, 0.15), "move_slider_right": (SLIDER, -0.15)}
        if task in target:
            idx, thr = target[task]
            progress = (d1[idx] - d0[idx]) / thr
        elif task.endswith("led"):
            progress = d1[BUTTON] / 0.01
        else:
            progress = (d1[SWITCH] - d0[SWITCH]) / (0.044 if "on" in task else -0.044)
        return float(-np.linalg.norm(tcp - handle) + np.clip(progress, 0.0, 1.0))
    block = _block(task, start)
    p0, p1 = d0[block_slice(block)], d1[block_slice(block)]
    reach = -float(np.linalg.norm(tcp - p1[:3]))
    if task.startswith("lift"):
        progress = (p1[2] - p0[2]) / 0.05
    elif task.startswith("push") and "drawer" not in task:
        progress = (p1[0] - p0[0]) / (0.1 if task.endswith("right") else -0.1)
    elif task.startswith("rotate"):
        rel = euler_to_mat(p1[3:]) @ euler_to_mat(p0[3:]).T
        progress = np.rad2deg(mat_to_euler(rel)[2]) / (60.0 if task.endswith("left") else -60.0)
    else:  # place, stack, unstack, push_into_drawer: movement of the block
        progress = np.linalg.norm(p1[:3] - p0[:3]) / 0.1
    return float(reach + np.clip(progress, 0.0, 1.0))
