"""Agents that learn throws in any 1-D Box action space, swappable by name.

``agents.make(name, **config)`` builds one: ``"power"`` and ``"cmaes"`` search per target
(ask/tell, stop at the first hit), ``"ppo"``, ``"sac"``, ``"td3"``, ``"a2c"`` (Stable-Baselines3)
and ``"trpl"`` (a contextual Gaussian over the whole throw with trust-region projections) learn
one policy across targets. Every agent has ``run(env, budget, seed, target, initial,
progress, scale)`` returning a :class:`~agents.base.History`; ``scale`` is the exploration
unit per action dimension that the caller (the benchmark protocol) derives from data. Agents
know Gymnasium spaces and arrays only.

New agents: ``agents.register(name, factory)``, or an entry point in the group
``talos_throwing.agents`` (``name = "module:factory"``) of an installed package; the factory
takes the agent's settings as keyword arguments. A registered agent reaches the benchmarks'
worker processes (joblib, Ray) with every cell: see :func:`registered`. See the tutorial in
docs/tutorials.md.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from agents.base import Agent, History, TrainingDiverged
from agents.cmaes import CMAES, CMAESConfig
from agents.power import PoWER, PoWERConfig
from agents.sb3 import SB3Agent, SB3Config
from agents.sb3.sb3 import CLASSES as _SB3_CLASSES

EPISODIC = ("power", "cmaes")
SB3 = tuple(_SB3_CLASSES)
CONTEXTUAL = ("trpl",)
AGENTS = EPISODIC + SB3 + CONTEXTUAL
ENTRY_POINT_GROUP = "talos_throwing.agents"


@dataclass(frozen=True)
class AgentSpec:
    """How the benchmarks build, tune and score an agent.

    ``episodic``: a per-target searcher (throws to the first hit) rather than a policy trained
    across targets. ``tune``: the one setting the protocol tunes, with its search range
    (log-uniform)."""

    factory: Callable[..., Agent]
    episodic: bool = True
    tune: tuple[str, float, float] = ("sigma", 0.05, 10.0)


def _builtin(name: str) -> Callable[..., Agent]:
    def factory(**config: Any) -> Agent:
        if name == "power":
            return PoWER(_config(PoWERConfig, name, config))
        if name == "cmaes":
            return CMAES(_config(CMAESConfig, name, config))
        if name == "trpl":
            from agents.trpl import TRPL, TRPLConfig  # PyTorch: imported when built

            return TRPL(_config(TRPLConfig, name, config))
        return SB3Agent(name, _config(SB3Config, name, config))

    return factory


_REGISTRY: dict[str, AgentSpec] = {n: AgentSpec(_builtin(n)) for n in EPISODIC}
_REGISTRY.update({n: AgentSpec(_builtin(n), episodic=False, tune=("learning_rate", 1e-4, 1e-2)) for n in SB3})
# The trust region, not the learning rate, sets trpl's step (its bound is active at every update).
_REGISTRY["trpl"] = AgentSpec(_builtin("trpl"), episodic=False, tune=("mean_bound", 0.01, 1.0))
# What every process builds by itself (the built-ins, then installed entry points): the rest of
# the registry was registered in this process, and a worker must be sent it (see registered()).
_EVERYWHERE: dict[str, AgentSpec] = dict(_REGISTRY)
_entry_points_loaded = False


def register(
    name: str,
    factory: Callable[..., Agent],
    *,
    episodic: bool = True,
    tune: tuple[str, float, float] = ("sigma", 0.05, 10.0),
    replace: bool = False,
) -> None:
    """Make ``factory(**settings)`` available as agent ``name`` to :func:`make`, ``talos-throw
    learn --agent`` and ``bench agents-x-spaces --agents``. ``tune`` names the setting the
    protocol tunes and its range; the factory must accept it as a keyword."""
    if not isinstance(name, str) or not name or any(c in name for c in ", "):
        raise ValueError(f"agent name must be a non-empty string without commas or spaces, got {name!r}")
    if not callable(factory):
        raise ValueError(f"factory for agent {name!r} must be callable, got {factory!r}")
    setting, low, high = tune
    if not 0 < low < high:
        raise ValueError(f"tune range of agent {name!r} must satisfy 0 < low < high, got {tune}")
    if name in _REGISTRY and not replace:
        raise ValueError(f"agent {name!r} is already registered (pass replace=True to override)")
    _REGISTRY[name] = AgentSpec(factory, episodic, (str(setting), float(low), float(high)))


def registered() -> dict[str, AgentSpec]:
    """The agents registered in this process with :func:`register`, which a worker process
    does not know. The benchmark sweeps send them with every cell and :func:`install` them
    there; their factories must pickle with ``cloudpickle`` (classes and functions defined in
    ``__main__``, a notebook or an importable module do)."""
    return {n: s for n, s in _REGISTRY.items() if _EVERYWHERE.get(n) is not s}


def install(specs: dict[str, AgentSpec]) -> None:
    """Register ``specs`` (from :func:`registered` in another process), replacing any same name."""
    _REGISTRY.update(specs)


def _load_entry_points() -> None:
    global _entry_points_loaded
    if _entry_points_loaded:
        return
    _entry_points_loaded = True
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in _REGISTRY:
            continue
        loaded = ep.load()
        if isinstance(loaded, AgentSpec):
            _REGISTRY[ep.name] = loaded
        else:
            register(ep.name, loaded)
        _EVERYWHERE[ep.name] = _REGISTRY[ep.name]


def names() -> tuple[str, ...]:
    """Every agent name: the built-in ones, registered ones and installed entry points."""
    _load_entry_points()
    return tuple(_REGISTRY)


def spec(name: str) -> AgentSpec:
    """The :class:`AgentSpec` of agent ``name`` (built-in, registered or an installed entry point).

    Raises ``ValueError`` for an unknown name, listing the known ones."""
    _load_entry_points()
    if name not in _REGISTRY:
        raise ValueError(f"unknown agent {name!r}; choose one of {tuple(_REGISTRY)}")
    return _REGISTRY[name]


def is_episodic(name: str) -> bool:
    """Whether agent ``name`` is a per-target searcher (``AgentSpec.episodic``); ``ValueError`` if unknown."""
    return spec(name).episodic


def make(name: str, **config: Any) -> Agent:
    """Build an agent by name; keyword arguments are its settings (fields of its config)."""
    return spec(name).factory(**config)


def _config(cls, name: str, values: dict[str, Any]):
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown} for agent {name!r}; known: {sorted(known)}")
    return cls(**values)


__all__ = [
    "AGENTS",
    "CONTEXTUAL",
    "ENTRY_POINT_GROUP",
    "EPISODIC",
    "Agent",
    "AgentSpec",
    "History",
    "TrainingDiverged",
    "install",
    "is_episodic",
    "make",
    "names",
    "register",
    "registered",
    "spec",
]
