"""The contextual trust-region agent (trpl): its projection, convergence to a known optimum
across contexts, the trust region on every update, determinism, and a run on the real env."""

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.trpl import TRPL, TRPLConfig
from tests.toy import LinearContextEnv

torch = pytest.importorskip("torch")

# A fast setting for the toy task: 16 updates of 16 throws, 10 gradient steps each.
TOY = {"batch_size": 16, "epochs": 10, "mean_bound": 0.5, "cov_bound": 0.05}
BUDGET = 256
DIM = 2


def kl_parts_np(mean, chol, mean_old, chol_old):
    """KL(new || old) of two Gaussians, split into its mean and covariance parts (numpy, written
    from the textbook formula independently of the agent's torch code)."""
    d = len(mean)
    cov, cov_old = chol @ chol.T, chol_old @ chol_old.T
    prec_old = np.linalg.inv(cov_old)
    diff = mean - mean_old
    kl_mean = 0.5 * diff @ prec_old @ diff
    kl_cov = 0.5 * (np.trace(prec_old @ cov) - d + np.linalg.slogdet(cov_old)[1] - np.linalg.slogdet(cov)[1])
    return kl_mean, kl_cov


def assert_trust_region(records, mean_bound, cov_bound, rtol=1e-6):
    """Every gradient step's projected policy and every update's new policy (the network the
    agent throws with next) lie within both bounds of the old policy, at every batch context."""
    steps = [r for r in records if r["kind"] == "step"]
    updates = [r for r in records if r["kind"] == "update"]
    assert steps and updates
    for r, new in [(r, "projected") for r in steps] + [(r, "new") for r in updates]:
        for i in range(len(r["contexts"])):
            kl_mean, kl_cov = kl_parts_np(r[new][0][i], r[new][1][i], r["old"][0][i], r["old"][1][i])
            assert kl_mean <= mean_bound * (1 + rtol) + 1e-12, (new, i, kl_mean)
            assert kl_cov <= cov_bound * (1 + rtol) + 1e-12, (new, i, kl_cov)


class NoContext(LinearContextEnv):
    def __init__(self) -> None:
        super().__init__()
        self.observation_space = gym.spaces.Discrete(3)


def toy_run(seed=0, **settings):
    records = []
    config = TRPLConfig(**{**TOY, **settings})
    history = TRPL(config, on_update=records.append).run(
        LinearContextEnv(DIM), BUDGET, seed=seed, initial=np.zeros(DIM), scale=np.ones(DIM)
    )
    return history, records


@pytest.fixture(scope="module")
def trained():
    return toy_run()


def test_converges_to_the_known_optimum_across_contexts(trained):
    history, _ = trained
    # The toy's error is the distance of the mean action to the optimum a*(c) = W c + b.
    errors = np.array(history.extra["evaluation"]["grid_errors_m"], dtype=float)
    env = LinearContextEnv(DIM)
    optima = np.array([env.optimum(t) for t in history.extra["evaluation"]["grid_targets"]])
    untrained = np.linalg.norm(optima, axis=1)  # the untrained mean action is 0 everywhere
    best_constant = np.linalg.norm(optima - np.median(optima, axis=0), axis=1)
    # Stated bound: a grid median error of 0.35 after 256 throws; neither the untrained policy
    # (1.03) nor any action that ignores the context (the best constant: 0.84) meets it.
    assert np.median(untrained) > 0.35 and np.median(best_constant) > 0.35
    assert np.median(errors) < 0.35, np.median(errors)
    assert np.mean(history.errors[-32:]) < 0.5 * np.mean(history.errors[:32])  # training throws too


def test_trust_region_holds_on_every_update(trained):
    history, records = trained
    assert_trust_region(records, TOY["mean_bound"], TOY["cov_bound"])
    # The projection is active (the bounds bind), so the check above could fail.
    network = [
        kl_parts_np(r["network"][0][i], r["network"][1][i], r["old"][0][i], r["old"][1][i])[0]
        for r in records
        if r["kind"] == "step"
        for i in range(len(r["contexts"]))
    ]
    assert max(network) > TOY["mean_bound"]
    assert len(history.extra["trust_region"]) == BUDGET // TOY["batch_size"]


