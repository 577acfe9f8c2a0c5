"""Compose the desk MJCF, a scene variant and the Panda into one ``MjModel``.

``nvs_envs/assets/desk.xml`` holds the movable parts (drawer, door, button, switch, lights, blocks),
materials and cameras; this module moves them to the variant's positions, adds the static
desk boxes whose layout depends on the scene, and attaches the robot at CALVIN's base pose.
"""

from __future__ import annotations

import functools
from importlib import resources

import mujoco
import numpy as np

from nvs_envs.errors import AssetError
from nvs_envs.scene.geometry import DESK
from nvs_envs.scene.robot import RobotSpec, panda_spec
from nvs_envs.scene.variants import BLOCKS, SceneVariant, get_scene

#: Contact parts; a geom's part is the first token of its name (blocks and robot aside).
PARTS: tuple[str, ...] = (
    "robot", "table", "shelf", "drawer", "slider", "cabinet", "desk", "button", "switch",
    "led", "bulb", "floor", "stand", *BLOCKS,
)

STATIC_CAMERA = {
    "eye": (2.8715, -2.1666, 2.5552),
    "lookat": (-0.0262, -0.0302, 0.3920),
    "up": (0.4041, 0.2263, 0.8863),
}



def _box(body: mujoco.MjsBody, name: str, lo: tuple[float, float, float], hi: tuple[float, float, float]) -> None:
    """Add a static box spanning ``lo``..``hi`` (world == desk frame)."""
    lo_a, hi_a = np.asarray(lo, float), np.asarray(hi, float)
    if np.any(hi_a - lo_a <= 1e-6):
        return
    body.add_geom(name=name, type=mujoco.mjtGeom.mjGEOM_BOX, pos=((lo_a + hi_a) / 2).tolist(),
                  size=((hi_a - lo_a) / 2).tolist(), material="desk")


def _static_desk(desk: mujoco.MjsBody, v: SceneVariant) -> None:
    """Work surface, shelf, cabinet and frame boxes for variant ``v``."""
    d = DESK
    z0, z1, hx = d.table_bottom_z, d.table_z, d.table_half_x
    front, back, wall, plate = d.shelf_front_y, d.cabinet_back_y, d.compartment_back_wall_y, d.top_plate_front_y
    _box(desk, "table_top", (-hx, d.table_front_y, z0), (hx, front, z1))
    sx = v.shelf_x
    _box(desk, "shelf_plank", (sx - 0.26, front, 0.42), (sx + 0.26, wall, z1))
    _box(desk, "cabinet_under_shelf", (sx - 0.26, front, z0), (sx + 0.26, wall, 0.42))
    _box(desk, "cabinet_back_l", (-hx, front, z0), (sx - 0.26, back, z1))
    _box(desk, "cabinet_back_r", (sx + 0.26, front, z0), (hx, back, z1))
    _box(desk, "cabinet_back_strip", (sx - 0.26, wall, z0), (sx + 0.26, back, z1))
    # compartments: left [x0 - travel, x0], right [x0, x0 + travel]
    x0, t = v.slider_x, v.slider_travel
    top, roof = d.cabinet_top
    _box(desk, "cabinet_wall_l", (x0 - t - 0.02, front, z1), (x0 - t, back, top))
    _box(desk, "cabinet_wall_r", (x0 + t, front, z1), (x0 + t + 0.02, back, top))
    _box(desk, "cabinet_divider", (x0 - d.divider_half, 0.03, z1), (x0 + d.divider_half, back, top))
    _box(desk, "cabinet_wall_back", (x0 - t, wall, z1), (x0 + t, back, top))
    _box(desk, "cabinet_top", (x0 - t - 0.02, plate, top), (x0 + t + 0.02, back, roof))
    _box(desk, "cabinet_top_l", (-hx, 0.11, top), (x0 - t - 0.02, back, roof))
    _box(desk, "cabinet_top_r", (x0 + t + 0.02, 0.11, top), (hx, back, roof))
    _box(desk, "cabinet_post_l", (-hx, 0.11, z1), (-0.42, back, top))
    _box(desk, "cabinet_post_r", (0.42, 0.11, z1), (hx, back, top))
    for i, (lx, ly) in enumerate([(-0.42, -0.16), (0.42, -0.16), (-0.42, 0.16), (0.42, 0.16)]):
        _box(desk, f"desk_leg{i}", (lx - 0.02, ly - 0.02, 0.0), (lx + 0.02, ly + 0.02, z0))
    dx = v.drawer_x
    _box(desk, "desk_drawer_floor", (dx - 0.234, -0.17, 0.255), (dx + 0.234, back, 0.265))
    _box(desk, "desk_drawer_side_l", (dx - 0.234, -0.17, 0.255), (dx - 0.222, back, z0))
    _box(desk, "desk_drawer_side_r", (dx + 0.222, -0.17, 0.255), (dx + 0.234, back, z0))
    _box(desk, "desk_drawer_back", (dx - 0.234, 0.17, 0.255), (dx + 0.234, back, z0))
    _box(desk, "desk_apron_l", (-hx, d.table_front_y, 0.30), (dx - 0.234, -0.16, z0))
    _box(desk, "desk_apron_r", (dx + 0.234, d.table_front_y, 0.30), (hx, -0.16, z0))


_BOX_FACES = [  # (normal axis, sign) of the six faces
    (0, 1), (0, -1), (1, 1), (1, -1), (2, 1), (2, -1)]


