"""The comparison protocol shared by every experiment and ``talos-throw learn``.

- **Exploration in data units**: a space's exploration scale
  (:meth:`benchmarks.spaces.ActionSpace.exploration_scale`) is the per-dimension spread (std) of
  a database's throws in its own coordinates (CDMP: theta; latent/PCA: their encodings;
  residual: the throws minus the GPR throw for their landing point, in the residual's action
  units; tau-fixed: the weights). An agent's one scalar (PoWER's sigma, CMA-ES's sigma0)
  multiplies it; the box only clips.
- **The same first throw**: :class:`SameFirstThrow` executes one throw ``theta_0``
  (:class:`benchmarks.spaces.FirstThrow`) on the base env as throw 1 in every space; the agent
  starts from the space's point for it (:meth:`~benchmarks.spaces.ActionSpace.initial`), which
  is ``theta_0`` itself where the space represents it exactly.
- A run is a frozen dataclass: :class:`Run` (one per-target search, :func:`run_search`, with
  the per-run numbers the experiments aggregate: throws to hit, valid fraction, variance clip
  fraction, first error) or :class:`SB3Run` (one SB3 training, :func:`train_sb3`). Its
  :meth:`~Run.as_dict` is the JSON the sweeps cache it under.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import agents
from agents.base import Agent, History, Progress
from benchmarks.spaces import (
    DEFAULT_ENV,
    GAP_ENV,
    SCALE_FLOOR,
    FirstThrow,
    LatentSpace,
    default_theta,
    get_space,
    own_gpr,
)
from benchmarks.tuned_defaults import SHIPPED, lookup, tuned_envs

__all__ = [
    "EPISODIC_BUDGET",
    "SB3_BUDGET",
    "SCALE_FLOOR",
    "Learning",
    "LearningPlan",
    "Run",
    "SB3Run",
    "SameFirstThrow",
    "data_units",
    "plan_learning",
    "run_search",
    "train_sb3",
]

EPISODIC_BUDGET = 60
"""Throws per target of an episodic search."""
SB3_BUDGET = 2000
"""Training throws (episodes) of an SB3 policy."""
REFERENCE_TARGET = (1.0, 0.3)
"""Where a policy's start point is measured (:func:`data_units`; the same at every target)."""


def default_scale_data(env_id: str) -> str:
    """The database whose spread is the exploration unit on an env: D_s on the reality gap
    (the simulated throws the codecs were trained on), else D_AE."""
    return "D_s" if env_id == GAP_ENV else "D_AE"


class SameFirstThrow(gym.Wrapper):
    """Executes ``theta_0`` on the base (CDMP) env as the first throw, whatever the agent asks;
    later throws go through the space as usual. The agent is told the reward of ``theta_0`` for
    its first action (its representation of ``theta_0``)."""

    def __init__(self, env: gym.Env, base: gym.Env, theta0: np.ndarray) -> None:
        super().__init__(env)
        self.base, self.theta0, self.done_first = base, np.asarray(theta0, dtype=np.float32), False

    def step(self, action):
        if self.done_first:
            return self.env.step(action)
        self.done_first = True
        obs, reward, terminated, truncated, info = self.base.step(self.theta0)
        info["theta"] = self.theta0.astype(float)
        return obs, reward, terminated, truncated, info


def _json_dict(run: Any, optional: tuple[str, ...]) -> dict[str, Any]:
    """``run``'s fields as a dict, without the ``optional`` ones that are None."""
    out = dataclasses.asdict(run)
    return {k: v for k, v in out.items() if not (k in optional and v is None)}


