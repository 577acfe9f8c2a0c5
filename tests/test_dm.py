"""The dm_control environment: dm_env's conformance tests, and equivalence with the Gymnasium env."""

from __future__ import annotations

import unittest
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("dm_control", reason="dm_control is not installed (pip install 'nvs-desk[dm]')")

import dm_env  # noqa: E402
from dm_env import test_utils  # noqa: E402

with warnings.catch_warnings():  # the viewer's window module looks for a display on import
    warnings.filterwarnings("ignore", message=".*DISPLAY")
    from dm_control.viewer import runtime

import nvs_envs  # noqa: E402
from nvs_envs import EP_LEN, dm  # noqa: E402
from nvs_envs.cameras import GRIPPER, STATIC  # noqa: E402
from nvs_envs.experts import make_expert  # noqa: E402
from nvs_envs.sim import CONTROL_HZ  # noqa: E402

SHORT = 5  # steps per episode in the conformance runs, so that they see episodes end and start


class _Conformance(test_utils.EnvironmentTestMixin):
    """dm_env's own checks on one task (short episodes)."""

    task: str | None = None
    obs_mode = "state"

    def make_object_under_test(self):
        return dm.load(self.task, obs_mode=self.obs_mode, seed=0, max_steps=SHORT)

    def make_action_sequence(self):
        spec = self.environment.action_spec()
        rng = np.random.default_rng(0)
        for _ in range(3 * SHORT):  # crosses two episode ends
            yield rng.uniform(spec.minimum, spec.maximum).astype(spec.dtype)


class TestOpenDrawer(_Conformance, unittest.TestCase):
    task = "open_drawer"


class TestTurnOnLed(_Conformance, unittest.TestCase):
    task = "turn_on_led"
    obs_mode = "rgbd"  # the image specs too


class TestLiftRedBlockTable(_Conformance, unittest.TestCase):
    task = "lift_red_block_table"


class TestLanguageConditioned(_Conformance, unittest.TestCase):
    task = None  # Desk-v0: the instruction as a string array


def _assert_same_observation(dm_obs, gym_obs):
    assert sorted(dm_obs) == sorted(gym_obs)
    for key, value in gym_obs.items():
        if key == "instruction":
            assert dm_obs[key].item() == value
        else:
            assert dm_obs[key].dtype == value.dtype and np.array_equal(dm_obs[key], value), key


@pytest.mark.parametrize("task,obs_mode", [("turn_on_led", "rgb"), ("open_drawer", "state")])
def test_same_seed_and_actions_give_the_same_observations_as_gymnasium(task, obs_mode):
    reference = gym.make(nvs_envs.task_env_id(task), obs_mode=obs_mode)
    env = dm.load(task, obs_mode=obs_mode, seed=7)
    gym_obs, _ = reference.reset(seed=7)
    step = env.reset()
    assert list(step.observation) == list(env.observation_spec()) == list(reference.observation_space)
    _assert_same_observation(step.observation, gym_obs)
    gym_data, dm_data = reference.unwrapped.sim.data, env.physics.data
    assert np.array_equal(dm_data.actuator_force, gym_data.actuator_force)  # the reset leaves actuation on
    expert = make_expert(task, reference.unwrapped)
    for n in range(1, 200):
        action = expert.act()
        gym_obs, reward, terminated, truncated, _ = reference.step(action)
        step = env.step(action)
        _assert_same_observation(step.observation, gym_obs)
        assert np.array_equal(dm_data.qpos, gym_data.qpos) and np.array_equal(dm_data.qvel, gym_data.qvel)
        assert step.reward == reward
        if terminated:
            break
        assert step.mid() and step.discount == 1.0
    assert terminated and reward == 1.0 and not truncated, f"the expert did not succeed in {n} steps"
    assert step.last() and step.discount == 0.0  # success terminates
    assert env.step(np.zeros(7, np.float32)).first()


def test_the_step_limit_truncates_with_discount_one_at_30_hz():
    env = dm.load("open_drawer", obs_mode="state", seed=1)
    assert env.control_timestep() == pytest.approx(1 / CONTROL_HZ, abs=1e-15)
    step = env.reset()
    hold = np.zeros(7, np.float32)
    for _ in range(EP_LEN - 1):
        step = env.step(hold)
        assert step.mid()
    assert env.physics.time() == pytest.approx((EP_LEN - 1) / CONTROL_HZ)
    step = env.step(hold)
    assert step.last() and step.discount == 1.0 and step.reward == 0.0


def test_the_physics_is_the_gymnasium_envs_own_model_and_data():
    env = dm.load("turn_on_lightbulb", obs_mode="state", seed=0)
    sim = env.task.env.sim
    assert env.physics.model.ptr is sim.model and env.physics.data.ptr is sim.data
    assert env.physics.model.cam(0).name == sim.model.cam(0).name


def test_dm_control_viewer_runtime_runs_an_episode():
    env = dm.load("turn_on_led", obs_mode="state", seed=0, max_steps=3)
    actions = []

    def policy(time_step: dm_env.TimeStep) -> np.ndarray:
        actions.append(time_step.step_type)
        return np.zeros(7, np.float32)

    viewer = runtime.Runtime(env, policy)
    while viewer.state != runtime.State.STOPPED:
        viewer.tick(time_elapsed=1.0, paused=False)
    assert actions == [dm_env.StepType.FIRST, dm_env.StepType.MID, dm_env.StepType.MID]
    assert env.physics.time() == pytest.approx(3 / CONTROL_HZ)


def test_load_rejects_a_non_positive_step_limit():
    with pytest.raises(ValueError, match="max_steps"):
        dm.load("open_drawer", obs_mode="state", max_steps=0)


def test_the_physics_refuses_to_step_less_than_one_substep():
    env = dm.load("open_drawer", obs_mode="state", seed=0)
    env.reset()
    with pytest.raises(ValueError, match="substeps"):
        env.physics.step(0)


def test_dm_controls_own_rendering_of_the_cameras_shows_the_observed_pictures():
    env = dm.load("open_drawer", obs_mode="rgb", seed=0)
    obs = env.reset().observation
    for key, cam in (("rgb_static", STATIC), ("rgb_gripper", GRIPPER)):
        image = env.physics.render(cam.height, cam.width, camera_id=cam.name)
        assert np.abs(image.astype(int) - obs[key]).mean() < 2.0, key  # the desk draws group by group
    env.close()
