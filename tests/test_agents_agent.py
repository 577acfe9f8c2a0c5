"""nvs_agents agents: load a trained checkpoint, act in the env, rolling buffer, w/o PD's own synthesis."""

from __future__ import annotations


import numpy as np
import pytest

torch = pytest.importorskip("torch")
import gymnasium as gym  # noqa: E402
from agents_fakes import FakeLanguage, make_store  # noqa: E402

import nvs_envs  # noqa: E402,F401 - registers the env ids
from nvs_agents.agent import PolicyAgent, load_agent  # noqa: E402
from nvs_agents.models import make_model  # noqa: E402
from nvs_agents.training.checkpoint import CheckpointError  # noqa: E402
from nvs_agents.training.data import Stats  # noqa: E402
from nvs_agents.training.trainer import train  # noqa: E402
from nvs_envs.nvs import NovelViewObservation  # noqa: E402

torch.set_num_threads(1)
STATS = Stats(*(np.zeros(7),) * 4, np.zeros(15), np.ones(15))


@pytest.fixture(scope="module")
def env():
    e = gym.make("nvs_envs/Desk-v0", scene="D")
    yield e
    e.close()


def _run(agent, env, steps, seed=0):
    obs, _ = env.reset(seed=seed)
    agent.reset()
    actions = []
    for _ in range(steps):
        a = agent.act(obs)
        assert a.shape == (7,) and a.dtype == np.float32 and np.all(np.abs(a) <= 1.0)
        actions.append(a)
        obs, *_ = env.step(a)
    return np.stack(actions)


def test_trained_checkpoint_acts_in_the_env(tmp_path, env):
    store, _ = make_store(tmp_path / "play.h5", n_episodes=1, length=20)
    ckpt = train(store, "nvspolicy", "smoke", out=tmp_path / "run", language=FakeLanguage(), progress=False,
                 preset_overrides={"steps": 4, "vae_steps": 2, "n_pairs": 4, "log_every": 2},
                 model_overrides={"ffn": 256})
    agent = load_agent(ckpt, env, language=FakeLanguage())
    first = _run(agent, env, 20)
    assert len(agent.history) == 15, "the rolling buffer keeps T = 15 frames"
    again = _run(agent, env, 20)
    np.testing.assert_array_equal(first, again)  # reset() clears the buffer: same episode, same actions
    with pytest.raises(CheckpointError):
        load_agent(tmp_path / "play.h5", env, language=FakeLanguage())


def test_instruction_change_restarts_the_buffer(env):
    torch.manual_seed(0)
    agent = PolicyAgent(make_model("nvspolicy", ffn=256), STATS, FakeLanguage(), env)
    obs, _ = env.reset(seed=1)
    for _ in range(3):
        agent.act(obs)
    assert len(agent.history) == 3
    agent.act({**obs, "instruction": "open the drawer"})
    assert len(agent.history) == 1
    with pytest.raises(ValueError, match="instruction"):
        agent.act({k: v for k, v in obs.items() if k != "instruction"})


def test_no_pd_synthesizes_when_the_env_is_not_wrapped(env):
    torch.manual_seed(0)
    model = make_model("nvspolicy_no_pd", ffn=256)
    agent = PolicyAgent(model, STATS, FakeLanguage(), env, seed=2)  # the stream a wrapper gets from reset(seed=2)
    own = _run(agent, env, 4, seed=2)
    wrapped = NovelViewObservation(env, backend="warp")
    via_wrapper = _run(PolicyAgent(model, STATS, FakeLanguage(), None), wrapped, 4, seed=2)
    np.testing.assert_allclose(own, via_wrapper, atol=1e-5)
    blind = PolicyAgent(model, STATS, FakeLanguage(), None)
    obs, _ = env.reset(seed=2)
    with pytest.raises(ValueError, match="NovelViewObservation"):
        blind.act(obs)


def test_no_pd_synthesizes_with_the_backend_of_its_config_or_the_one_given(env):
    torch.manual_seed(0)
    model = make_model("nvspolicy_no_pd", ffn=256, novel_backend="fused")
    agent = PolicyAgent(model, STATS, FakeLanguage(), env, seed=2)
    own = _run(agent, env, 3, seed=2)
    via_wrapper = _run(PolicyAgent(model, STATS, FakeLanguage(), None),
                       NovelViewObservation(env, backend="fused"), 3, seed=2)
    np.testing.assert_allclose(own, via_wrapper, atol=1e-5)
    fused_agent = PolicyAgent(model, STATS, FakeLanguage(), env, seed=2)
    warp_agent = PolicyAgent(model, STATS, FakeLanguage(), env, seed=2, novel_backend="warp")
    assert fused_agent.novel_backend == "fused" and warp_agent.novel_backend == "warp"
    obs, _ = env.reset(seed=2)
    fused_view, warp_view = (a.novel_view.observation(obs)["rgb_novel"] for a in (fused_agent, warp_agent))
    assert not np.array_equal(fused_view, warp_view)  # the same viewpoint stream, another synthesis
    with pytest.raises(ValueError, match="novel_backend"):
        make_model("nvspolicy_no_pd", novel_backend="")


