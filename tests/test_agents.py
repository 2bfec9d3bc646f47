"""Agents: convergence on a toy task, hits on the real env, every agent on every space."""

import gymnasium as gym
import numpy as np
import pytest

import agents
from benchmarks.spaces import SPACES, FirstThrow, get_space, make_space
from tests.toy import QuadraticThrowEnv


# PoWER as Kober & Peters (no floor, no decay) and with a floored, decaying variance adapted
# from throw 2 (options) both converge here at a stated sigma.
@pytest.mark.parametrize(
    "name,budget,settings",
    [
        ("power", 200, {"sigma": 0.1}),
        ("power", 200, {"sigma": 0.3, "sigma_min": 0.1, "decay": 0.98, "adapt_after": 2}),
        ("cmaes", 250, {"sigma": 0.2}),
    ],
)
def test_episodic_agents_converge_on_a_quadratic(name, budget, settings):
    env = QuadraticThrowEnv(dim=6, tol=0.1)
    hits = []
    for seed in range(3):
        history = agents.make(name, **settings).run(env, budget, seed=seed, target=(1.5, 0.5))
        hits.append(history.throws_to_hit)
        assert history.errors[0] > 0.5  # it had something to learn
    # Stated bound: a 0.1 hit in 6-D (range 4 per axis) from the box centre within the budget.
    assert all(h is not None and h <= budget for h in hits), hits


@pytest.mark.parametrize("name", ["power", "cmaes"])
def test_same_seed_same_history(name):
    env = QuadraticThrowEnv()
    a = agents.make(name).run(env, 30, seed=4, target=(1.2, 0.4))
    b = agents.make(name).run(env, 30, seed=4, target=(1.2, 0.4))
    assert a.errors == b.errors
    c = agents.make(name).run(env, 30, seed=5, target=(1.2, 0.4))
    assert c.errors != a.errors


@pytest.mark.parametrize("space", ["cdmp", "latent"])
def test_power_from_gpr_throw_hits_central_target(space):
    env = make_space(space)
    target = (1.45, 0.6)
    initial = get_space(space).initial(env, FirstThrow("gpr"), target)
    history = agents.make("power").run(env, 40, seed=0, target=target, initial=initial)
    # Stated budget: 40 throws (the GPR throw itself lands within ~5 cm here).
    assert history.throws_to_hit is not None and history.throws_to_hit <= 40


@pytest.mark.parametrize("space", SPACES)
@pytest.mark.parametrize("name", agents.AGENTS)
def test_every_agent_runs_on_every_space(name, space):
    env = make_space(space)
    budget = 3 if name in agents.EPISODIC else 16
    initial = get_space(space).initial(env, FirstThrow(), (1.3, 0.5)) if name in agents.EPISODIC else None
    history = agents.make(name).run(env, budget, seed=0, target=(1.3, 0.5), initial=initial)
    assert 1 <= len(history) <= max(budget, 64)
    assert len(history.actions[0]) == env.action_space.shape[0]  # in the space's own coordinates
    if name not in agents.EPISODIC:
        assert 0.0 <= history.extra["evaluation"]["grid_hit_rate"] <= 1.0


@pytest.mark.parametrize("name", ["ppo", "sac"])
def test_sb3_counts_episodes_in_the_step_based_joint_space(name):
    env = make_space("joint")
    history = agents.make(name, step_based=True, eval_grid=2).run(env, 3, seed=0, target=(1.3, 0.5))
    assert len(history) == 3  # throws = episodes, not steps
    assert all(a.ndim == 2 and a.shape[1] == 7 and len(a) >= 1 for a in history.actions)
    evaluation = history.extra["evaluation"]
    grid = np.array(evaluation["grid_targets"])
    # The grid spans the target entries of the observation, i.e. the target area.
    np.testing.assert_allclose(grid.min(axis=0), [1.0, 0.2], atol=1e-6)
    np.testing.assert_allclose(grid.max(axis=0), [1.9, 1.0], atol=1e-6)
    assert 0.0 <= evaluation["grid_hit_rate"] <= 1.0 and "target_hit" in evaluation


