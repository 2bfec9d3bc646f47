"""What every agent shares: the run history, the throw recorder, the episodic-search loop."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, SupportsFloat

import gymnasium as gym
import numpy as np


@dataclass
class History:
    """One row per throw, in order: the action executed (in the env's action coordinates), the
    landing error (m, ``inf`` when the throw was invalid), the reward and whether it hit."""

    actions: list[np.ndarray] = field(default_factory=list)
    errors: list[float] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    hits: list[bool] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)

    def record(self, action: np.ndarray, reward: SupportsFloat, info: dict) -> None:
        """Append one throw: ``action`` (copied), its reward and the env's ``info``.

        The error is ``info["error"]`` (m), or ``-reward`` when the info has none, and ``inf`` when
        ``info["valid"]`` is false; the hit is ``info["hit"]`` (false when missing)."""
        self.actions.append(np.asarray(action, dtype=float).copy())
        error = info.get("error", -float(reward))
        self.errors.append(float(error) if info.get("valid", True) else float("inf"))
        self.rewards.append(float(reward))
        self.hits.append(bool(info.get("hit", False)))

    def __len__(self) -> int:
        return len(self.errors)

    @property
    def throws_to_hit(self) -> int | None:
        """1-based index of the first hit, or ``None``."""
        return self.hits.index(True) + 1 if any(self.hits) else None

    @property
    def final_error(self) -> float:
        """Landing error (m) of the last throw; ``inf`` if it was invalid or nothing was thrown."""
        return self.errors[-1] if self.errors else float("inf")

    @property
    def best_error(self) -> float:
        """Smallest landing error (m) of all throws; ``inf`` if none was valid or nothing was thrown."""
        return min(self.errors) if self.errors else float("inf")

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready summary: the counts, the first hit, final and best error (m) and every row.

        Infinite errors become ``None``; the actions are left out; ``extra`` is merged in."""

        def finite(x: float) -> float | None:
            return x if np.isfinite(x) else None

        return {
            "throws": len(self),
            "throws_to_hit": self.throws_to_hit,
            "final_error_m": finite(self.final_error),
            "best_error_m": finite(self.best_error),
            "errors": [finite(e) for e in self.errors],
            "rewards": self.rewards,
            "hits": self.hits,
            **self.extra,
        }


Progress = Callable[[History], None]
"""Called with the history after every recorded throw."""


class TrainingDiverged(RuntimeError):
    """A learner's training diverged: its parameters became non-finite (NaN or inf), or a
    covariance stopped being positive definite, as a too large learning rate can make them.
    ``history`` holds the training throws made before; its ``extra["evaluation"]`` scores the
    diverged policy as landing at no target, so a caller that compares trainings (a tuning)
    can count it as one that did not land."""

    def __init__(self, message: str, history: History) -> None:
        super().__init__(message)
        self.history = history


class Agent(Protocol):
    """Anything ``agents.make`` returns. Callers pass everything after ``budget`` by keyword;
    an agent may take more keywords after these (``EpisodicSearcher.run``'s ``stop_at_hit``).
    The benchmarks pass a batched vector env when asked for more than one env; an agent that
    throws at one env only refuses it with a ``ValueError`` (``trpl`` does)."""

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
        """Throw at ``env`` for at most ``budget`` throws and return what was thrown.

        ``env``: a Gymnasium env (or a vector env) with a 1-D Box action space with finite
        bounds; ``budget``: the number of throws, a positive integer; ``seed``: seeds the agent
        and the first ``env.reset``; ``target``: ``(distance, height)`` in m to throw at (passed
        as ``reset(options={"target": ...})``), or ``None`` for the env's own targets;
        ``initial``: the first action, in the env's action coordinates (default: the box
        centre); ``progress``: called with the history after every throw; ``scale``: the
        exploration unit per action dimension (default: the box width). Returns a
        :class:`History` with one row per throw."""
        ...


def all_finite(network: Any) -> bool:
    """Whether every parameter of a torch module (anything with ``parameters()``) is finite."""
    return all(bool(p.isfinite().all()) for p in network.parameters())


def target_grid(low: np.ndarray, high: np.ndarray, n: int) -> np.ndarray:
    """The grid evaluation's targets: ``n`` points per axis of the box [``low``, ``high``]
    (``n`` x ``n`` for a target of two numbers), one target per row."""
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(low, high, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(low))


def checkpoint(evaluation: dict[str, Any], throws: int) -> dict[str, Any]:
    """One entry of ``history.extra["evaluations"]``: a grid evaluation after ``throws``."""
    return {
        "throws": throws,
        "grid_hit_rate": evaluation["grid_hit_rate"],
        "grid_hit_rate_one_step": evaluation.get("grid_hit_rate_one_step"),
        "grid_median_error_m": evaluation["grid_median_error_m"],
        "grid_landed": sum(e is not None for e in evaluation["grid_errors_m"]),
    }


def diverged(
    agent: str,
    learning_rate: float,
    history: History,
    grid: np.ndarray,
    at: list[int],
    evaluations: list,
    reason: str = "",
) -> TrainingDiverged:
    """The error for a training that diverged after ``len(history)`` throws: its networks became
    non-finite, or ``reason``. Its history keeps those throws; the policy is scored as landing
    at none of the ``grid`` targets, at the end and at every checkpoint of ``at`` it did not
    reach (``evaluations``: the checkpoints it reached)."""
    throws = len(history)
    none: dict[str, Any] = {
        "grid_targets": grid.tolist(),
        "grid_errors_m": [None] * len(grid),
        "grid_hit_rate": 0.0,
        "grid_hit_rate_one_step": 0.0,
        "grid_median_error_m": float("inf"),
    }
    history.extra["evaluation"] = none
    if at:
        history.extra["evaluations"] = evaluations + [checkpoint(none, k) for k in at[len(evaluations) :]]
    history.extra["diverged_after"] = throws
    history.extra["variance_clip_fraction"] = None
    return TrainingDiverged(
        f"{agent}'s training diverged after {throws} training throws "
        f"({reason or 'its networks became non-finite (NaN)'}): "
        f"the learning rate {learning_rate:g} is too large here; lower it",
        history,
    )


def check_budget(budget: int) -> int:
    """``budget`` as an ``int``; raises ``ValueError`` unless it is a positive whole number of throws."""
    if int(budget) != budget or budget < 1:
        raise ValueError(f"budget must be a positive integer number of throws, got {budget!r}")
    return int(budget)


def exploration_unit(space: gym.spaces.Box, scale: np.ndarray | None) -> np.ndarray:
    """The per-dimension unit of exploration: ``scale`` (set by the caller from data, in action
    units) or, when none is given, the box width (a fallback for spaces without data)."""
    span = (space.high - space.low).astype(float)
    if scale is None:
        return span
    unit = np.broadcast_to(np.asarray(scale, dtype=float), span.shape).copy()
    if not np.all(np.isfinite(unit)) or np.any(unit <= 0):
        raise ValueError(f"exploration scale must be positive and finite per dimension, got {scale}")
    return unit


def check_box(env: gym.Env | gym.vector.VectorEnv) -> gym.spaces.Box:
    """The (one sub-env's) action space, checked: a 1-D Box with finite bounds."""
    space = env.single_action_space if isinstance(env, gym.vector.VectorEnv) else env.action_space
    if not isinstance(space, gym.spaces.Box) or len(space.shape) != 1:
        raise ValueError(f"agents need a 1-D Box action space, got {space}")
    if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
        raise ValueError("agents need finite action bounds")
    return space


class EpisodicSearcher:
    """Base of per-target searchers (PoWER, CMA-ES): ``ask`` a throw, ``tell`` its reward.

    :meth:`run` throws at one fixed target until the first hit or the budget, with
    ``reset(options={"target": target})`` before every throw when a target is given.
    ``scale`` is the exploration unit per action dimension (the caller's, from data); the
    agent's own ``sigma`` multiplies it. Without one the box width is the unit.
    """

    def start(
        self, space: gym.spaces.Box, initial: np.ndarray | None, seed: int, scale: np.ndarray | None = None
    ) -> None:
        """Begin a new search; called by :meth:`run` before the first :meth:`ask`.

        ``space``: the env's (one sub-env's) action space, a 1-D Box with finite bounds; throws
        are clipped to it. ``initial``: the first throw's action ``(d,)``, in the space's
        coordinates, and the search's start (default: the box centre). ``seed``: seeds the
        searcher's random numbers (the same seed gives the same throws). ``scale``: the exploration
        unit per dimension ``(d,)`` or a scalar, positive and finite, which the config's ``sigma``
        multiplies (default: the box width). Raises ``ValueError`` if ``initial`` or ``scale`` has
        the wrong shape or is not finite. Discards the state of any earlier search."""
        raise NotImplementedError

    @property
    def clip_fraction(self) -> float | None:
        """Fraction of iterations at which the adapted exploration sat at a clip (None: no clip)."""
        return None

    def ask(self) -> np.ndarray:
        """The next action to throw, ``(d,)`` float, inside the bounds of the space given to :meth:`start`.

        The first ask of a search returns ``initial`` itself (clipped to the bounds). Every ask
        must be followed by a :meth:`tell` of that action's reward before the next one, except
        for the actions that one :meth:`ask_batch` returned together."""
        raise NotImplementedError

    def tell(self, action: np.ndarray, reward: float) -> None:
        """Report the ``reward`` (a float, higher is better; minus the landing error in m for the
        throwing envs) of an ``action`` that :meth:`ask` returned, in the order asked."""
        raise NotImplementedError

    def ask_batch(self, limit: int) -> list[np.ndarray]:
        """Up to ``limit`` throws that can be thrown before any of their rewards is told. The
        default is one: a sequential searcher (PoWER) asks after every tell."""
        return [self.ask()]

    @property
    def mean(self) -> np.ndarray:
        """The search distribution's current mean ``(d,)``, in the space's coordinates (a copy)."""
        raise NotImplementedError

    def run(
        self,
        env: gym.Env | gym.vector.VectorEnv,
        budget: int,
        seed: int = 0,
        target: Any = None,
        initial: np.ndarray | None = None,
        progress: Progress | None = None,
        scale: np.ndarray | None = None,
        stop_at_hit: bool = True,
    ) -> History:
        """Search at one target: :meth:`start`, then ask, throw and tell until the first hit or ``budget``.

        The arguments are those of :meth:`Agent.run`; ``stop_at_hit=False`` spends the whole
        budget. On a vector env each step throws one :meth:`ask_batch`. ``History.extra`` gets
        ``"final_mean"`` (the mean at the end) and ``"variance_clip_fraction"``
        (:attr:`clip_fraction`). Raises ``ValueError`` for a budget that is not a positive integer
        or an action space that is not a 1-D Box with finite bounds."""
        budget = check_budget(budget)
        space = check_box(env)
        self.start(space, initial, seed, scale)
        history = History()
        options = None if target is None else {"target": tuple(np.asarray(target, dtype=float))}
        if isinstance(env, gym.vector.VectorEnv):
            self._run_vector(env, space, budget, seed, options, history, progress, stop_at_hit)
            history.extra["final_mean"] = self.mean.tolist()
            return history
        env.reset(seed=seed, options=options)
        for _ in range(budget):
            action = self.ask()
            _, reward, terminated, truncated, info = env.step(action.astype(space.dtype))
            history.record(action, reward, info)
            self.tell(action, float(reward))
            if progress is not None:
                progress(history)
            if stop_at_hit and history.hits[-1]:
                break
            if terminated or truncated:
                env.reset(options=options)
        history.extra["final_mean"] = self.mean.tolist()
        history.extra["variance_clip_fraction"] = self.clip_fraction
        return history

    def _run_vector(self, env, space, budget, seed, options, history, progress, stop_at_hit) -> None:
        """:meth:`run` on a vector env: each step throws :meth:`ask_batch` actions at once
        (a CMA-ES generation), padded to ``num_envs`` with copies whose results are dropped.
        The same-step autoreset draws new targets, so a given target is set again each step."""
        k = env.num_envs
        env.reset(seed=seed, options=options)
        while len(history) < budget:
            batch = self.ask_batch(min(k, budget - len(history)))
            actions = np.stack(batch + [batch[-1]] * (k - len(batch))).astype(space.dtype)
            _, rewards, _, _, infos = env.step(actions)
            final = infos["final_info"]
            for i, action in enumerate(batch):
                info = {key: final[key][i] for key in ("valid", "error", "hit") if key in final}
                history.record(action, float(rewards[i]), info)
                self.tell(action, float(rewards[i]))
                if progress is not None:
                    progress(history)
                if stop_at_hit and history.hits[-1]:
                    return
            if options is not None:
                env.reset(options=options)