def test_hulc_replans_and_the_student_acts(env):
    torch.manual_seed(0)
    model = make_model("hulc", replan_every=5, window=8)
    agent = PolicyAgent(model, STATS, FakeLanguage(), env)
    _run(agent, env, 7)
    assert agent.memory["steps"] == 7 and agent.memory["plan"].shape == (1, 32, 32)
    student = PolicyAgent(make_model("nvspolicy"), STATS, FakeLanguage(), env)
    obs, _ = env.reset(seed=0)
    actions = [student.act(obs) for _ in range(3)]  # its speed is measured by benchmarks/agents_latency.py
    assert all(a.shape == (7,) and np.isfinite(a).all() for a in actions)


def _streams(env, n_streams=3, steps=18):
    """Observation streams of the env under fixed actions; stream 1 changes its instruction at step 8."""
    streams = []
    for i in range(n_streams):
        obs, _ = env.reset(seed=10 + i)
        stream = []
        for t in range(steps):
            stream.append(dict(obs, instruction="open the drawer") if i == 1 and t >= 8 else obs)
            obs, *_ = env.step(np.array([0.3, -0.2, 0.1, 0.0, 0.0, 0.2, 1.0 if t % 6 < 3 else -1.0]))
        streams.append(stream)
    return streams


STEPS_ON = {"previous_action": True, "command_lag": True}  # the agent tracks what it sent


@pytest.mark.parametrize("variant,overrides", [("nvspolicy", {"ffn": 256}),
                                               ("nvspolicy", {"ffn": 256, "chunk": 4, **STEPS_ON}),
                                               ("nvspolicy", {"ffn": 256, "estimator_semantic": True}),
                                               ("gcbc", STEPS_ON), ("hulc", {"replan_every": 5, "window": 8}),
                                               ("state", {})])
def test_batched_agent_matches_one_agent_per_env(env, variant, overrides):
    torch.manual_seed(0)
    model = make_model(variant, **overrides)
    streams = _streams(env)
    alone = []
    for i, stream in enumerate(streams):
        agent = PolicyAgent(model, STATS, FakeLanguage(), env, seed=i)
        agent.reset()
        alone.append(np.stack([agent.act(o) for o in stream]))
    batched = PolicyAgent(model, STATS, FakeLanguage(), env).batched([env] * 3)
    got = [[] for _ in streams]
    late = 5  # slot 2 starts late, so the slots' histories differ in length and in what acts beside them
    for slot in range(3):
        batched.seed(slot, slot)
        batched.reset(slot)
    for t in range(len(streams[0]) + late):
        slots = [s for s in range(3) if (t - late if s == 2 else t) in range(len(streams[s]))]
        actions = batched.act_batch(slots, [streams[s][t - late if s == 2 else t] for s in slots])
        for s, a in zip(slots, actions):
            assert isinstance(a, np.ndarray) and a.shape == (7,) and a.dtype == np.float32
            got[s].append(a)
    for s in range(3):
        np.testing.assert_allclose(np.stack(got[s]), alone[s], atol=1e-5, err_msg=f"{variant} slot {s}")


def test_a_bad_observation_fails_only_its_own_slot(env):
    model = make_model("gcbc")
    obs, _ = env.reset(seed=0)
    batched = PolicyAgent(model, STATS, FakeLanguage(), env).batched([env, env])
    for slot in range(2):
        batched.reset(slot)
    bad = {k: v for k, v in obs.items() if k != "rgb_gripper"}
    good, failed = batched.act_batch([0, 1], [obs, bad])
    assert isinstance(failed, ValueError) and "rgb_gripper" in str(failed)
    np.testing.assert_allclose(good, PolicyAgent(model, STATS, FakeLanguage(), env).act(obs), atol=1e-5)


class _Recorder(torch.nn.Module):
    """A stand-in model reading every step input: it records the frames it gets and sends a script."""

    name, context, uses_state, uses_latents = "recorder", 1, False, False

    def __init__(self, script):
        super().__init__()
        self.script, self.frames, self.config = script, [], None

    def inference_keys(self):
        return ()

    def image_sizes(self):
        return {}

    def step_input_keys(self):
        return ("robot_obs", "prev_action", "lag", "t")

    def step_features(self, frame):
        self.frames.append({k: v[0].numpy().copy() for k, v in frame.items()})
        return torch.zeros(1, 1)

    def act_batch(self, history, lang, memories):
        return torch.from_numpy(self.script[len(self.frames) - 1])[None]


def test_the_agent_gives_the_step_inputs_that_training_windows_carry(tmp_path):
    from agents_fakes import scripted_actions

    from nvs_agents.training.data import WindowDataset

    store, _ = make_store(tmp_path / "play.h5", n_episodes=1, length=25)
    data = WindowDataset(store, (), {}, 1, FakeLanguage().encode, progress=False)
    expected = data.step_inputs(np.arange(25)[None], np.array([0]))
    script = scripted_actions(25, phase=0.0)
    np.testing.assert_array_equal(data.executed, script)  # the recording sent the script
    env = gym.make("nvs_envs/Desk-v0", scene="D")
    model = _Recorder(script)
    agent = PolicyAgent(model, STATS, FakeLanguage(), env)
    obs, _ = env.reset(seed=0)  # the episode's seed in record_episodes
    agent.reset()
    for t in range(25):
        np.testing.assert_array_equal(agent.act(obs), script[t])
        obs, *_ = env.step(script[t])
    env.close()
    for key in ("robot_obs", "prev_action", "lag", "t"):
        got = np.stack([f[key] for f in model.frames])
        np.testing.assert_allclose(got, expected[key][0], atol=1e-5, err_msg=key)
    assert expected["lag"][0, 5:].any() and not expected["prev_action"][0, 0].any()