@dataclass(frozen=True)
class Run:
    """One per-target search of an episodic agent (a sweep cell)."""

    agent: str
    space: str
    """A name in ``benchmarks.spaces.REGISTRY``."""
    env: str
    """The base env id."""
    codec: str | None
    """The space's codec (None: its default)."""
    budget: int
    """Throws at most (the run stops at its first hit)."""
    first: str
    """The first throw's kind (:class:`~benchmarks.spaces.FirstThrow`)."""
    scale: list[float]
    """The exploration scale (the space's, from data)."""
    target: list[float] = field(default_factory=list)
    seed: int = 0
    settings: dict[str, Any] = field(default_factory=dict)
    """The agent's settings (its tuned scalar)."""
    first_codec: str | None = None
    """``roundtrip`` first throws: the codec of the round trip."""
    gpr: str | None = None
    """The residual space's base GPR instead of the env's own (written only when given)."""
    first_gpr: str | None = None
    """``gpr`` first throws: the GPR, when not ``gpr_ae`` (written only when given)."""
    physics: dict[str, Any] | None = None
    """Overrides of the base env's physics (``gym.make(env, physics=...)``; written only when
    given): the robot the search runs on, while codecs, GPRs and data stay the nominal ones."""
    unwritten: tuple[str, ...] = ()
    """Fields left out of :meth:`as_dict` when None, besides ``gpr``, ``first_gpr`` and
    ``physics``: the JSON
    is the cache key of the run and of its tuning study, so a sweep keeps the keys its cells
    were stored under."""

    def as_dict(self) -> dict[str, Any]:
        """The run's fields as a JSON-ready dict: the cell's cache key, so ``gpr``, ``first_gpr``,
        ``physics`` and the ``unwritten`` fields are left out when None."""
        out = _json_dict(self, ("gpr", "first_gpr", "physics", *self.unwritten))
        del out["unwritten"]
        return out

    @property
    def first_throw(self) -> FirstThrow:
        """The search's start: :class:`~benchmarks.spaces.FirstThrow` of ``first``, ``first_codec``
        (and ``first_gpr``), with the codec and GPR files of ``env``'s version."""
        if self.first_gpr is None:
            return FirstThrow(self.first, self.first_codec).on(self.env)
        return FirstThrow(self.first, self.first_codec, self.first_gpr).on(self.env)

    def identity(self) -> dict[str, Any]:
        """What every run of this agent in this space shares (the tuning's identity)."""
        return {k: v for k, v in self.as_dict().items() if k not in ("target", "seed", "settings")}


@dataclass(frozen=True)
class SB3Run:
    """One SB3 training run (a sweep cell): on a one-step space in data units (``first``,
    ``first_codec`` and ``scale_data`` given, :func:`data_units`), on a step-based space without."""

    agent: str
    space: str
    env: str
    seed: int
    budget: int
    """Training throws (episodes)."""
    settings: dict[str, Any] = field(default_factory=dict)
    first: str | None = None
    first_codec: str | None = None
    scale_data: str | None = None
    kind: str = "sb3"

    def as_dict(self) -> dict[str, Any]:
        """The run's fields as a JSON-ready dict (its cache key); data-unit fields left out when None."""
        return _json_dict(self, ("first", "first_codec", "scale_data"))

    @classmethod
    def of(
        cls,
        agent: str,
        space: str,
        env: str,
        seed: int,
        budget: int,
        settings: dict[str, Any],
        first: FirstThrow,
        scale_data: str,
    ) -> SB3Run:
        """The run; on a one-step space in data units around ``first`` (``scale_data``'s spread;
        the residual space's own start, its zero, instead: :meth:`ActionSpace.start`)."""
        sp = get_space(space)
        if sp.step_based:
            return cls(agent, space, env, seed, budget, settings)
        first = sp.start(first, env)
        return cls(agent, space, env, seed, budget, settings, first.kind, first.codec, scale_data)


def data_units(space: str, env_id: str, first: FirstThrow, scale_data: str) -> tuple[np.ndarray, np.ndarray]:
    """A policy's data units on a one-step space (SB3 across targets): the space's point for
    the first throw (:meth:`ActionSpace.start`) and ``scale_data``'s spread there. One policy
    serves every target, so that point must be the same at every target: a first throw that
    does not depend on the target (``"roundtrip"`` or ``"default"``), or the zero of a space
    that :attr:`~benchmarks.spaces.ActionSpace.starts_at_zero` (the residual space's: the GPR's
    throw for each target)."""
    sp = get_space(space)
    first = sp.start(first, env_id)
    if first.kind == "gpr" and not sp.starts_at_zero:
        raise ValueError("a policy across targets needs a first throw that does not depend on the target")
    env = sp.make(env_id, first=first.theta(REFERENCE_TARGET))
    return sp.initial(env, first, REFERENCE_TARGET), sp.exploration_scale(env, scale_data)


