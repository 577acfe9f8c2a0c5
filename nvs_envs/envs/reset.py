"""Start-state samplers: CALVIN's default reset and concrete states for a symbolic state.

Blocks are placed on their surface at a uniform position and yaw and resampled until no two
blocks on the same surface touch (their bounding circles are apart; a stack counts as one) and
none would start inside the sliding door or a compartment's walls (a spawn box holds block
centres, so a turned block near its edge can reach into them, and the physics would throw it
out on the first step).
"""

from __future__ import annotations

import numpy as np

from nvs_envs.scene.geometry import DESK
from nvs_envs.scene.variants import BLOCKS, SceneVariant
from nvs_envs.state import DRAWER, LED, LIGHTBULB, SCENE_OBS_DIM, SLIDER, SWITCH, block_slice

# Block centres start 0.2 mm into their support so that the contact is there from the first
# step (MuJoCo reports contacts only below zero distance when geoms have no margin).
SINK = 0.0002
SPAWN_Z = DESK.table_z + 0.02 - SINK  # block-centre height on the work surface and the shelf (blocks stand 4 cm)
DRAWER_OPEN = 0.22
SWITCH_TOP = 0.088
SURFACES = ("table", "slider_left", "slider_right")
MAX_TRIES = 1000
SURFACE_TRIES = 20  # draws of the blocks' surfaces for the default reset
CLEARANCE = 0.002  # m a block's footprint keeps from the compartments' walls and the sliding door


def _radius(variant: SceneVariant, block: str) -> float:
    hx, hy, _ = variant.block_half_size(block)
    return float(np.hypot(hx, hy))


def _footprint_half(variant: SceneVariant, block: str, yaw: float) -> np.ndarray:
    """Half the x and y extents of a block's footprint turned ``yaw`` about z."""
    hx, hy, _ = variant.block_half_size(block)
    c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
    return np.array([hx * c + hy * s, hx * s + hy * c])


def _clear_of_cabinet(variant: SceneVariant, door: float, surface: str, xy: np.ndarray, half: np.ndarray) -> bool:
    """Whether a footprint at ``xy`` with half extents ``half`` on ``surface`` keeps out of the
    sliding door (at joint position ``door``) and, in a compartment, of its walls."""
    x0, travel = variant.slider_x, variant.slider_travel
    lo, hi = xy - half - CLEARANCE, xy + half + CLEARANCE
    door_x = (x0 - door, x0 + travel - door)
    if lo[0] < door_x[1] and hi[0] > door_x[0] and lo[1] < DESK.door_y[1] and hi[1] > DESK.door_y[0]:
        return False
    if surface == "slider_left":
        return hi[1] <= DESK.compartment_back_wall_y and lo[0] >= x0 - travel and hi[0] <= x0 - DESK.divider_half
    if surface == "slider_right":
        return hi[1] <= DESK.compartment_back_wall_y and lo[0] >= x0 + DESK.divider_half and hi[0] <= x0 + travel
    return True


def drawer_box(variant: SceneVariant) -> tuple[float, float, float, float]:
    """Spawn area (x_lo, x_hi, y_lo, y_hi) in the exposed part of the fully open drawer."""
    return (variant.drawer_x - 0.16, variant.drawer_x + 0.16, -0.34, -0.24)


def articulations(variant: SceneVariant, *, slider_left: bool, drawer_open: bool, bulb: bool, led: bool) -> np.ndarray:
    """scene_obs[0:6] for discrete door, drawer and light states."""
    out = np.zeros(6)
    out[SLIDER] = variant.slider_travel if slider_left else 0.0
    out[DRAWER] = DRAWER_OPEN if drawer_open else 0.0
    out[SWITCH] = SWITCH_TOP if bulb else 0.0
    out[LIGHTBULB] = float(bulb)
    out[LED] = float(led)
    return out