def test_sb3_learns_on_toy_task():
    env = QuadraticThrowEnv(dim=2, tol=0.2)
    history = agents.make("sac").run(env, 400, seed=0, target=(1.5, 0.5))
    random_error = np.mean(history.errors[:50])  # the warm-up throws are random
    assert history.extra["evaluation"]["grid_median_error_m"] < 0.3 * random_error


@pytest.mark.parametrize(("name", "lr"), [("sac", 1e3), ("td3", 1e6)])
def test_sb3_divergence_is_a_named_error_that_keeps_the_training_throws(name, lr):
    # SAC's NaN actor fails inside torch; TD3's NaN networks raise nothing (found afterwards).
    expected = f"{name}'s training diverged.*non-finite.*learning rate"
    with pytest.raises(agents.TrainingDiverged, match=expected) as caught:
        agent = agents.make(name, learning_rate=lr, eval_grid=2, eval_at=(10, 60))
        agent.run(QuadraticThrowEnv(), 60, seed=0)
    history = caught.value.history
    assert history.extra["diverged_after"] == len(history) >= 1
    evaluation = history.extra["evaluation"]
    assert len(evaluation["grid_targets"]) == 4 and evaluation["grid_errors_m"] == [None] * 4
    assert evaluation["grid_hit_rate"] == 0.0 and evaluation["grid_median_error_m"] == float("inf")
    # Every checkpoint has an entry; those the training did not reach landed nowhere.
    assert [e["throws"] for e in history.extra["evaluations"]] == [10, 60]
    assert history.extra["evaluations"][-1]["grid_landed"] == 0


def test_bad_configs():
    with pytest.raises(ValueError, match="unknown agent"):
        agents.make("dqn")
    with pytest.raises(ValueError, match="unknown setting"):
        agents.make("power", sigmaa=0.1)
    with pytest.raises(ValueError, match="sigma must be > 0"):
        agents.make("power", sigma=0.0)
    with pytest.raises(ValueError, match="budget"):
        agents.make("cmaes").run(QuadraticThrowEnv(), 0)
    with pytest.raises(ValueError, match="budget"):
        agents.make("ppo").run(QuadraticThrowEnv(), -5)
    with pytest.raises(ValueError, match="unknown action space"):
        make_space("joints")
    with pytest.raises(ValueError, match="step-based"):
        get_space("joint").initial(make_space("joint"), FirstThrow(), (1.3, 0.5))
    with pytest.raises(ValueError, match="Box action space"):
        agents.make("power").run(gym.make("CartPole-v1"), 5)


def test_ask_tell_outside_gymnasium():
    power = agents.make("power")
    space = gym.spaces.Box(-1.0, 1.0, (3,))
    power.start(space, None, seed=0)
    for _ in range(60):
        x = power.ask()
        power.tell(x, -float(np.linalg.norm(x - 0.3)))
    assert np.linalg.norm(power.mean - 0.3) < 0.15


def test_power_default_adapts_without_a_clip_and_reports_it():
    env = QuadraticThrowEnv(dim=6, tol=0.1)
    default = agents.make("power", sigma=0.1).run(env, 200, seed=0, target=(1.5, 0.5), stop_at_hit=False)
    assert default.best_error < 0.2 * default.errors[0]  # it learns
    assert default.extra["variance_clip_fraction"] == 0.0  # no floor, no decay by default
    floored = agents.make("power", sigma_min=0.5, decay=0.9).run(env, 80, seed=0, target=(1.5, 0.5))
    assert floored.extra["variance_clip_fraction"] > 0.5  # the option's floor is hit and counted


@pytest.mark.parametrize("name", ["power", "cmaes"])
def test_exploration_follows_the_given_scale(name):
    env = QuadraticThrowEnv(dim=4)
    centre = np.zeros(4)
    spread = {}
    for unit in (1e-3, 1e-1):
        h = agents.make(name, sigma=1.0).run(
            env, 12, seed=1, target=(1.2, 0.4), initial=centre, scale=np.full(4, unit), stop_at_hit=False
        )
        spread[unit] = np.std(np.array(h.actions[1:]) - centre)
    assert 30 < spread[1e-1] / spread[1e-3] < 300  # proportional to the scale, not the box
    with pytest.raises(ValueError, match="exploration scale"):
        agents.make(name).run(env, 3, scale=np.zeros(4))
