"""Physics of the desk: light logic, door limits, rest stability, grasping, a random-action fuzz,
and sampled starts that leave every block outside the door, the walls and the other blocks."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import nvs_envs  # noqa: F401
from nvs_envs.scene.variants import BLOCKS, SCENES
from nvs_envs.sim import DeskSim
from nvs_envs.envs.reset import SURFACES, articulations, default_scene_obs, place_blocks
from nvs_envs.state import BUTTON, DRAWER, LED, LIGHTBULB, SCENE_OBS_DIM, SLIDER, block_slice

IDLE = np.array([0, 0, 0, 0, 0, 0, 1.0])


def _sim(scene="D", seed=0):
    sim = DeskSim(scene)
    sim.set_from_obs(sim.initial_robot_obs(), default_scene_obs(sim.variant, np.random.default_rng(seed)))
    return sim


def test_bulb_is_level_triggered_by_the_switch():
    sim = _sim()
    sw = sim.art_qpos[3]
    for value, expected in ((0.03, 0), (0.05, 1), (0.08, 1), (0.02, 0)):
        sim.data.qpos[sw] = value
        sim.data.qvel[:] = 0
        sim.step(IDLE)
        assert sim.scene_obs()[LIGHTBULB] == expected, value
    assert sim.model.geom_matid[sim.model.geom("bulb_glass").id] == sim.model.material("light_off").id


def test_led_toggles_on_each_rising_edge_of_the_button():
    sim = _sim()
    btn = sim.art_qpos[2]
    assert sim.scene_obs()[LED] == 0
    states = []
    for press in (True, True, False, True, False, False, True):
        sim.data.qpos[btn] = 0.015 if press else 0.0
        sim._update_lights()
        states.append(int(sim.scene_obs()[LED]))
    # toggles at the 1st, 4th and 7th entries (rising edges); holding it pressed does nothing
    assert states == [1, 1, 1, 0, 0, 0, 1]
    assert sim.model.geom_matid[sim.model.geom("led").id] == sim.model.material("led_on").id


def test_led_needs_one_press_after_reset_with_led_on():
    sim = DeskSim("D")
    scene = default_scene_obs(sim.variant, np.random.default_rng(0))
    scene[LED] = 1
    sim.set_from_obs(sim.initial_robot_obs(), scene)
    sim.data.qpos[sim.art_qpos[2]] = 0.015
    sim._update_lights()
    assert sim.scene_obs()[LED] == 0


def test_button_springs_back():
    sim = _sim()
    sim.data.qpos[sim.art_qpos[2]] = 0.018
    for _ in range(15):
        sim.step(IDLE)
    assert abs(sim.scene_obs()[BUTTON]) < 1e-3


@pytest.mark.parametrize("scene", list(SCENES))
def test_doors_respect_their_limits_and_stay_where_left(scene):
    sim = _sim(scene)
    travel = SCENES[scene].slider_travel
    for idx, hi in ((0, travel), (1, 0.22)):
        dof = sim.art_dof[idx]
        sim.data.qfrc_applied[dof] = 80.0  # push hard past the end stop for 1.5 s
        for _ in range(45):
            sim.step(IDLE)
        sim.data.qfrc_applied[dof] = 0.0
        for _ in range(10):  # the soft end stop gives back its ~1 mm
            sim.step(IDLE)
        q = sim.scene_obs()[[SLIDER, DRAWER][idx]]
        assert hi - 0.01 < q < hi + 0.005, (scene, idx, q)
        before = q
        for _ in range(60):
            sim.step(IDLE)
        assert abs(sim.scene_obs()[[SLIDER, DRAWER][idx]] - before) < 1e-3
    assert sim.model.jnt_range[sim.model.joint("slider").id][1] == pytest.approx(travel)


def test_objects_rest_still():
    sim = _sim(seed=3)
    start = sim.scene_obs()
    for _ in range(150):
        sim.step(IDLE)
    np.testing.assert_allclose(sim.scene_obs()[6:], start[6:], atol=2e-3)
    np.testing.assert_allclose(sim.scene_obs()[:4], start[:4], atol=1e-4)


def test_grasp_holds_a_block_at_full_speed():
    env = gym.make("nvs_envs/PlaceInSlider-v0", obs_mode="state")
    obs, _ = env.reset(seed=0)
    held = next(b for b in BLOCKS if env.unwrapped.sim.contacts()[b] == frozenset({"robot"}))
    close = np.array([0, 0, 0, 0, 0, 0, -1.0])
    for direction in ([1, 0, 0], [0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]):
        for _ in range(8):
            obs, *_ = env.step(np.r_[direction, 0, 0, 0, -1.0])
    for _ in range(5):
        obs, *_ = env.step(close)
    tcp = obs["robot_obs"][:3]
    block = obs["scene_obs"][block_slice(held)][:3]
    assert np.linalg.norm(tcp - block) < 0.03
    assert env.unwrapped.sim.contacts()[held] == frozenset({"robot"})
    env.close()


def _check_invariants(sim: DeskSim) -> None:
    d = sim.data
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    scene = sim.scene_obs()
    contacts = sim.contacts()
    for b in BLOCKS:
        x, y, z = scene[block_slice(b)][:3]
        on_floor = z < 0.06
        held_or_falling = "robot" in contacts[b] or np.linalg.norm(d.qvel[sim.block_dof[b]:sim.block_dof[b] + 3]) > 0.05
        in_desk_region = -0.5 < x < 0.5 and -0.45 < y < 0.25 and 0.25 < z < 1.2
        assert on_floor or in_desk_region or held_or_falling, (b, x, y, z, contacts[b])
    if d.ncon:
        assert d.contact.dist[: d.ncon].min() > -0.01  # nothing sinks into the desk or another body


@pytest.mark.parametrize("seed", range(4))
def test_fuzz_random_actions(seed):
    rng = np.random.default_rng(seed)
    sim = _sim(scene="ABCD"[seed], seed=seed)
    for t in range(600):
        action = rng.uniform(-1, 1, 7) if t % 60 < 45 else np.r_[rng.uniform(-1, 1, 3), 0, 0, 0, -1]
        sim.step(action)
        if t % 10 == 0:
            _check_invariants(sim)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(20))
def test_fuzz_long(seed):
    rng = np.random.default_rng(100 + seed)
    sim = _sim(scene="ABCD"[seed % 4], seed=seed)
    for t in range(3000):
        sim.step(rng.uniform(-1.5, 1.5, 7))
        if t % 5 == 0:
            _check_invariants(sim)


@pytest.mark.parametrize("scene", SCENES)
def test_no_sampled_start_has_a_block_inside_the_door_or_a_compartment_wall(scene):
    # a turned block near a spawn box's edge reaches past it; inside the door or a wall, the
    # physics throws it out on the first step (onto the desk, into the drawer)
    sim = DeskSim(scene)
    blocks = {sim.model.geom(b).id for b in BLOCKS}
    static = {g for g in range(sim.model.ngeom)
              if (sim.model.geom(g).name or "").startswith(("slider_door", "cabinet_"))}
    assert static
    for seed in range(200):
        rng = np.random.default_rng(seed)
        scene_obs = articulations(sim.variant, slider_left=bool(seed % 2), drawer_open=False, bulb=False, led=False)
        scene_obs = np.concatenate([scene_obs, np.zeros(SCENE_OBS_DIM - 6)])
        locations: dict[str, str] = {}
        for b in BLOCKS:  # at most one block per compartment, as in every symbolic start
            surface = SURFACES[int(rng.integers(len(SURFACES)))]
            locations[b] = "table" if surface != "table" and surface in locations.values() else surface
        place_blocks(sim.variant, rng, locations, scene_obs)
        sim.set_from_obs(sim.initial_robot_obs(), scene_obs)
        mujoco.mj_forward(sim.model, sim.data)
        for c in sim.data.contact[:sim.data.ncon]:
            pair = {int(c.geom1), int(c.geom2)}
            if pair & blocks and pair & static:
                assert c.dist > -0.001, (seed, [sim.model.geom(g).name for g in pair], c.dist)


def test_a_sampled_stack_keeps_clear_of_the_table_block():
    variant = DeskSim("D").variant
    locations = {"red_block": "stacked_bottom", "blue_block": "stacked_top", "pink_block": "table"}
    radius = {b: float(np.hypot(*variant.block_half_size(b)[:2])) for b in BLOCKS}
    for seed in range(300):
        scene_obs = np.zeros(SCENE_OBS_DIM)
        place_blocks(variant, np.random.default_rng(seed), locations, scene_obs)
        base, other = scene_obs[block_slice("red_block")][:2], scene_obs[block_slice("pink_block")][:2]
        assert np.linalg.norm(base - other) > max(radius["red_block"], radius["blue_block"]) + radius["pink_block"]


@pytest.mark.parametrize("scene", SCENES)
def test_the_default_reset_draws_the_surfaces_again_where_the_blocks_do_not_fit(scene):
    variant = DeskSim(scene).variant
    for seed in range(200):  # e.g. C seed 6 first puts all three blocks in the narrow left compartment
        scene_obs = default_scene_obs(variant, np.random.default_rng(seed))
        assert np.isfinite(scene_obs).all()
