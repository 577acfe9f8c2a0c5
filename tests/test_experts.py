"""Scripted experts: one per task, read-only, successful, usable as an evaluation agent."""

from __future__ import annotations

import numpy as np
import pytest

from nvs_envs import EP_LEN
from nvs_envs.envs.desk_env import DeskEnv
from nvs_envs.experts import DeskView, ExpertAgent, ExpertConfig, make_expert
from nvs_envs.tasks import TASK_NAMES, eval_phrasing, train_phrasings


def _run(env: DeskEnv, task: str, seed: int, config: ExpertConfig = ExpertConfig()) -> tuple[bool, list[np.ndarray]]:
    env.reset(seed=seed)
    expert = make_expert(task, env, np.random.default_rng(seed), config)
    actions = []
    for _ in range(EP_LEN):
        action = expert.act()
        actions.append(action)
        *_, info = env.step(action)
        if info["is_success"]:
            return True, actions
    return False, actions


def test_every_task_has_an_expert():
    env = DeskEnv(obs_mode="state")
    env.reset(seed=0)
    for task in TASK_NAMES:
        action = make_expert(task, env, np.random.default_rng(0)).act()
        assert action.shape == (7,) and action.dtype == np.float32
        assert np.all(np.abs(action) <= 1.0)
    with pytest.raises(ValueError, match="unknown task"):
        make_expert("fly_away", env)


def test_expert_never_writes_the_simulation():
    env = DeskEnv(obs_mode="state")
    env.reset(seed=3)
    before = env.get_state()
    expert = make_expert("lift_red_block_table", env, np.random.default_rng(0))
    for _ in range(5):
        expert.act()  # planning and reading only; no env.step
    after = env.get_state()
    np.testing.assert_array_equal(before.physics, after.physics)
    np.testing.assert_array_equal(before.target_pos, after.target_pos)


def test_a_finished_plan_that_did_not_succeed_is_retried(monkeypatch):
    from nvs_envs.experts import expert as expert_module

    calls = []

    def plan(m):  # three distinct moves per attempt
        calls.append(len(calls))
        for k in range(3):
            action = np.zeros(7)
            action[0] = 0.1 * (k + 1)
            yield action

    monkeypatch.setattr(expert_module, "plan_for", lambda task: plan)
    env = DeskEnv(scene="D", obs_mode="state", task="turn_on_led")
    env.reset(seed=0)
    ex = make_expert("turn_on_led", env)
    steps = [ex.act() for _ in range(40)]
    ours = [i for i, a in enumerate(steps) if np.isclose(a[0], [0.1, 0.2, 0.3]).any() and not a[1:6].any()]
    settle, n = expert_module.RETRY_SETTLE, expert_module.MAX_ATTEMPTS
    # the first attempt's moves, then each retry's after the settling hold, then no more plans
    assert ours == [k * (3 + settle) + j for k in range(n) for j in range(3)]
    assert len(calls) == n and ex.attempts == n and ex.done


def test_view_rejects_other_objects():
    with pytest.raises(TypeError, match="DeskSim or a DeskEnv"):
        DeskView(object())


def test_experts_succeed_on_most_tasks_in_scene_d():
    """A regression guard, one start state per task: at most 3 of 34 fail (today 2, on
    seed 0). The issue's target (95 % over 20 starts) is not met yet;
    benchmarks/expert_success.py prints the full table."""
    wins = {}
    for task in TASK_NAMES:
        env = DeskEnv(scene="D", obs_mode="state", task=task)
        wins[task], _ = _run(env, task, seed=0)
    failed = [t for t, ok in wins.items() if not ok]
    assert len(failed) <= 3, f"experts failed on {failed}"


def test_recorded_expert_actions_replay_exactly():
    env = DeskEnv(scene="D", obs_mode="state", task="open_drawer")
    ok, actions = _run(env, "open_drawer", seed=1)
    assert ok
    end = env.unwrapped.sim.scene_obs().copy()
    env.reset(seed=1)
    for a in actions:
        env.step(a)
    np.testing.assert_array_equal(env.unwrapped.sim.scene_obs(), end)


def test_noisy_expert_is_seeded_and_differs_from_the_regular_one():
    env = DeskEnv(scene="D", obs_mode="state", task="turn_on_led")
    noisy = ExpertConfig.noisy(1.0)
    _, a1 = _run(env, "turn_on_led", seed=2, config=noisy)
    _, a2 = _run(env, "turn_on_led", seed=2, config=noisy)
    _, a3 = _run(env, "turn_on_led", seed=2)
    assert len(a1) == len(a2) and all(np.array_equal(x, y) for x, y in zip(a1, a2))
    assert len(a1) != len(a3) or not all(np.array_equal(x, y) for x, y in zip(a1, a3))


def test_config_rejects_bad_values():
    with pytest.raises(ValueError, match="speed"):
        ExpertConfig(speed=0.0)
    with pytest.raises(ValueError, match="action_noise"):
        ExpertConfig(action_noise=-1.0)


def test_expert_agent_reads_the_task_from_any_phrasing():
    env = DeskEnv(scene="D", obs_mode="state")
    env.reset(seed=0, options={"task": "turn_on_led"})
    agent = ExpertAgent(env, seed=0)
    for text in (eval_phrasing("turn_on_led"), train_phrasings("turn_on_led")[0].upper() + "."):
        agent.reset()
        assert agent.act({"instruction": text}).shape == (7,)
    with pytest.raises(ValueError, match="does not know"):
        agent.reset()
        agent.act({"instruction": "make me a sandwich"})
    with pytest.raises(ValueError, match="instruction"):
        agent.act({})


def test_expert_chains_the_first_evaluation_sequences():
    """The expert as the evaluation's reference agent on the first 6 fixed chains of scene D
    (1000-chain figures: nvs-eval --agent expert)."""
    from nvs_envs.evaluation.runner import EvalConfig, evaluate

    results = evaluate(EvalConfig(agent="expert", num_chains=6, scene="D", obs_mode="state"), workers=0,
                       progress=False)
    assert results["avg_len"] >= 4.0, results["avg_len"]


def test_every_task_has_one_plan():
    from nvs_envs.experts.plans import PLANS, plan_for

    assert sorted(PLANS) == sorted(TASK_NAMES)
    with pytest.raises(ValueError, match="valid tasks"):
        plan_for("open_the_fridge")
