"""A contextual episodic learner with trust-region projection layers (TRPL).

One Gaussian policy over the one-step action (a whole throw), conditioned on the context (the
observation: the target), learned across targets from whole-throw returns, as the episodic
movement-primitive learners BBRL (Otto et al., CoRL 2022) and TCE (Li et al., ICLR 2024) do,
with the differentiable KL trust-region projection of Otto et al. (ICLR 2021).

Each iteration throws ``batch_size`` throws, each at a target the env draws, from the current
policy ``pi_old``; advantages are the returns minus a learned baseline ``V(c)``, normalised over
the batch. ``epochs`` full-batch Adam steps then minimise

    L(theta) = -mean_i [ pi~(a_i | c_i) / pi_old(a_i | c_i) * A_i ]
               + regression_weight * mean_i KL(pi_theta(. | c_i) || stopgrad pi~(. | c_i))

where ``pi~ = proj(pi_theta, pi_old)`` is the network's Gaussian projected per context onto the
trust region around ``pi_old`` (:mod:`agents.trpl.projection`): the surrogate's gradient flows
through the projection, and the regression term pulls the network itself into the region, as
the next iteration's old policy is the network. The baseline is refitted to the batch's returns
afterwards.

Units are the SB3 agents' "data units": the policy acts in units of ``scale`` around
``initial`` (the throw is ``initial + scale * z``, clipped to the box), so the untrained policy
is ``N(0, exploration^2 I)`` around the first throw for every target. After ``budget`` training
throws the mean action is evaluated on the same grid of targets as the SB3 agents
(``history.extra["evaluation"]``), and at the ``eval_at`` checkpoints.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from agents.base import (
    History,
    Progress,
    all_finite,
    check_box,
    check_budget,
    checkpoint,
    diverged,
    exploration_unit,
    target_grid,
)

PROJECTIONS = ("kl", "none")


@dataclass(frozen=True)
class TRPLConfig:
    """Settings of the contextual trust-region learner."""

    learning_rate: float = 1e-3
    """Adam step size of the policy and the baseline."""
    mean_bound: float = 0.05
    """eps_mu: bound on the mean part of KL(new || old) per context and update, i.e. a mean
    step of at most ``sqrt(2 eps_mu)`` standard deviations of the old policy (Mahalanobis)."""
    cov_bound: float = 0.005
    """eps_Sigma: bound on the covariance part of KL(new || old) per context and update."""
    projection: str = "kl"
    """``"kl"``: the trust-region projection; ``"none"``: no trust region (plain importance-
    weighted policy gradient on the same loss without the projection; for comparison)."""
    regression_weight: float = 10.0
    """Weight of the regression of the network onto its projection (the network is the next
    iteration's old policy; see the module docstring)."""
    exploration: float = 0.5
    """The untrained policy's standard deviation, in units of ``scale`` (as PoWER's sigma and
    SB3's ``exploration``)."""
    batch_size: int = 32
    """Throws per update (the last batch may be smaller; a single throw does not update)."""
    epochs: int = 20
    """Full-batch gradient steps per update, for the policy and for the baseline each."""
    net: tuple[int, ...] = (64, 64)
    """Hidden layers (tanh) of the policy and of the baseline."""
    contextual_covariance: bool = True
    """The Cholesky factor is a head of the network (depends on the target); False: one
    factor shared by every target (cheaper in many dimensions)."""
    eval_grid: int = 5
    """The mean action is evaluated on an eval_grid x eval_grid grid over the observation box."""
    eval_at: tuple[int, ...] = ()
    """Checkpoints: evaluate on the grid also after this many training throws (increasing, each
    at most the budget); ``history.extra["evaluations"]`` lists ``{throws, grid_hit_rate,
    grid_hit_rate_one_step, grid_median_error_m, grid_landed}``, as for the SB3 agents. The
    evaluation throws do not change the training."""

    def __post_init__(self) -> None:
        for name in ("learning_rate", "mean_bound", "cov_bound", "exploration"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if self.projection not in PROJECTIONS:
            raise ValueError(f"projection must be one of {PROJECTIONS}, got {self.projection!r}")
        if not self.regression_weight >= 0:
            raise ValueError(f"regression_weight must be >= 0, got {self.regression_weight}")
        if self.batch_size < 2 or self.epochs < 1 or self.eval_grid < 1:
            raise ValueError("batch_size must be >= 2, epochs and eval_grid >= 1")
        if any(int(w) != w or w < 1 for w in self.net):
            raise ValueError(f"net must list positive layer widths, got {self.net}")
        at = tuple(self.eval_at)
        if any(int(k) != k or k < 1 for k in at) or any(b <= a for a, b in zip(at, at[1:], strict=False)):
            raise ValueError(f"eval_at must be increasing positive integers, got {self.eval_at}")


def grid_evaluation(
    env: gym.Env, act: Callable[[np.ndarray], np.ndarray], eval_grid: int, target: Any, seed: int
) -> dict[str, Any]:
    """The throws of the deterministic policy ``act(observation)`` at an ``eval_grid`` x
    ``eval_grid`` grid over the observation box (and at ``target``), in the SB3 agents' format."""
    box = env.observation_space
    if not isinstance(box, gym.spaces.Box):
        raise ValueError(f"the grid evaluation needs a Box observation (the target), got {box}")
    grid = target_grid(box.low.astype(float), box.high.astype(float), eval_grid)

    def throw(t: np.ndarray) -> dict:
        obs, _ = env.reset(seed=seed, options={"target": tuple(t)})
        return env.step(act(obs))[4]

    errors, hits, one_step = [], [], []
    for t in grid:
        info = throw(t)
        errors.append(info["error"] if info.get("valid", True) else float("inf"))
        hits.append(bool(info.get("hit", False)))
        one_step.append(hits[-1] and bool(info.get("valid_one_step", info.get("valid", True))))
    out: dict[str, Any] = {
        "grid_targets": grid.tolist(),
        "grid_errors_m": [float(e) if np.isfinite(e) else None for e in errors],
        "grid_hit_rate": float(np.mean(hits)),
        "grid_hit_rate_one_step": float(np.mean(one_step)),
        "grid_median_error_m": float(np.median(errors)),
    }
    if target is not None:
        t = np.asarray(target, dtype=float)
        info = throw(t)
        out["target"] = t.tolist()
        ok = info.get("valid", True) and np.isfinite(info["error"])
        out["target_error_m"] = float(info["error"]) if ok else None
        out["target_hit"] = bool(info.get("hit", False))
    return out


class TRPL:
    """The contextual trust-region learner; ``on_update`` (tests, diagnostics), if given, is
    called after every gradient step with the batch's contexts and the old, network and
    projected Gaussians on them (numpy, policy units), and after every update with the old and
    the new policy on the batch's contexts."""

    def __init__(self, config: TRPLConfig | None = None, on_update: Callable[[dict], None] | None = None):
        self.config = config or TRPLConfig()
        self.on_update = on_update

    def run(
        self,
        env: gym.Env | gym.vector.VectorEnv,
        budget: int,
        seed: int = 0,
        target: Any = None,
        initial: np.ndarray | None = None,
        progress: Progress | None = None,
        scale: np.ndarray | None = None,
    ) -> History:
        """Train for ``budget`` throws across the targets the env draws at ``reset``, then
        evaluate the mean action on the grid (and at ``target``). Torch runs on one thread
        meanwhile (the networks are tiny: more threads only spin), as the caller had it after."""
        import torch

        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return self._run(env, budget, seed, target, initial, progress, scale)
        finally:
            torch.set_num_threads(threads)

    def _run(self, env, budget, seed, target, initial, progress, scale) -> History:
        import torch

        from agents.trpl.policy import Critic, GaussianPolicy

        c = self.config
        budget = check_budget(budget)
        if isinstance(env, gym.vector.VectorEnv):
            raise ValueError("trpl trains on a single env, not a vector env")
        space = check_box(env)
        obs_space = env.observation_space
        if not (
            isinstance(obs_space, gym.spaces.Box)
            and len(obs_space.shape) == 1
            and np.all(np.isfinite(obs_space.low))
            and np.all(np.isfinite(obs_space.high))
        ):
            raise ValueError(
                f"trpl needs a 1-D Box observation (the context) with finite bounds, got {obs_space}"
            )
        at = [int(k) for k in c.eval_at]
        if at and at[-1] > budget:
            raise ValueError(f"eval_at {c.eval_at} goes past the budget {budget}")
        unit = exploration_unit(space, scale)
        low, high = space.low.astype(float), space.high.astype(float)
        centre = 0.5 * (low + high) if initial is None else np.asarray(initial, dtype=float)
        if centre.shape != unit.shape or not np.all(np.isfinite(centre)):
            raise ValueError(f"initial must be finite with shape {unit.shape}")
        obs_low, obs_span = obs_space.low.astype(float), (obs_space.high - obs_space.low).astype(float)

        def context(obs) -> torch.Tensor:  # the observation box mapped to [-1, 1]
            x = 2.0 * (np.asarray(obs, dtype=float) - obs_low) / np.where(obs_span > 0, obs_span, 1.0) - 1.0
            return torch.as_tensor(x, dtype=torch.float64)

        def throw_of(z: np.ndarray) -> np.ndarray:
            return np.clip(centre + unit * z, low, high)

        with torch.random.fork_rng(devices=[]):  # seeded initialisation, global RNG untouched
            torch.manual_seed(seed)
            self.policy = GaussianPolicy(
                obs_space.shape[0], space.shape[0], tuple(c.net), c.exploration, c.contextual_covariance
            )
            critic = Critic(obs_space.shape[0], tuple(c.net))
        policy_opt = torch.optim.Adam(self.policy.parameters(), lr=c.learning_rate)
        critic_opt = torch.optim.Adam(critic.parameters(), lr=c.learning_rate)
        rng = np.random.default_rng(seed)

        def mean_action(obs) -> np.ndarray:
            with torch.no_grad():
                mean, _ = self.policy(context(obs)[None])
            return throw_of(mean[0].numpy()).astype(space.dtype)

        history = History()
        evaluations: list[dict[str, Any]] = []
        trust_region: list[dict[str, float]] = []
        obs, _ = env.reset(seed=seed)
        while len(history) < budget:
            contexts, zs, returns = [], [], []
            for _ in range(min(c.batch_size, budget - len(history))):
                x = context(obs)
                with torch.no_grad():
                    mean, chol = self.policy(x[None])
                z = (mean[0] + chol[0] @ torch.as_tensor(rng.standard_normal(space.shape[0]))).numpy()
                action = throw_of(z)
                _, reward, _, _, info = env.step(action.astype(space.dtype))
                history.record(action, float(reward), info)
                contexts.append(x)
                zs.append(z)
                returns.append(float(reward))
                if progress is not None:
                    progress(history)
                if at and len(history) == at[0] < budget:  # the one at the budget is the final one
                    at.pop(0)
                    evaluations.append(self._evaluate_between(env, mean_action, len(history), seed))
                obs, _ = env.reset()  # one-step episodes: every throw ends its episode
            if len(zs) >= 2:
                try:
                    record = self._update(
                        torch.stack(contexts),
                        torch.as_tensor(np.array(zs)),
                        torch.as_tensor(returns, dtype=torch.float64),
                        critic,
                        policy_opt,
                        critic_opt,
                    )
                except torch.linalg.LinAlgError as error:
                    why = "its covariance is no longer positive definite"
                    raise self._diverged(env, history, evaluations, why) from error
                except Exception as error:  # NaN networks fail wherever they are used first
                    if all_finite(self.policy):
                        raise
                    raise self._diverged(env, history, evaluations) from error
                if not (all_finite(self.policy) and all_finite(critic)):
                    raise self._diverged(env, history, evaluations)
                trust_region.append({"throws": len(history), **record})
        evaluation = grid_evaluation(env, mean_action, c.eval_grid, target, seed)
        history.extra["evaluation"] = evaluation
        if c.eval_at:
            if c.eval_at[-1] == budget:
                evaluations.append(checkpoint(evaluation, budget))
            history.extra["evaluations"] = evaluations
        history.extra["trust_region"] = trust_region
        history.extra["variance_clip_fraction"] = None  # no clip: the trust region bounds each update
        return history

    def _diverged(self, env: gym.Env, history: History, evaluations: list, reason: str = ""):
        """:func:`agents.base.diverged` for this learner, on its evaluation grid (``evaluations``:
        the checkpoints reached)."""
        box = env.observation_space
        assert isinstance(box, gym.spaces.Box)  # checked when the run began
        grid = target_grid(box.low.astype(float), box.high.astype(float), self.config.eval_grid)
        at = list(self.config.eval_at)
        return diverged("trpl", self.config.learning_rate, history, grid, at, evaluations, reason)

    def _evaluate_between(self, env: gym.Env, act, throws: int, seed: int) -> dict[str, Any]:
        """A checkpoint evaluation; the env's random state is put back afterwards, so the next
        training throw draws the same target as without it."""
        state = copy.deepcopy(env.unwrapped.np_random.bit_generator.state)
        out = checkpoint(grid_evaluation(env, act, self.config.eval_grid, None, seed), throws)
        bits = type(env.unwrapped.np_random.bit_generator)()
        bits.state = state
        env.unwrapped.np_random = np.random.Generator(bits)
        return out

    def _update(self, contexts, zs, returns, critic, policy_opt, critic_opt) -> dict[str, float]:
        """One trust-region update from a batch; returns the largest KL parts, over the batch's
        contexts, of the new policy (the network) from the old one."""
        import torch

        from agents.trpl.projection import kl_parts, log_prob, project

        c = self.config
        start = [p.detach().clone() for p in self.policy.parameters()]
        with torch.no_grad():
            mean_old, chol_old = self.policy(contexts)
            advantages = returns - critic(contexts)
            advantages = (advantages - advantages.mean()) / (advantages.std() + 1e-8)
            logp_old = log_prob(zs, mean_old, chol_old)
        for _ in range(c.epochs):
            mean, chol = self.policy(contexts)
            if c.projection == "kl":
                if c.contextual_covariance:
                    mean_p, chol_p = project(mean, chol, mean_old, chol_old, c.mean_bound, c.cov_bound)
                else:  # one covariance for every context: project it once
                    mean_p, chol_p = project(
                        mean, chol[:1], mean_old, chol_old[:1], c.mean_bound, c.cov_bound
                    )
                    chol_p = chol_p.expand_as(chol)
            else:
                mean_p, chol_p = mean, chol
            ratio = torch.exp(log_prob(zs, mean_p, chol_p) - logp_old)
            loss = -(ratio * advantages).mean()
            if c.projection == "kl" and c.regression_weight > 0:
                kl_mean, kl_cov = kl_parts(mean, chol, mean_p.detach(), chol_p.detach())
                loss = loss + c.regression_weight * (kl_mean + kl_cov).mean()
            policy_opt.zero_grad()
            loss.backward()
            policy_opt.step()
            if self.on_update is not None:
                self.on_update(
                    {
                        "kind": "step",
                        "contexts": contexts.numpy(),
                        "old": (mean_old.numpy(), chol_old.numpy()),
                        "network": (mean.detach().numpy(), chol.detach().numpy()),
                        "projected": (mean_p.detach().numpy(), chol_p.detach().numpy()),
                    }
                )
        for _ in range(c.epochs):
            value_loss = ((critic(contexts) - returns) ** 2).mean()
            critic_opt.zero_grad()
            value_loss.backward()
            critic_opt.step()
        steps = (
            self._within_bounds(contexts, mean_old, chol_old, start) if c.projection == "kl" else (1.0, 1.0)
        )
        with torch.no_grad():
            mean_new, chol_new = self.policy(contexts)
            kl_mean, kl_cov = kl_parts(mean_new, chol_new, mean_old, chol_old)
        if self.on_update is not None:
            self.on_update(
                {
                    "kind": "update",
                    "contexts": contexts.numpy(),
                    "old": (mean_old.numpy(), chol_old.numpy()),
                    "new": (mean_new.numpy(), chol_new.numpy()),
                }
            )
        return {
            "kl_mean_max": float(kl_mean.max()),
            "kl_cov_max": float(kl_cov.max()),
            "mean_step": steps[0],
            "cov_step": steps[1],
        }

    def _within_bounds(self, contexts, mean_old, chol_old, start: list) -> tuple[float, float]:
        """Keep the network, the next update's old policy, inside the trust region on the
        batch's contexts: the regression term only pulls it towards its projection (measured
        on the toy task: up to 3 x the bounds after 20 steps). The mean network's step from
        ``start`` is scaled by the largest factor in [0, 1] found by bisection (12 halvings)
        at which the mean part is within its bound on every context, and the covariance's step
        by its own factor for the covariance part; returns the two factors."""
        import torch

        from agents.trpl.projection import kl_parts

        c = self.config
        params = list(self.policy.parameters())
        end = [p.detach().clone() for p in params]
        ids = {id(p) for p in self.policy.mean_parameters()}
        is_mean = [id(p) in ids for p in params]

        def set_step(mean_step: float, cov_step: float) -> tuple[float, float]:
            with torch.no_grad():
                for p, a, b, m in zip(params, start, end, is_mean, strict=True):
                    p.copy_(a + (mean_step if m else cov_step) * (b - a))
                mean, chol = self.policy(contexts)
                kl_mean, kl_cov = kl_parts(mean, chol, mean_old, chol_old)
            return float(kl_mean.max()), float(kl_cov.max())

        def largest(inside) -> float:
            if inside(1.0):
                return 1.0
            lo, hi = 0.0, 1.0
            for _ in range(12):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if inside(mid) else (lo, mid)
            return lo

        # The mean part depends on the mean network only, the covariance part on the other.
        mean_step = largest(lambda s: set_step(s, 0.0)[0] <= c.mean_bound)
        cov_step = largest(lambda s: set_step(0.0, s)[1] <= c.cov_bound)
        set_step(mean_step, cov_step)
        return mean_step, cov_step