def _merge_boxes(spec: mujoco.MjSpec, body: mujoco.MjsBody, name: str, material: str) -> None:
    """Replace the visible boxes of ``body`` with ``material`` by one textured visual mesh.

    The CPU renderer pays about 60 microseconds per drawn geom whatever its size, so the
    desk's 30-odd boxes drawn as one mesh make a frame several times cheaper. The boxes stay
    as invisible collision geoms (group 3) so contacts still tell the parts apart. The mesh
    goes in geom group 1, which the renderer draws after the robot and the small parts, so
    the depth test rejects the desk pixels they hide before they are shaded.
    """
    from nvs_envs.rotations import quat_to_mat

    verts, faces, uvs = [], [], []
    for geom in body.geoms:
        if geom.type != mujoco.mjtGeom.mjGEOM_BOX or geom.material != material or geom.group != 0:
            continue
        rot = quat_to_mat(geom.quat)
        size, pos = np.asarray(geom.size, float), np.asarray(geom.pos, float)
        for axis, sign in _BOX_FACES:
            u, w = [a for a in range(3) if a != axis]
            corners = []
            for cu, cw in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                c = np.zeros(3)
                c[axis], c[u], c[w] = sign * size[axis], cu * size[u], cw * size[w]
                corners.append(pos + rot @ c)
            base = len(verts)
            verts.extend(corners)
            uvs.extend([(c[u], c[w]) for c in corners])
            tri = [(0, 1, 2), (0, 2, 3)]
            normal = rot[:, axis] * sign
            if np.dot(np.cross(corners[1] - corners[0], corners[2] - corners[0]), normal) < 0:
                tri = [(0, 2, 1), (0, 3, 2)]  # wind counter-clockwise seen from outside
            faces.extend([(base + a, base + b, base + c) for a, b, c in tri])
        geom.group = 3
    if not verts:
        return
    mesh = spec.add_mesh(name=name)
    mesh.uservert = np.asarray(verts).ravel().tolist()
    mesh.userface = np.asarray(faces).ravel().tolist()
    mesh.usertexcoord = np.asarray(uvs).ravel().tolist()
    body.add_geom(name=f"{name}_visual", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, material=material,
                  contype=0, conaffinity=0, density=0.0, group=1)


def _set_x(obj, x: float) -> None:
    pos = list(obj.pos)
    pos[0] = x
    obj.pos = pos


def _look_at_xyaxes(eye, lookat, up) -> list[float]:
    forward = np.asarray(lookat, float) - np.asarray(eye, float)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, np.asarray(up, float))
    right /= np.linalg.norm(right)
    true_up = np.cross(right, forward)
    return np.concatenate([right, true_up]).tolist()


def desk_spec(scene: str | SceneVariant = "D", robot: RobotSpec = RobotSpec()) -> mujoco.MjSpec:
    """The full scene (desk of variant ``scene`` + Panda) as an editable ``MjSpec``."""
    v = get_scene(scene)
    try:
        xml = resources.files("nvs_envs.assets").joinpath("desk.xml").read_text()
    except (FileNotFoundError, ModuleNotFoundError) as exc:
        raise AssetError("nvs_envs/assets/desk.xml is missing from the installation") from exc
    spec = mujoco.MjSpec.from_string(xml)
    desk = spec.body("desk")
    _static_desk(desk, v)

    _set_x(spec.body("drawer"), v.drawer_x)
    _set_x(spec.body("slider"), v.slider_x)
    spec.joint("slider").range = [0.0, v.slider_travel]
    half = v.slider_travel / 2
    door = spec.geom("slider_door")
    door.size = [half, door.size[1], door.size[2]]
    for name in ("slider_door", "slider_handle", "slider_handle_t", "slider_handle_b"):
        _set_x(spec.geom(name), half)
    for name in ("button_base",):
        _set_x(spec.geom(name), v.button_x)
    _set_x(spec.body("button"), v.button_x)
    for name in ("switch_base", "switch_post", "bulb_glass", "bulb_socket"):
        _set_x(spec.geom(name), v.switch_x)
    _set_x(spec.body("switch"), v.switch_x)
    _set_x(spec.geom("led"), v.led_x)
    for block in BLOCKS:
        spec.geom(block).size = list(v.block_half_size(block))
    spec.material("desk").textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = v.texture

    for body, material in (("desk", "desk"), ("drawer", "desk"), ("drawer", "metal"), ("slider", "metal")):
        _merge_boxes(spec, spec.body(body), f"{body}_{material}_mesh", material)

    cam = spec.camera("static")
    cam.pos = list(STATIC_CAMERA["eye"])
    cam.alt.xyaxes = _look_at_xyaxes(**STATIC_CAMERA)
    cam.alt.type = mujoco.mjtOrientation.mjORIENTATION_XYAXES

    frame = spec.worldbody.add_frame(pos=list(robot.base_pos))
    arm = panda_spec(robot)
    arm.option.timestep = spec.option.timestep  # the scene's physics rate wins
    arm.nuser_actuator = -1
    spec.attach(arm, prefix=robot.prefix, frame=frame)
    return spec


@functools.lru_cache(maxsize=8)
def _compiled(scene: str) -> mujoco.MjModel:
    return desk_spec(scene).compile()


def build_model(scene: str | SceneVariant = "D") -> mujoco.MjModel:
    """A fresh ``MjModel`` of scene ``scene`` (compiled once per process, then copied)."""
    v = get_scene(scene)
    return _compiled(v.name).__copy__()