def test_without_projection_the_trust_region_test_fails():
    history, records = toy_run(projection="none")
    with pytest.raises(AssertionError):
        assert_trust_region(records, TOY["mean_bound"], TOY["cov_bound"])
    worst = max(r["kl_mean_max"] + r["kl_cov_max"] for r in history.extra["trust_region"])
    assert worst > 10 * (TOY["mean_bound"] + TOY["cov_bound"])


def test_projection_is_exact_and_differentiable():
    from agents.trpl.projection import project

    gen = torch.Generator().manual_seed(0)
    b, d = 6, 3

    def chol(spread):
        x = torch.randn(b, d, d, generator=gen, dtype=torch.float64)
        diagonal = torch.exp(spread * torch.diagonal(x, dim1=-2, dim2=-1))
        return torch.tril(x, -1) * 0.3 + torch.diag_embed(diagonal)

    mean_old, chol_old = torch.randn(b, d, generator=gen, dtype=torch.float64), chol(0.5)
    mean = mean_old + torch.randn(b, d, generator=gen, dtype=torch.float64) * torch.tensor(
        [[0.01], [2.0]] * 3
    )
    net_chol = chol(0.8)
    net_chol[0] = chol_old[0]  # one context with the old covariance: inside the bound
    mean_p, chol_p = project(mean, net_chol, mean_old, chol_old, 0.1, 0.02)
    for i in range(b):
        before = kl_parts_np(*(t[i].numpy() for t in (mean, net_chol, mean_old, chol_old)))
        after = kl_parts_np(*(t[i].numpy() for t in (mean_p, chol_p, mean_old, chol_old)))
        for part, bound in ((0, 0.1), (1, 0.02)):
            if before[part] <= bound:  # inside: unchanged
                assert after[part] == pytest.approx(before[part], rel=1e-9, abs=1e-12)
            else:  # outside: onto the bound
                assert after[part] == pytest.approx(bound, rel=1e-9)
    assert torch.equal(chol_p[0], net_chol[0])

    def covariance(m, lower):  # the implicit gradient of the dual included
        mp, lp = project(m, torch.tril(lower), mean_old[:3], chol_old[:3], 0.1, 0.02)
        return mp, lp @ lp.transpose(-2, -1)

    # Three contexts: covariance inside the bound (0), mean inside (0, 2), outside (1).
    inputs = (mean[:3].clone().requires_grad_(), net_chol[:3].clone().requires_grad_())
    assert torch.autograd.gradcheck(covariance, inputs)


def test_same_seed_same_run():
    env = LinearContextEnv(DIM)
    settings = {**TOY, "eval_grid": 2}

    def run(seed):
        return agents.make("trpl", **settings).run(
            env, 40, seed=seed, initial=np.zeros(DIM), scale=np.ones(DIM)
        )

    a, b, c = run(3), run(3), run(4)
    assert a.rewards == b.rewards and a.extra["evaluation"] == b.extra["evaluation"]
    np.testing.assert_array_equal(np.array(a.actions), np.array(b.actions))
    assert c.rewards != a.rewards


def test_checkpoint_evaluations_do_not_change_the_training():
    env = LinearContextEnv(DIM)
    settings = {**TOY, "eval_grid": 2}
    plain = agents.make("trpl", **settings).run(env, 40, seed=1, initial=np.zeros(DIM), scale=np.ones(DIM))
    curve = agents.make("trpl", **settings, eval_at=(16, 40)).run(
        env, 40, seed=1, initial=np.zeros(DIM), scale=np.ones(DIM)
    )
    assert curve.rewards == plain.rewards
    assert [e["throws"] for e in curve.extra["evaluations"]] == [16, 40]
    assert (
        curve.extra["evaluations"][-1]["grid_median_error_m"]
        == plain.extra["evaluation"]["grid_median_error_m"]
    )


