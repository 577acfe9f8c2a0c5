"""The declared desk geometry matches the compiled scene in every variant."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from nvs_envs.scene.builder import build_model
from nvs_envs.scene.geometry import DESK, HAND
from nvs_envs.scene.variants import SCENES


def _box(model: mujoco.MjModel, data: mujoco.MjData, name: str) -> tuple[np.ndarray, np.ndarray]:
    g = model.geom(name).id
    return data.geom_xpos[g] - model.geom_size[g], data.geom_xpos[g] + model.geom_size[g]


@pytest.mark.parametrize("scene", sorted(SCENES))
def test_desk_geometry_matches_the_compiled_model(scene):
    model = build_model(scene)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    lo, hi = _box(model, data, "table_top")
    assert np.allclose([lo[0], lo[1], hi[0], hi[1], hi[2]],
                       [-DESK.table_half_x, DESK.table_front_y, DESK.table_half_x, DESK.shelf_front_y, DESK.table_z])
    assert np.isclose(_box(model, data, "cabinet_wall_back")[0][1], DESK.compartment_back_wall_y)
    assert np.isclose(_box(model, data, "cabinet_top")[0][1], DESK.top_plate_front_y)
    lo, hi = _box(model, data, "drawer_bottom")
    assert np.isclose(hi[2], DESK.drawer_floor_z) and np.isclose(hi[0] - lo[0], 2 * DESK.drawer_half_width)
    front = _box(model, data, "drawer_front")[1][1]
    assert np.isclose(front - data.geom_xpos[model.geom("drawer_handle").id][1], DESK.drawer_inner_from_handle)
    lo, hi = _box(model, data, "slider_door")
    assert np.allclose([lo[1], hi[1]], DESK.door_y)
    assert np.isclose(model.geom_size[model.geom("slider_handle").id][0], DESK.door_handle_half_width)
    assert np.isclose(model.geom_size[model.geom("button_cap").id][0], DESK.button_radius)


def test_hand_clearances_derive_from_its_body():
    assert HAND.half_length == 0.105 and HAND.half_width == 0.035
    assert HAND.length == 0.22 and HAND.fit == 0.225
    assert np.array_equal(HAND.body[1], [0.032, 0.104, -0.074])