def train_sb3(run: SB3Run, progress: Progress | None = None) -> History:
    """One SB3 training run: in data units (:func:`data_units`) on a one-step space, on the
    step-based twin otherwise. Returns the agent's history (its ``extra["evaluation"]`` holds
    the grid evaluation). A training that diverged (:class:`~agents.base.TrainingDiverged`:
    non-finite networks, or ``trpl``'s covariance no longer positive definite) returns the
    history it made, its policy scored as landing at no grid target and
    ``extra["diverged_after"]`` the throws before it diverged."""
    import torch  # an SB3 dependency, heavy: imported when training

    # One thread: the networks are tiny, so more threads only spin (badly so on a busy machine).
    torch.set_num_threads(1)
    sp = get_space(run.space)
    env = sp.make(run.env)
    settings = dict(run.settings, **({"step_based": True} if sp.step_based else {}))
    initial = scale = None
    if not sp.step_based:
        assert run.first is not None and run.scale_data is not None
        initial, scale = data_units(
            run.space, run.env, FirstThrow(run.first, run.first_codec), run.scale_data
        )
    try:
        return agents.make(run.agent, **settings).run(
            env, run.budget, seed=run.seed, initial=initial, scale=scale, progress=progress
        )
    except agents.TrainingDiverged as diverged:  # scored as landing nowhere (a tuning goes on)
        return diverged.history


def search_start(space: str, env: gym.Env, first: FirstThrow, target: Any, codec: str | None) -> np.ndarray:
    """Where a search in ``space`` (its env ``env``, codec ``codec``) starts for ``first``: the
    first throw's point, clipped to the box. The latent space's own codec represents a round
    trip through it exactly: there the search starts at the encoding of the throw it came from."""
    same_codec = first.kind == "roundtrip" and space == "latent" and codec == first.codec
    return get_space(space).initial(env, first, target, default_theta() if same_codec else None)


def run_search(run: Run) -> dict[str, Any]:
    """One per-target search under the protocol's rules; the per-run numbers."""
    target = tuple(run.target)
    first = run.first_throw
    theta0 = first.theta(target)
    sp = get_space(run.space)
    physics: dict[str, Any] = {} if run.physics is None else {"physics": dict(run.physics)}
    space_env = sp.make(run.env, run.codec, gpr=run.gpr, first=theta0, **physics)
    assert isinstance(space_env, gym.Env)
    env = SameFirstThrow(space_env, sp.cdmp_env(space_env), theta0)
    # The latent space's own codec represents the round trip exactly: start at the encoding of
    # the throw it came from.
    history = agents.make(run.agent, **run.settings).run(
        env,
        run.budget,
        seed=run.seed,
        target=target,
        initial=search_start(run.space, space_env, first, target, run.codec),
        scale=np.asarray(run.scale, dtype=float),
    )
    errors = [e if np.isfinite(e) else None for e in history.errors]
    explored = errors[1:]
    return {
        "throws_to_hit": history.throws_to_hit,
        "errors": errors,
        "throws": len(history),
        "first_throw_error": errors[0],
        "valid_throws": sum(e is not None for e in explored),
        "exploration_throws": len(explored),
        "variance_clip_fraction": history.extra.get("variance_clip_fraction"),
    }


@dataclass(frozen=True)
class Learning:
    """One learning run of an agent in a space (``talos-throw learn``)."""

    agent: str = "power"
    space: str = "latent"
    target: tuple[float, float] = (1.0, 0.3)
    """The target (m); for SB3 agents the evaluation target."""
    env: str = DEFAULT_ENV
    init: str = "roundtrip"
    """The first throw (:class:`~benchmarks.spaces.FirstThrow`): ``"roundtrip"``, the protocol's
    decode(clip(encode(default throw))) through AE_s (the code clipped to its latent box), the
    same throw in every space; ``"default"``, the
    default throw; ``"gpr"``, the env's own GPR throw for the target. The residual space always
    starts at its zero, the GPR throw."""
    seed: int = 0
    tuned: float | None = None
    """The agent's own tuned setting (``agents.spec(agent).tune``); None: the shipped benchmark
    value, else the agent's default. The cell's other tuned settings (SB3's initial noise on a
    one-step space) come from the shipped values either way."""
    scale_data: str | None = None
    """The database whose spread is the exploration unit (None: :func:`default_scale_data`)."""
    budget: int | None = None
    """Throws (None: :data:`EPISODIC_BUDGET` or :data:`SB3_BUDGET`)."""
    n_envs: int = 1
    """Throws per step through the batched vector env."""