def place_blocks(variant: SceneVariant, rng: np.random.Generator, locations: dict[str, str],
                 scene_obs: np.ndarray, yaw_range: tuple[float, float] = (-np.pi, np.pi)) -> None:
    """Write block poses into ``scene_obs`` for locations in table / slider_* / drawer / stacked_top.

    ``stacked_top`` blocks go on the block whose location is ``stacked_bottom``; ``grasped``
    blocks are left for the caller (they need the gripper). Raises RuntimeError if no
    collision-free placement is found.
    """
    boxes = dict(variant.spawn_surfaces)
    boxes["drawer"] = drawer_box(variant)
    floor_z = {"table": SPAWN_Z, "slider_left": SPAWN_Z, "slider_right": SPAWN_Z,
               "drawer": DESK.drawer_floor_z + 0.02 - SINK}
    flat = [b for b in BLOCKS if locations[b] in boxes]
    door = float(scene_obs[SLIDER])
    for _ in range(MAX_TRIES):
        pos = {}
        for b in flat:
            x0, x1, y0, y1 = boxes[locations[b]]
            pos[b] = np.array([rng.uniform(x0, x1), rng.uniform(y0, y1)])
        if all(
            locations[a] != locations[b]
            or np.linalg.norm(pos[a] - pos[b]) > _radius(variant, a) + _radius(variant, b) + 0.005
            for i, a in enumerate(flat) for b in flat[i + 1:]
        ):
            yaw = {b: rng.uniform(*yaw_range) for b in flat}
            if all(_clear_of_cabinet(variant, door, locations[b], pos[b], _footprint_half(variant, b, yaw[b]))
                   for b in flat):
                break
    else:
        raise RuntimeError(f"no collision-free block placement found for {locations}")
    for b in flat:
        sl = block_slice(b)
        scene_obs[sl] = [pos[b][0], pos[b][1], floor_z[locations[b]], 0.0, 0.0, yaw[b]]
    bottom = [b for b in BLOCKS if locations[b] == "stacked_bottom"]
    if bottom:  # the stack keeps clear of the table blocks and the door, as they do of each other
        stack = [b for b in BLOCKS if locations[b] in ("stacked_bottom", "stacked_top")]
        radius = max(_radius(variant, b) for b in stack)
        table = [b for b in flat if locations[b] == "table"]
        x0, x1, y0, y1 = boxes["table"]
        for _ in range(MAX_TRIES):
            pose = [rng.uniform(x0 + 0.03, x1 - 0.03), rng.uniform(y0, y1), SPAWN_Z, 0, 0, rng.uniform(*yaw_range)]
            xy = np.array(pose[:2])
            if all(np.linalg.norm(xy - pos[b]) > radius + _radius(variant, b) + 0.005 for b in table) \
                    and _clear_of_cabinet(variant, door, "table", xy, np.array([radius, radius])):
                break
        else:
            raise RuntimeError(f"no collision-free stack placement found for {locations}")
        scene_obs[block_slice(bottom[0])] = pose
    for b in BLOCKS:
        if locations[b] == "stacked_top":
            base = scene_obs[block_slice(bottom[0])]
            scene_obs[block_slice(b)] = [base[0], base[1], base[2] + 0.04 - SINK, 0, 0,
                                         base[5] + rng.uniform(-0.2, 0.2)]


def default_scene_obs(variant: SceneVariant, rng: np.random.Generator) -> np.ndarray:
    """CALVIN's default reset: doors, button, switch at 0, lights off, blocks on random surfaces
    (drawn again where they do not fit there, e.g. all three blocks in a narrow compartment)."""
    scene_obs = np.zeros(SCENE_OBS_DIM)
    for _ in range(SURFACE_TRIES):
        locations = {b: SURFACES[int(rng.integers(len(SURFACES)))] for b in BLOCKS}
        try:
            place_blocks(variant, rng, locations, scene_obs)
        except RuntimeError:
            continue
        return scene_obs
    raise RuntimeError(f"no surfaces found that the blocks fit in {SURFACE_TRIES} draws")
