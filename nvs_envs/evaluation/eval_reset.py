"""The concrete evaluation reset of a symbolic initial state, for every scene (spec section 5).

Robot at its initial pose with the gripper open; door, drawer and lights from
:func:`nvs_envs.envs.reset.articulations`; table blocks on the scene's two
``SceneVariant.table_slots`` in shuffled order, slider blocks on ``slider_slots``, each block
resting on its surface (centre at surface + half height, sunk by the reset's contact margin)
with a yaw uniform in [pi/2 - pi/8, pi/2 + pi/8]. CALVIN gave these positions for scene D
only; the variants derive the others from each scene's own spawn boxes.
"""

from __future__ import annotations

import numpy as np

from nvs_envs.envs.reset import SINK, articulations
from nvs_envs.scene.geometry import DESK
from nvs_envs.scene.variants import BLOCKS, SceneVariant, get_scene
from nvs_envs.state import SCENE_OBS_DIM, block_slice
from nvs_envs.tasks import SymbolicState

YAW_RANGE = (np.pi / 2 - np.pi / 8, np.pi / 2 + np.pi / 8)
SETTLE_STEPS = 3  # still steps after the reset so that contacts and velocities are those of rest
INITIAL_LOCATIONS = ("table", "slider_left", "slider_right")


def eval_scene_obs(state: SymbolicState, scene: str | SceneVariant, rng: np.random.Generator) -> np.ndarray:
    """scene_obs (24) realising the initial symbolic ``state`` in ``scene``; draws from ``rng``."""
    v = get_scene(scene)
    bad = {b: loc for b, loc in state.blocks.items() if loc not in INITIAL_LOCATIONS}
    if bad:
        raise ValueError(f"the evaluation reset places blocks only on {INITIAL_LOCATIONS}; got {bad}")
    on_table = [b for b in BLOCKS if state.blocks[b] == "table"]
    if len(on_table) > len(v.table_slots):
        raise ValueError(f"at most {len(v.table_slots)} blocks fit the table slots; got {on_table}")
    for side in ("slider_left", "slider_right"):
        inside = [b for b in BLOCKS if state.blocks[b] == side]
        if len(inside) > 1:
            raise ValueError(f"at most one block fits {side}; got {inside}")
    scene_obs = np.zeros(SCENE_OBS_DIM)
    scene_obs[:6] = articulations(v, slider_left=state.slider == "left", drawer_open=state.drawer == "open",
                                  bulb=bool(state.lightbulb), led=bool(state.led))
    slots = list(v.table_slots)
    order = [slots.pop(int(rng.integers(len(slots)))) for _ in range(len(v.table_slots))]
    table_slot = dict(zip(on_table, order))
    for b in BLOCKS:
        xy = table_slot[b] if state.blocks[b] == "table" else v.slider_slots[state.blocks[b]]
        z = DESK.table_z + v.block_half_size(b)[2] - SINK
        scene_obs[block_slice(b)] = [xy[0], xy[1], z, 0.0, 0.0, rng.uniform(*YAW_RANGE)]
    return scene_obs