@dataclass(frozen=True)
class LearningPlan:
    """A :class:`Learning` resolved and checked, ready to :meth:`run`."""

    learning: Learning
    agent: Agent
    episodic: bool
    settings: dict[str, Any]
    origin: str
    """Where the settings came from, for the user."""
    budget: int
    env: gym.Env
    """The env in the space (its first throw validated the target)."""
    run_env: gym.Env | gym.vector.VectorEnv
    """What the agent throws in (the batched env with ``n_envs > 1``)."""
    initial: np.ndarray | None
    scale_data: str | None
    scale: np.ndarray | None
    start: str = ""
    """The first throw and where the search starts, for the user."""

    def run(self, progress: Progress | None = None) -> tuple[History, dict[str, Any]]:
        """The agent's history and the run's result record."""
        lr = self.learning
        history = self.agent.run(
            self.run_env,
            self.budget,
            seed=lr.seed,
            target=lr.target,
            initial=self.initial,
            progress=progress,
            scale=self.scale,
        )
        result = {
            "agent": lr.agent,
            "space": lr.space,
            "env": lr.env,
            "target": list(lr.target),
            "seed": lr.seed,
            "budget": self.budget,
            "settings": self.settings,
            "exploration_scale": None if self.scale is None else self.scale.tolist(),
            "scale_data": self.scale_data,
            **history.as_dict(),
        }
        if not self.episodic:  # SB3: the final error is the trained policy's throw at the target
            evaluation = history.extra["evaluation"]
            result["final_error_m"] = evaluation["target_error_m"]
            result["target_hit"] = evaluation["target_hit"]
        result.pop("final_mean", None)
        return history, result


def _tuned_settings(lr: Learning, setting: str) -> tuple[dict[str, Any], str]:
    """The agent's tuned settings and where they came from: every setting the benchmarks tuned
    for (agent, space, env) (SB3 on a one-step space: its learning rate and initial noise),
    ``--tuned`` replacing the agent's own ``setting``; none tuned: the agent's own defaults (a
    value tuned on another env or env version, e.g. on ``-v2`` for a ``-v3`` id, is named but
    not used)."""
    entries = lookup(lr.agent, lr.space, lr.env)
    settings = {name: e["value"] for name, e in entries.items()}
    words = []
    for name, e in entries.items():
        overrides = ", --tuned overrides" if name == setting else ""
        # A flat curve's value is one point of a plateau: say so rather than present it as the optimum.
        flat = e["flat_range"]  # set exactly when the curve is flat (check_entries)
        plateau = f"; its tuning curve is flat over {flat[0]:.3g}-{flat[1]:.3g}" if flat else ""
        source = f"tuned by {e['source']}{plateau}; {SHIPPED.name}{overrides}"
        words.append(f"{name} = {e['value']:.3g} ({source})")
    if lr.tuned is not None:
        settings[setting] = lr.tuned
        words = [w for w in words if not w.startswith(f"{setting} =")]
        words.append(f"{setting} = {lr.tuned:.3g} (--tuned)")
    elif setting not in entries:
        where = f"{lr.agent} / {lr.space} / {lr.env}"
        others = [e for e in tuned_envs(lr.agent, lr.space) if e != lr.env]
        elsewhere = f"; tuned on {', '.join(others)} only, not used here" if others else ""
        words.append(f"{setting}: the agent's default (no tuning exists for {where} yet{elsewhere})")
    return settings, "; ".join(words)