def test_a_diverged_training_is_a_named_error_scored_as_landing_nowhere():
    # At this learning rate Adam's first update leaves the policy's covariance indefinite.
    agent = agents.make("trpl", learning_rate=100.0, eval_grid=2, eval_at=(16, 96))
    with pytest.raises(agents.TrainingDiverged, match="trpl's training diverged after 32") as caught:
        agent.run(LinearContextEnv(), 96, seed=0)
    history = caught.value.history
    assert len(history) == history.extra["diverged_after"] == 32
    assert history.extra["evaluation"]["grid_errors_m"] == [None] * 4
    assert [e["throws"] for e in history.extra["evaluations"]] == [16, 96]
    assert history.extra["evaluations"][0]["grid_landed"] == 4  # reached before it diverged
    assert history.extra["evaluations"][1]["grid_landed"] == 0


def test_exploration_in_data_units():
    env = LinearContextEnv(DIM)
    centre = np.array([0.3, -0.2])
    history = agents.make("trpl", exploration=0.5, batch_size=64).run(
        env, 64, seed=0, initial=centre, scale=np.array([0.1, 0.01])
    )
    spread = np.std(np.array(history.actions) - centre, axis=0)  # the untrained policy's throws
    np.testing.assert_allclose(spread, [0.05, 0.005], rtol=0.25)


def test_bad_settings_and_envs():
    with pytest.raises(ValueError, match="projection"):
        agents.make("trpl", projection="w2")
    with pytest.raises(ValueError, match="mean_bound"):
        agents.make("trpl", mean_bound=0.0)
    with pytest.raises(ValueError, match="unknown setting"):
        agents.make("trpl", step_based=True)
    with pytest.raises(ValueError, match="eval_at"):
        agents.make("trpl", eval_at=(5,)).run(LinearContextEnv(), 4)
    with pytest.raises(ValueError, match="Box observation"):
        agents.make("trpl").run(NoContext(), 4)
    with pytest.raises(ValueError, match="initial"):
        agents.make("trpl").run(LinearContextEnv(3), 4, initial=np.zeros(2))
    assert agents.spec("trpl").tune[0] == "mean_bound" and not agents.is_episodic("trpl")


def test_runs_on_the_real_latent_env_in_data_units():
    from benchmarks.protocol import exploration_scale
    from benchmarks.spaces import initial_action, make_space

    env = make_space("latent")
    initial = initial_action(env, (1.45, 0.6), "default")
    scale = exploration_scale(env, "D_AE")
    history = agents.make("trpl", batch_size=4, eval_grid=2).run(
        env, 8, seed=0, target=(1.45, 0.6), initial=initial, scale=scale
    )
    assert len(history) == 8 and len(history.extra["trust_region"]) == 2
    assert np.isfinite(history.errors).sum() >= 1  # around the default throw some land validly
    evaluation = history.extra["evaluation"]
    assert len(evaluation["grid_targets"]) == 4 and "target_hit" in evaluation
    for r in history.extra["trust_region"]:
        assert r["kl_mean_max"] <= 0.05 * (1 + 1e-9) and r["kl_cov_max"] <= 0.005 * (1 + 1e-9)


def test_shared_covariance_is_one_factor_within_the_trust_region():
    history, records = toy_run(contextual_covariance=False)
    assert_trust_region(records, TOY["mean_bound"], TOY["cov_bound"])
    chol = records[-1]["new"][1]
    np.testing.assert_array_equal(chol, np.broadcast_to(chol[0], chol.shape))
    assert not np.allclose(chol[0], np.eye(DIM) * TOY.get("exploration", 0.5))  # it adapted
    assert np.median(np.array(history.extra["evaluation"]["grid_errors_m"], dtype=float)) < 0.5
