"""The state policy: its features, its samples (DART labels, previous action, time, phrasings),
its acting (chunks, temporal ensembling), and that it learns a task from expert demonstrations."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
from agents_fakes import FakeLanguage  # noqa: E402

from nvs_agents.agent import load_agent  # noqa: E402
from nvs_agents.models import make_model  # noqa: E402
from nvs_agents.models.state import (  # noqa: E402
    BLOCK_FEATURES, STATE_FEATURES, block_features, block_progress, command_lag, state_features, target_pose,
)
from nvs_agents.training.state_data import StateDataset  # noqa: E402
from nvs_agents.training.trainer import train  # noqa: E402
from nvs_envs.data import open_dataset  # noqa: E402
from nvs_envs.data.collector import CollectConfig, collect  # noqa: E402
from nvs_envs.evaluation.tasks_eval import TaskEvalConfig, evaluate_tasks  # noqa: E402
from nvs_envs.tasks.language import train_phrasings  # noqa: E402

torch.set_num_threads(1)


def test_angles_enter_as_sine_and_cosine():
    robot, scene = np.zeros(15), np.zeros(24)
    a, b = robot.copy(), scene.copy()
    a[5], b[11] = np.pi - 1e-6, np.pi - 1e-6  # the TCP's and the red block's yaw just below +pi ...
    c, d = robot.copy(), scene.copy()
    c[5], d[11] = -np.pi + 1e-6, -np.pi + 1e-6  # ... and just above -pi: the same orientation
    fa, fc = state_features(a, b), state_features(c, d)
    assert fa.shape == (STATE_FEATURES,) and torch.allclose(fa, fc, atol=1e-5)
    assert not torch.allclose(state_features(robot, scene), fa, atol=0.5)


def test_block_features_are_where_each_block_is_from_the_hand():
    rng = np.random.default_rng(0)
    robot, scene = rng.normal(size=15), rng.normal(size=24)
    moved_robot, moved_scene = robot.copy(), scene.copy()
    moved_robot[:3] += [0.1, -0.2, 0.05]  # hand and blocks shifted together ...
    for i in range(3):
        moved_scene[6 + 6 * i:9 + 6 * i] += [0.1, -0.2, 0.05]
    moved_robot[5] += 0.3  # ... and turned together about z
    moved_scene[[11, 17, 23]] += 0.3
    f, g = block_features(robot, scene), block_features(moved_robot, moved_scene)
    assert f.shape == (BLOCK_FEATURES,) and torch.allclose(f, g, atol=1e-5)
    np.testing.assert_allclose(f[:3].numpy(), scene[6:9] - robot[:3], atol=1e-6)  # the red block's offset
    moved_scene[6] += 0.01  # one block moved alone: its offset changes by as much
    np.testing.assert_allclose((block_features(moved_robot, moved_scene) - g)[:3].numpy(), [0.01, 0, 0], atol=1e-6)


def test_block_progress_is_how_far_each_block_moved_and_turned_since_the_instruction():
    rng = np.random.default_rng(0)
    start = rng.normal(size=24)
    assert torch.allclose(block_progress(start, start), torch.tensor([0.0] * 9 + [0.0] * 3 + [1.0] * 3))
    now = start.copy()
    now[6:9] += [0.12, -0.03, 0.0]  # the red block pushed 12 cm along +x ...
    now[17] += np.pi / 2  # ... and the blue one turned a quarter about z
    f = block_progress(now, start)
    assert f.shape == (BLOCK_FEATURES,)
    np.testing.assert_allclose(f[:9].numpy(), [0.12, -0.03, 0, 0, 0, 0, 0, 0, 0], atol=1e-6)
    np.testing.assert_allclose(f[9:].numpy(), [0, 1, 0, 1, 0, 1], atol=1e-6)  # (sin, sin, sin, cos, cos, cos)
    wrapped = now.copy()
    wrapped[17] -= 2 * np.pi  # the same turn written past -pi
    assert torch.allclose(block_progress(wrapped, start), f, atol=1e-5)


def test_blocks_from_target_places_the_blocks_from_where_the_actions_take_the_hand(led_data):
    robot, scene = np.zeros(15, np.float32), np.zeros(24, np.float32)
    scene[6:9] = [0.1, 0.0, 0.0]  # the red block 10 cm ahead of the hand in x
    lag = np.array([2.5, 0, 0, 0, 0, 0.4], np.float32)  # the target 5 cm ahead, turned 0.02 rad further
    np.testing.assert_allclose(target_pose(robot, lag)[:6].numpy(), [0.05, 0, 0, 0, 0, 0.02], atol=1e-6)
    f = block_features(target_pose(robot, lag), scene)
    np.testing.assert_allclose(f[:3].numpy(), [0.05, 0, 0], atol=1e-6)  # 5 cm from the target
    with open_dataset(led_data) as store:
        data = StateDataset(store, FakeLanguage().encode, chunk=4)
        batch = {k: torch.as_tensor(v[:64]) for k, v in data.all_inputs().items()}
    on = make_model("state", relative_blocks=True, blocks_from_target=True)
    off = make_model("state", relative_blocks=True)
    moved = {**batch, "lag": batch["lag"] + 1.0}  # the same states, the target 2 cm further along each axis
    blocks = slice(STATE_FEATURES, STATE_FEATURES + BLOCK_FEATURES)
    assert torch.equal(off.inputs(moved)[:, blocks], off.inputs(batch)[:, blocks])
    np.testing.assert_allclose((on.inputs(batch) - on.inputs(moved))[:, blocks][:, :9].numpy(), 0.02, atol=1e-6)
    with pytest.raises(ValueError, match="relative_blocks"):
        make_model("state", blocks_from_target=True)


def test_the_command_lag_is_how_far_the_controllers_target_leads_the_hand():
    from nvs_envs.envs.desk_env import DeskEnv
    from nvs_envs.experts import make_expert

    env = DeskEnv(scene="D", obs_mode="state", task="open_drawer")
    obs, _ = env.reset(seed=0)
    expert = make_expert("open_drawer", env, np.random.default_rng(0))
    start, commanded, leads = obs["robot_obs"][:6].copy(), np.zeros(6), []
    for _ in range(40):
        action = expert.act()
        obs, *_ = env.step(action)
        commanded += np.clip(action[:6], -1, 1)
        controller = env.sim.controller
        lead = (controller.target_pos - obs["robot_obs"][:3]) / controller.config.pos_step
        lag = command_lag(commanded, obs["robot_obs"][:6], start)
        np.testing.assert_allclose(lag[:3], lead, atol=1e-3)
        leads.append(np.abs(lead).max())
    assert max(leads) > 0.2  # in a fast move the target runs about a centimetre ahead of the hand


@pytest.fixture(scope="module")
def led_data(tmp_path_factory):
    """Noisy expert demonstrations of the two LED tasks, state only, with clean actions: 24 a task
    (about 1,600 steps); from 12 the policy below often comes down beside the button and stays."""
    path = tmp_path_factory.mktemp("state") / "led.h5"
    config = CollectConfig(scenes=("D",), seed=0, tasks=("turn_on_led", "turn_off_led"), tasks_per_episode=2,
                           cycle_tasks=True, images=False, expert={"action_noise": 0.05})
    collect(config, path, per_task=24, progress=False)
    return path


def test_samples_hold_the_clean_labels_the_previous_action_and_the_time(led_data):
    with open_dataset(led_data) as store:
        data = StateDataset(store, FakeLanguage().encode, chunk=4)
        clean, executed = store.read("clean_actions", 0, store.n_frames), store.read("rel_actions", 0, store.n_frames)
        first = store.annotations[0]
        rows = np.flatnonzero(data.index == first.start + 2)
        assert len(rows) == 1 and data.t[rows[0]] == 2
        np.testing.assert_array_equal(data.prev_action[rows[0]], executed[first.start + 1])
        np.testing.assert_array_equal(data.targets[rows[0]], clean[first.start + 2:first.start + 6])
        first_scene = store.read("scene_obs", first.start, first.start + 1)[0]
        np.testing.assert_array_equal(data.start_scene[rows[0]], first_scene)  # the scene when the instruction came
        start = np.flatnonzero(data.index == first.start)[0]
        assert data.t[start] == 0 and not data.prev_action[start].any()  # an instruction starts afresh
        last = np.flatnonzero(data.index == first.stop - 1)[0]
        assert data.mask[last].tolist() == [True, False, False, False]  # nothing past the annotation
    assert not np.array_equal(clean, executed)  # the DART noise is off the labels


def test_each_sample_draws_its_phrasing_from_all_of_its_tasks_paraphrases(tmp_path):
    from agents_fakes import make_store

    lang = FakeLanguage()
    store, _ = make_store(tmp_path / "play.h5", n_episodes=2, length=20)  # each annotation: its first paraphrase
    tasks = {a.task for a in store.annotations}

    def phrasings(dataset: StateDataset) -> set[tuple[float, ...]]:
        return {tuple(np.round(v, 5)) for v in dataset.sample(np.random.default_rng(0), 256)["lang"]}

    def embedded(texts) -> set[tuple[float, ...]]:
        return {tuple(np.round(v, 5)) for v in lang.encode(list(texts))}

    drawn = phrasings(StateDataset(store, lang.encode, chunk=4, label="executed"))
    assert drawn == embedded(p for t in tasks for p in train_phrasings(t))
    own = phrasings(StateDataset(store, lang.encode, chunk=4, label="executed", resample_phrasing=False))
    assert own == embedded(train_phrasings(t)[0] for t in tasks)


@pytest.mark.slow
def test_the_state_policy_learns_the_led_tasks_from_demonstrations(led_data, tmp_path):
    ckpt = train(led_data, "state", "cpu", seed=0, out=tmp_path / "run", progress=False,
                 preset_overrides={"steps": 1500, "ckpt_every": 1500, "log_every": 100})
    config = TaskEvalConfig(agent=str(ckpt), starts=5, tasks=("turn_on_led", "turn_off_led"), seed=1)
    results = evaluate_tasks(config, None, workers=0, progress=False)
    assert results["mean_rate"] >= 0.8, results["per_task"]
    payload = torch.load(ckpt, weights_only=True)
    assert payload["config"]["label"] == "clean" and payload["versions"]["torch"] == torch.__version__


def test_acting_ensembles_the_chunks_and_restarts_with_each_instruction(led_data, tmp_path):
    from nvs_envs.envs.desk_env import DeskEnv

    ckpt = train(led_data, "state", "smoke", seed=0, out=tmp_path / "run", progress=False, language=FakeLanguage())
    env = DeskEnv(scene="D", obs_mode="state")
    agent = load_agent(ckpt, env, language=FakeLanguage())
    obs, _ = env.reset(seed=0)
    for _ in range(12):
        action = agent.act(obs)
        assert action.shape == (7,) and np.abs(action).max() <= 1.0 and action[6] in (-1.0, 1.0)
        obs, *_ = env.step(action)
    assert agent.memory["chunk_step"] == 12 and len(agent.memory["chunks"]) == make_model("state").config.chunk
    agent.reset()
    agent.act(obs)
    assert agent.memory["chunk_step"] == 1 and len(agent.memory["chunks"]) == 1


def test_film_lets_the_instruction_gate_the_hidden_features_and_survives_a_checkpoint(led_data, tmp_path):
    ckpt = train(led_data, "state", "smoke", seed=0, out=tmp_path / "run", progress=False, language=FakeLanguage(),
                 model_overrides={"film": True})
    model = load_agent(ckpt, language=FakeLanguage()).model
    assert model.config.film
    inputs = torch.randn(5, model.in_dim)
    on, off = torch.randn(1, 384).expand(5, -1), torch.randn(1, 384).expand(5, -1)
    with torch.no_grad():
        film = model.predict_chunk(inputs, on)
        assert torch.equal(film, model.predict_chunk(inputs, on))  # the agent's model acts without dropout
        assert not torch.allclose(film, model.predict_chunk(inputs, off))
        for f in model.film:  # without its gates the same weights predict otherwise: training moved them
            f.weight.zero_()
            f.bias.zero_()
        assert not torch.allclose(film, model.predict_chunk(inputs, on))
    assert make_model("state").config.film is False


def test_the_agent_gives_block_progress_from_the_scene_at_the_instruction(led_data, tmp_path):
    from nvs_envs.envs.desk_env import DeskEnv

    ckpt = train(led_data, "state", "smoke", seed=0, out=tmp_path / "run", progress=False, language=FakeLanguage(),
                 model_overrides={"block_progress": True})
    env = DeskEnv(scene="D", obs_mode="state")
    agent = load_agent(ckpt, env, language=FakeLanguage())
    model = agent.model
    assert model.step_input_keys()[-1] == "start_scene" and make_model("state").config.block_progress is False
    seen = []
    features = model.step_features
    model.step_features = lambda frame: seen.append({k: v.clone() for k, v in frame.items()}) or features(frame)
    obs, _ = env.reset(seed=0)
    agent.act(obs)
    pushed = {**obs, "scene_obs": obs["scene_obs"] + np.eye(24, dtype=np.float32)[6] * 0.05}  # red block +5 cm in x
    agent.act(pushed)
    np.testing.assert_array_equal(seen[1]["start_scene"][0].numpy(), obs["scene_obs"])
    np.testing.assert_allclose(block_progress(seen[1]["scene_obs"], seen[1]["start_scene"])[0, :3].numpy(),
                               [0.05, 0, 0], atol=1e-6)
    agent.reset()  # a new instruction starts from the scene it finds
    agent.act(pushed)
    np.testing.assert_array_equal(seen[2]["start_scene"][0].numpy(), pushed["scene_obs"])
    with pytest.raises(ValueError, match="scene_obs"):
        agent.act({k: v for k, v in obs.items() if k != "scene_obs"})


def test_lag_dropout_trains_a_share_of_the_samples_as_if_the_hand_had_no_lag(led_data):
    with open_dataset(led_data) as store:
        data = StateDataset(store, FakeLanguage().encode, chunk=10)
    raw = data.sample(np.random.default_rng(0), 64)
    batch = {k: torch.as_tensor(np.asarray(v)) for k, v in raw.items()}
    assert batch["lag"].abs().sum() > 0
    no_lag = {**batch, "lag": torch.zeros_like(batch["lag"])}

    def loss(dropout, b, seed=0):
        torch.manual_seed(0)
        model = make_model("state", lag_dropout=dropout).eval()  # eval: no feature dropout, the same weights
        with torch.no_grad():
            return float(model.loss(b, torch.Generator().manual_seed(seed))["loss"])

    assert loss(1.0, batch) == loss(0.0, no_lag)
    assert loss(0.0, batch) != loss(0.0, no_lag)
    half = [loss(0.5, batch, seed) for seed in range(3)]
    assert len(set(half)) > 1 and loss(0.0, batch) not in half and loss(0.0, no_lag) not in half
    with pytest.raises(ValueError, match="lag_dropout"):
        make_model("state", lag_dropout=1.5)


def test_drop_idle_leaves_out_the_steps_where_the_expert_holds_still(led_data, tmp_path):
    from agents_fakes import make_store

    with open_dataset(led_data) as store:
        every = StateDataset(store, FakeLanguage().encode, chunk=4)
        active = StateDataset(store, FakeLanguage().encode, chunk=4, drop_idle=True)
    idle = (np.abs(every.targets[:, 0, :6]).max(-1) == 0) & \
        (np.sign(every.targets[:, 0, 6]) == np.sign(every.robot_obs[:, 14]))
    assert idle.any() and active.n_idle == idle.sum() and active.n_frames == every.n_frames - idle.sum()
    np.testing.assert_array_equal(active.index, every.index[~idle])  # the rest are the same samples ...
    np.testing.assert_array_equal(active.targets, every.targets[~idle])  # ... with their labels unchanged
    np.testing.assert_array_equal(active.lag, every.lag[~idle])
    assert (np.abs(active.targets[:, 1:, :6]).max(-1) == 0).any()  # idle steps stay in the later labels
    grip_changes = (np.abs(every.targets[:, 0, :6]).max(-1) == 0) & ~idle
    assert grip_changes.any() and np.isin(every.index[grip_changes], active.index).all()
    with open_dataset(led_data) as store:  # with a threshold the noise corrections at a move's end go too
        looser = StateDataset(store, FakeLanguage().encode, chunk=4, drop_idle=True, idle_action=0.15)
    small = (np.abs(every.targets[:, 0, :6]).max(-1) <= 0.15) & \
        (np.sign(every.targets[:, 0, 6]) == np.sign(every.robot_obs[:, 14]))
    assert small.sum() > idle.sum() and looser.n_frames == every.n_frames - small.sum()
    np.testing.assert_array_equal(looser.index, every.index[~small])
    with pytest.raises(ValueError, match="idle_action"):
        make_model("state", idle_action=1.5)
    store, _ = make_store(tmp_path / "play.h5", n_episodes=1, length=20, clean=False)
    with pytest.raises(ValueError, match="drop_idle"):
        StateDataset(store, FakeLanguage().encode, chunk=4, label="executed", drop_idle=True)


def test_training_on_clean_labels_needs_them_in_the_dataset(tmp_path):
    from agents_fakes import make_store

    store, _ = make_store(tmp_path / "play.h5", n_episodes=1, length=20, clean=False)
    with pytest.raises(ValueError, match="no clean_actions"):
        train(store, "state", "smoke", out=tmp_path / "a", language=FakeLanguage(), progress=False)
    with pytest.raises(ValueError, match="no clean_actions"):
        train(store, "nvspolicy", "smoke", out=tmp_path / "c", language=FakeLanguage(), progress=False)
    with pytest.raises(ValueError, match="drop_idle=false"):  # it finds idle steps in the clean labels
        train(store, "state", "smoke", out=tmp_path / "d", language=FakeLanguage(), progress=False,
              model_overrides={"label": "executed", "drop_idle": True})
    ckpt = train(store, "state", "smoke", out=tmp_path / "b", language=FakeLanguage(), progress=False,
                 model_overrides={"label": "executed"})
    assert ckpt.exists()


def test_a_shipped_policy_leads_in_before_the_expert_and_the_file_names_its_weights(tmp_path):
    import hashlib

    from nvs_envs.evaluation.agents import pretrained_path

    config = CollectConfig(scenes=("D",), seed=0, tasks=("turn_on_led", "turn_off_led"), tasks_per_episode=2,
                           images=False, lead_in="pretrained:state", lead_in_steps=30)
    summary = collect(config, tmp_path / "rec.h5", episodes=2, progress=False)
    with open_dataset(tmp_path / "rec.h5") as ds:
        digest = hashlib.sha256(pretrained_path("pretrained:state").read_bytes()).hexdigest()
        assert ds.config["lead_in"] == "pretrained:state" and ds.config["lead_in_sha256"] == digest
        starts = [a.start - ds.episode_of(a.start).start for a in ds.annotations]
    assert summary.successes == 4 and len(starts) <= 4 and max(starts) > 0
    reads_images = CollectConfig(**{**config.__dict__, "lead_in": "pretrained:nvspolicy"})
    with pytest.raises(ValueError, match="reads camera images"):
        collect(reads_images, tmp_path / "x.h5", episodes=1, progress=False)