def plan_learning(lr: Learning) -> LearningPlan:
    """The protocol's rules for one learning run: the tuned settings (SB3 on a one-step space:
    its learning rate and its initial noise in data units, tuned together), the budget, the env,
    the first throw and the exploration scale (the data's spread in this space's coordinates,
    around the first throw; SB3 on one-step spaces too: its [-1, 1] actions are in those units)."""
    spec = agents.spec(lr.agent)
    sp = get_space(lr.space)
    settings, origin = _tuned_settings(lr, spec.tune[0])
    if spec.episodic and sp.step_based:
        raise ValueError(f"the {lr.space} space is step-based: use an SB3 agent (ppo, sac, td3, a2c)")
    if not spec.episodic and not sp.step_based and "exploration" not in settings:
        origin += "; exploration: the agent's default initial noise (not tuned for this cell)"
    agent = agents.make(lr.agent, **settings, **({"step_based": True} if sp.step_based else {}))
    budget = lr.budget if lr.budget is not None else (EPISODIC_BUDGET if spec.episodic else SB3_BUDGET)
    if budget < 1:
        raise ValueError(f"--budget must be a positive number of throws, got {budget}")
    if lr.n_envs < 1:
        raise ValueError(f"--n-envs must be >= 1, got {lr.n_envs}")
    if lr.init not in INITS:
        raise ValueError(f"--init must be one of {', '.join(INITS)}, got {lr.init!r}")
    env = sp.make(lr.env)
    assert isinstance(env, gym.Env)
    env.reset(options={"target": lr.target})  # validates the target before any learning
    # The batched vector env for the run itself (PoWER asks one throw at a time: no gain).
    run_env: gym.Env | gym.vector.VectorEnv = sp.make(lr.env, num_envs=lr.n_envs) if lr.n_envs > 1 else env
    initial = scale = scale_data = None
    start = "first throw: none (a step-based space)"
    if not sp.step_based:
        first = sp.start(_first(lr), lr.env)  # the residual space: its zero, the GPR throw
        codec = sp.codec(lr.env, None) if isinstance(sp, LatentSpace) else None
        initial = search_start(lr.space, env, first, lr.target, codec)
        scale_data = lr.scale_data or default_scale_data(lr.env)
        scale = sp.exploration_scale(env, scale_data)
        start = f"first throw: {first.kind} ({_FIRST_WORDS[first.kind]}"
        start += "; the residual space's zero)" if lr.space == "residual" and lr.init != "gpr" else ")"
        if spec.episodic and lr.n_envs == 1:
            # The protocol's rule: the first throw is theta_0 itself in every space (an encoding
            # that a space decodes to another throw would start each space elsewhere).
            run_env = SameFirstThrow(env, sp.cdmp_env(env), first.theta(lr.target))
        elif spec.episodic:
            start += ", decoded through the space (--n-envs > 1)"
    return LearningPlan(
        lr, agent, spec.episodic, settings, origin, budget, env, run_env, initial, scale_data, scale, start
    )


INITS = ("roundtrip", "default", "gpr")
"""``talos-throw learn --init``: the first throws it takes (:class:`~benchmarks.spaces.FirstThrow`)."""
_FIRST_WORDS = {
    "roundtrip": "decode(clip(encode(default throw))) through AE_s, the protocol's, the same in every space",
    "default": "the default throw",
    "gpr": "the GPR throw for the target",
}


def _first(lr: Learning) -> FirstThrow:
    if lr.init == "gpr":
        return FirstThrow("gpr", gpr=own_gpr(lr.env))
    return FirstThrow(lr.init)


def first_throw(kind: str, target: Any, codec: str | None = None) -> np.ndarray:
    """Deprecated: ``FirstThrow(kind, codec).theta(target)``."""
    warnings.warn(
        "first_throw is deprecated: use FirstThrow(kind, codec).theta(target)", DeprecationWarning, 2
    )
    return FirstThrow(kind, codec).theta(target)


def __getattr__(name: str) -> Any:
    if name == "exploration_scale":  # deprecated, warns when called
        from benchmarks.spaces import exploration_scale

        return exploration_scale
    if name == "FixedTauWrapper":
        from latent_wrappers.wrappers import FixedTauWrapper

        warnings.warn(
            "benchmarks.protocol.FixedTauWrapper moved to latent_wrappers.wrappers", DeprecationWarning, 2
        )
        return FixedTauWrapper
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
