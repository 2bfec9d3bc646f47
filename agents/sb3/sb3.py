"""Stable-Baselines3 baselines on the one-step throwing env: one policy for all targets.

The observation is the target, so a policy learns throws across the target distribution.
Settings for one-step episodes: the env terminates every step (no truncation to bootstrap),
PPO collects short rollouts so that small budgets still update, and the off-policy learners
start training after a few random throws (in data units, below, from the first throw: their
first throws come from the untrained policy).

Actions: the policy acts in [-1, 1]. Given the protocol's ``initial`` throw and ``scale``
(the data's spread per coordinate), the policy acts in the same data units as the episodic
agents: ``a`` maps to ``initial + reach * scale * a`` (clipped to the env's box), so the
untrained policy's mean is the first throw (SAC's and TD3's output layers are zeroed for
it), and ``exploration`` sets its initial noise in units of ``scale`` (the episodic agents'
sigma). Without them, ``a`` is the env's box
rescaled to [-1, 1].
After ``budget`` training throws the deterministic policy is evaluated on a fixed grid of
targets over the observation box (and on ``target`` when one is given). With ``eval_at``, the
same grid evaluation also runs during training, after each of those numbers of throws: one
training run gives a learning curve. Such a checkpoint evaluation does not change the training:
its throws are not recorded, and the env's random state and episode are restored afterwards, so
the training throws are the same as without it.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from agents.base import (
    History,
    Progress,
    TrainingDiverged,
    all_finite,
    check_box,
    check_budget,
    checkpoint,
    diverged,
    target_grid,
)
from agents.sb3.actions import ActionMap, unit_box

CLASSES = {"ppo": "PPO", "sac": "SAC", "td3": "TD3", "a2c": "A2C"}
"""The SB3 learners this wrapper builds, by agent name (``agents.SB3``), and their SB3 class."""


@dataclass(frozen=True)
class SB3Config:
    """Settings of an SB3 baseline; ``algo_kwargs`` go to the SB3 constructor as they are."""

    learning_rate: float = 1e-3
    """Adam step size (higher than SB3's 3e-4: budgets here are hundreds, not millions, of steps)."""
    eval_grid: int = 5
    """The policy is evaluated on an eval_grid x eval_grid grid over the observation (target) box."""
    net: tuple[int, ...] = (64, 64)
    """Hidden layers of the policy and value networks."""
    algo_kwargs: dict[str, Any] = field(default_factory=dict)
    """Extra constructor arguments, e.g. ``{"n_steps": 128}`` for PPO."""
    step_based: bool = False
    """One throw is an episode of many steps (budget in episodes, discounted returns)."""
    target_slice: tuple[int, int] = (-3, -1)
    """Step-based only: where the target (distance, height) sits in the observation."""
    gamma: float = 0.99
    """Step-based only: discount per step (one-step envs use 0: nothing to bootstrap)."""
    reach: float = 3.0
    """Data units: the action +-1 is the first throw +- reach x the data's spread."""
    exploration: float | None = None
    """Data units: the policy's initial noise std in units of the data's spread (as PoWER's
    sigma); None: 0.2 in [-1, 1] units for SAC and TD3, std 1 (``reach``) for PPO/A2C. Outside
    data units TD3's action noise is 0.2 and the others keep SB3's own."""
    eval_at: tuple[int, ...] = ()
    """Checkpoints: evaluate the deterministic policy on the grid also after this many training
    throws (increasing, each at most the budget; one at the budget is the final evaluation).
    ``history.extra["evaluations"]`` lists ``{throws, grid_hit_rate, grid_hit_rate_one_step,
    grid_median_error_m, grid_landed}`` per checkpoint. Single (not vector) envs only."""

    def __post_init__(self) -> None:
        if not self.reach > 0:
            raise ValueError(f"reach must be > 0, got {self.reach}")
        if self.exploration is not None and not self.exploration > 0:
            raise ValueError(f"exploration must be > 0, got {self.exploration}")
        at = tuple(self.eval_at)
        if any(int(k) != k or k < 1 for k in at) or any(b <= a for a, b in zip(at, at[1:], strict=False)):
            raise ValueError(f"eval_at must be increasing positive integers, got {self.eval_at}")


def _start_at_first_throw(model, noise: float) -> None:
    """Data units: make the untrained policy's mean action 0 (the first throw) for every
    target, and SAC's initial noise ``noise``. PPO's and A2C's action heads are initialised at
    gain 0.01 (mean actions ~0.002) with a state-independent ``log_std_init``, so they are left
    as SB3 makes them. SAC's and TD3's actor heads get PyTorch's default initialisation (mean
    actions ~0.08, up to ~0.3, i.e. a quarter of the data's spread per coordinate at reach 3),
    and SAC's noise comes from a state-dependent layer that ignores ``log_std_init`` (std ~1
    before the squashing): their output layers are set here instead."""
    import stable_baselines3 as sb3
    import torch

    if not isinstance(model, sb3.SAC | sb3.TD3):
        return
    mean: Any
    with torch.no_grad():
        if isinstance(model, sb3.SAC):
            mean = model.actor.mu
            log_std: Any = model.actor.log_std
            log_std.weight.zero_()
            log_std.bias.fill_(float(np.log(noise)))
        else:  # TD3's actor: an MLP ending in Linear, Tanh
            mean = model.actor.mu[-2]
        mean.weight.zero_()
        mean.bias.zero_()
    if isinstance(model, sb3.TD3):
        model.actor_target.load_state_dict(model.actor.state_dict())


class _Mapped(gym.ActionWrapper):
    def __init__(self, env: gym.Env, action_map: ActionMap) -> None:
        super().__init__(env)
        self.action_space = unit_box(check_box(env).shape)
        self.action_map = action_map

    def action(self, action):
        return self.action_map(action).astype(self.env.action_space.dtype)


class _Recorder(gym.Wrapper):
    """Records every throw's action, reward and hit (a throw: a step, or a whole episode);
    reports the first ``budget`` to ``progress``."""

    def __init__(
        self, env: gym.Env, history: History, budget: int, progress=None, step_based: bool = False
    ) -> None:
        super().__init__(env)
        self.history, self.budget, self.progress, self.step_based = history, budget, progress, step_based
        self._actions: list[np.ndarray] = []
        self._return = 0.0
        self.paused = False
        """Checkpoint evaluations: throws are neither recorded nor reported."""
        self.rng_state: Mapping[str, Any] | None = None
        """The env's random state at the end of the last training throw (before SB3's reset)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if self.paused:
            return obs, reward, terminated, truncated, info
        self._actions.append(np.asarray(action, dtype=float))
        self._return += float(reward)
        if not self.step_based or terminated or truncated:
            actions = np.stack(self._actions) if self.step_based else action
            self.history.record(actions, self._return, info)
            self._actions, self._return = [], 0.0
            self.rng_state = copy.deepcopy(self.env.unwrapped.np_random.bit_generator.state)
            if self.progress is not None and len(self.history) <= self.budget:
                self.progress(self.history)
        return obs, reward, terminated, truncated, info

    def reset(self, **kwargs):
        self._actions, self._return = [], 0.0
        return self.env.reset(**kwargs)


def _stop_at(history: History, budget: int):
    """An SB3 callback that ends ``learn`` after exactly ``budget`` throws (on-policy learners
    would otherwise finish their last rollout: A2C's 8 steps, PPO's ``n_steps``)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class StopAtBudget(BaseCallback):
        def _on_step(self) -> bool:
            return len(history) < budget

    return StopAtBudget()


def _evaluate_at(agent: SB3Agent, recorder: _Recorder, env: gym.Env, at: list[int], seed: int, out: list):
    """An SB3 callback that evaluates the policy on the grid after each of ``at`` training throws
    (the step that ends a throw; SB3 has already reset the env for the next one). Afterwards the
    env's random state is put back to the end of that throw and the env reset again, and the
    observation SB3 holds for the next step replaced by the new one: the same as SB3's reset
    gave, so training goes on exactly as without the evaluation."""
    from stable_baselines3.common.callbacks import BaseCallback

    pending = list(at)

    class EvaluateAt(BaseCallback):
        def _on_step(self) -> bool:
            if pending and len(recorder.history) >= pending[0]:
                throws = pending.pop(0)
                state, progress = recorder.rng_state, recorder.progress
                recorder.paused, recorder.progress = True, None
                try:
                    out.append(checkpoint(agent._evaluate(self.model, env, None, seed), throws))
                finally:
                    recorder.paused, recorder.progress = False, progress
                generator = env.unwrapped.np_random
                bits = type(generator.bit_generator)()
                assert state is not None  # set by the throws counted in the history
                bits.state = state
                env.unwrapped.np_random = np.random.Generator(bits)
                obs, _ = env.reset()
                self.locals["new_obs"][0] = obs
            return True

    return EvaluateAt()


class SB3Agent:
    """A Stable-Baselines3 learner (``"ppo"``, ``"sac"``, ``"td3"`` or ``"a2c"``) as an agent.

    ``algorithm`` names the SB3 class (:data:`CLASSES`), ``config`` its settings. :meth:`run`
    trains one ``MlpPolicy`` on CPU for ``budget`` throws across the env's targets, then
    evaluates the deterministic policy on a grid of targets (``history.extra["evaluation"]``).
    Raises ``ValueError`` for an unknown algorithm."""

    def __init__(self, algorithm: str, config: SB3Config | None = None) -> None:
        if algorithm not in CLASSES:
            raise ValueError(f"unknown SB3 algorithm {algorithm!r}; choose one of {tuple(CLASSES)}")
        self.algorithm, self.config = algorithm, config or SB3Config()

    def _settings(self, budget: int) -> dict[str, Any]:
        c = self.config
        settings: dict[str, Any] = {
            "learning_rate": c.learning_rate,
            "policy_kwargs": {"net_arch": list(c.net)},
        }
        if c.step_based:  # SB3's usual settings for control tasks, with a shorter warm-up
            if self.algorithm == "ppo":
                settings.update(n_steps=512, batch_size=64, n_epochs=10, gamma=c.gamma, gae_lambda=0.95)
            elif self.algorithm == "a2c":
                settings.update(n_steps=8, gamma=c.gamma)
            else:
                settings.update(
                    learning_starts=1000,
                    train_freq=1,
                    gradient_steps=1,
                    batch_size=256,
                    buffer_size=100_000,
                    gamma=c.gamma,
                )
        elif self.algorithm == "ppo":
            n_steps = max(8, min(64, budget))
            settings.update(
                n_steps=n_steps, batch_size=min(32, n_steps), n_epochs=10, gamma=0.0, gae_lambda=1.0
            )
        elif self.algorithm == "a2c":
            settings.update(n_steps=8, gamma=0.0)
        else:  # sac, td3: one gradient step per throw after a short random warm-up
            settings.update(
                learning_starts=max(1, min(100, budget // 4)),
                train_freq=1,
                gradient_steps=1,
                batch_size=64,
                buffer_size=max(1000, budget),
                gamma=0.0,
            )
        settings.update(c.algo_kwargs)
        return settings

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
        """With ``initial`` and ``scale`` (one-step spaces) the policy acts in data units around
        ``initial`` (see the module docstring); the tuned scalar is the learning rate."""
        import stable_baselines3 as sb3
        import torch
        from stable_baselines3.common.noise import NormalActionNoise

        budget = check_budget(budget)
        space = check_box(env)
        at = [int(k) for k in self.config.eval_at]
        if at and at[-1] > budget:
            raise ValueError(f"eval_at {self.config.eval_at} goes past the budget {budget}")
        if at and isinstance(env, gym.vector.VectorEnv):
            raise ValueError("eval_at needs a single env, not a vector env")
        torch.manual_seed(seed)
        history = History()
        step_based = self.config.step_based
        recorder: _Recorder | None = None
        train_env: Any
        data_units = initial is not None and scale is not None and not step_based
        step = self.config.reach * np.asarray(scale, dtype=float) if data_units else None
        action_map = ActionMap(space, initial if data_units else None, step)
        if isinstance(env, gym.vector.VectorEnv):  # n_envs > 1: one batch of throws per SB3 step
            from agents.sb3.vec import GymnasiumVecEnv

            train_env = GymnasiumVecEnv(env, history, progress, action_map)
        else:
            # The recorder sits inside the map: it records actions in the env's coordinates.
            recorder = _Recorder(env, history, budget, progress, step_based)
            train_env = _Mapped(recorder, action_map)
        cls = getattr(sb3, CLASSES[self.algorithm])
        settings = self._settings(budget)
        noise = 0.2
        if data_units and self.config.exploration is not None:
            noise = self.config.exploration / self.config.reach  # in [-1, 1] units
            if self.algorithm in ("ppo", "a2c"):
                settings["policy_kwargs"]["log_std_init"] = float(np.log(noise))
        off_policy = self.algorithm in ("sac", "td3")
        if data_units and off_policy and "learning_starts" not in self.config.algo_kwargs:
            # The warm-up throws come from the policy (the first throw plus its noise), not
            # uniformly from the +-reach box: in 76 independent coordinates those are invalid.
            settings["learning_starts"] = 0
        if self.algorithm == "td3":
            settings.setdefault(
                "action_noise", NormalActionNoise(np.zeros(space.shape), noise * np.ones(space.shape))
            )
        model = cls("MlpPolicy", train_env, seed=seed, device="cpu", verbose=0, **settings)
        if data_units:
            _start_at_first_throw(model, noise)
        # Stop after exactly ``budget`` throws (episodes in a step-based env, whatever their length).
        steps = budget * 100_000 if step_based else budget
        evaluations: list[dict[str, Any]] = []
        callback = _stop_at(history, budget)
        if at and at[0] < budget:
            from stable_baselines3.common.callbacks import CallbackList

            assert recorder is not None  # eval_at runs on a single env (checked above)
            during = [k for k in at if k < budget]
            callback = CallbackList(
                [_evaluate_at(self, recorder, train_env, during, seed, evaluations), callback]
            )
        try:
            model.learn(total_timesteps=steps, callback=callback)
        except Exception as error:  # a NaN policy fails wherever it is used first (torch, the env)
            if all_finite(model.policy):
                raise
            raise self._diverged(history, train_env, at, evaluations) from error
        if not all_finite(model.policy):
            raise self._diverged(history, train_env, at, evaluations)
        training = len(history)
        if recorder is not None:
            recorder.progress = None  # the evaluation throws are not training throws
        history.extra["evaluation"] = self._evaluate(model, train_env, target, seed)
        if at:
            if at[-1] == budget:
                evaluations.append(checkpoint(history.extra["evaluation"], budget))
            history.extra["evaluations"] = evaluations
        history.extra["variance_clip_fraction"] = None  # SB3's exploration noise has no clip here
        # The evaluation throws were recorded too; keep the history to the training throws.
        for name in ("actions", "errors", "rewards", "hits"):
            del getattr(history, name)[training:]
        return history

    def _diverged(self, history: History, env, at: list[int], evaluations: list) -> TrainingDiverged:
        """:func:`agents.base.diverged` for this learner, on its evaluation grid."""
        grid = self._grid(env.observation_space)
        return diverged(self.algorithm, self.config.learning_rate, history, grid, at, evaluations)

    def _grid(self, box: gym.spaces.Space) -> np.ndarray:
        """The evaluation targets: an ``eval_grid`` x ``eval_grid`` grid over the target box (the
        observation's target part, in a step-based env), one target per row."""
        assert isinstance(box, gym.spaces.Box)
        low, high = box.low.astype(float), box.high.astype(float)
        if self.config.step_based:
            where = slice(*self.config.target_slice)
            low, high = low[where], high[where]
        return target_grid(low, high, self.config.eval_grid)

    def _throw(self, model, env: gym.Env, target, seed: int) -> dict:
        """The deterministic policy's throw at ``target``: its last step's info."""
        obs, _ = env.reset(seed=seed, options={"target": tuple(target)})
        while True:
            obs, _, terminated, truncated, info = env.step(model.predict(obs, deterministic=True)[0])
            if terminated or truncated or not self.config.step_based:
                return info

    def _evaluate(self, model, env, target: Any, seed: int) -> dict[str, Any]:
        if not isinstance(env, gym.Env):  # the vector adapter: evaluate on one sub-env's worth
            return self._evaluate_vector(model, env, target, seed)
        grid = self._grid(env.observation_space)
        errors, hits, one_step = [], [], []
        for t in grid:
            info = self._throw(model, env, t, seed)
            errors.append(info["error"] if info.get("valid", True) else float("inf"))
            hits.append(bool(info.get("hit", False)))
            one_step.append(hits[-1] and bool(info.get("valid_one_step", info.get("valid", True))))
        grid_errors = np.array(errors)
        out: dict[str, Any] = {
            "grid_targets": grid.tolist(),
            "grid_errors_m": [e if np.isfinite(e) else None for e in grid_errors.tolist()],
            "grid_hit_rate": float(np.mean(hits)),
            # A hit that is also valid by the one-step env's rule (step-based envs report it).
            "grid_hit_rate_one_step": float(np.mean(one_step)),
            "grid_median_error_m": float(np.median(grid_errors)),
        }
        if target is not None:
            info = self._throw(model, env, np.asarray(target, dtype=float), seed)
            out["target"] = list(np.asarray(target, dtype=float))
            out["target_error_m"] = (
                info["error"] if info.get("valid", True) and np.isfinite(info["error"]) else None
            )
            out["target_hit"] = bool(info.get("hit", False))
        return out

    def _evaluate_vector(self, model, venv, target: Any, seed: int) -> dict[str, Any]:
        """:meth:`_evaluate` through the vector env: the grid targets ``num_envs`` at a time
        (``reset(options={"targets": ...})``, as the batched throwing envs accept)."""
        grid = self._grid(venv.observation_space)
        wanted = list(grid) + ([] if target is None else [np.asarray(target, dtype=float)])
        k, errors, hits = venv.num_envs, [], []
        inner = venv.venv
        for lo in range(0, len(wanted), k):
            chunk = wanted[lo : lo + k]
            targets = np.stack(chunk + [chunk[-1]] * (k - len(chunk)))
            obs, _ = inner.reset(seed=seed, options={"targets": targets})
            actions = venv.env_action(model.predict(obs, deterministic=True)[0])
            final = inner.step(actions.astype(np.float32))[4]["final_info"]
            for i in range(len(chunk)):
                errors.append(float(final["error"][i]) if final["valid"][i] else float("inf"))
                hits.append(bool(final["hit"][i]))
        n = len(grid)
        grid_errors = np.array(errors[:n])
        out: dict[str, Any] = {
            "grid_targets": grid.tolist(),
            "grid_errors_m": [e if np.isfinite(e) else None for e in grid_errors.tolist()],
            "grid_hit_rate": float(np.mean(hits[:n])),
            "grid_median_error_m": float(np.median(grid_errors)),
        }
        if target is not None:
            out["target"] = list(np.asarray(target, dtype=float))
            out["target_error_m"] = errors[n] if np.isfinite(errors[n]) else None
            out["target_hit"] = hits[n]
        return out
