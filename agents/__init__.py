"""Agents that learn throws in any 1-D Box action space, swappable by name.

``agents.make(name, **config)`` builds one: ``"power"`` and ``"cmaes"`` search per target
(ask/tell, stop at the first hit), ``"ppo"``, ``"sac"``, ``"td3"``, ``"a2c"`` (Stable-Baselines3)
learn one policy across targets. Every agent has ``run(env, budget, seed, target, initial)``
returning a :class:`~agents.base.History`. Agents know Gymnasium spaces and arrays only.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from agents.base import Agent, History

EPISODIC = ("power", "cmaes")
AGENTS = EPISODIC + ("ppo", "sac", "td3", "a2c")


def make(name: str, **config: Any) -> Agent:
    """Build an agent by name; keyword arguments are fields of its config dataclass."""
    if name == "power":
        from agents.power import PoWER, PoWERConfig

        return PoWER(_config(PoWERConfig, name, config))
    if name == "cmaes":
        from agents.cmaes import CMAES, CMAESConfig

        return CMAES(_config(CMAESConfig, name, config))
    if name in ("ppo", "sac", "td3", "a2c"):
        from agents.sb3 import SB3Agent, SB3Config

        return SB3Agent(name, _config(SB3Config, name, config))
    raise ValueError(f"unknown agent {name!r}; choose one of {AGENTS}")


def _config(cls, name: str, values: dict[str, Any]):
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"unknown setting(s) {unknown} for agent {name!r}; known: {sorted(known)}")
    return cls(**values)


__all__ = ["AGENTS", "EPISODIC", "Agent", "History", "make"]
