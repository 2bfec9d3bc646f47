"""Agents x action spaces: PoWER and CMA-ES (throws to a hit per target) and SB3 PPO, SAC,
TD3 (hit rate of the trained policy over a target grid) across the CDMP, AE latent, PCA
latent and GPR residual spaces, and the SB3 agents also on step-based joint control (the
``joint`` column: ``TalosThrowJoint``, budget in throws = episodes, same grid hit rate), with
95 % confidence intervals (bootstrap for means, Wilson for rates)."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.experiments.common import bootstrap_ci, episodic_run, finite, iterations, wilson_ci, write_csv
from benchmarks.spaces import SPACES, STEP_SPACES
from benchmarks.sweep import run_sweep

NAME = "agents-x-spaces"


@dataclass(frozen=True)
class Config:
    episodic_agents: tuple[str, ...] = ("power", "cmaes")
    sb3_agents: tuple[str, ...] = ("ppo", "sac", "td3")
    spaces: tuple[str, ...] = SPACES
    sb3_spaces: tuple[str, ...] = STEP_SPACES
    """Step-based spaces, for the SB3 agents only."""
    n_targets: int = 10
    budget: int = 60
    """Throws per episodic run."""
    sb3_budget: int = 2000
    """Training throws per SB3 run."""
    sb3_seeds: int = 1
    seed: int = 0
    env: str = "throwing/TalosThrow-v0"
    init: str = "default"
    """Episodic agents start from the default throw (the residual space from the GPR throw)."""
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def quick(cls) -> Config:
        return cls(
            sb3_agents=("ppo", "sac"), n_targets=2, budget=12, sb3_budget=64, spaces=("cdmp", "latent")
        )


def cells(config: Config) -> list[dict]:
    from throwing_env.env import TARGET_AREA

    targets = np.random.default_rng([config.seed, 3]).uniform(
        TARGET_AREA.low, TARGET_AREA.high, (config.n_targets, 2)
    )
    out = [
        {
            "kind": "episodic",
            "agent": a,
            "space": s,
            "env": config.env,
            "target": t.tolist(),
            "seed": config.seed + i,
            "budget": config.budget,
            "init": config.init,
        }
        for a in config.episodic_agents
        for s in config.spaces
        for i, t in enumerate(targets)
    ]
    out += [
        {
            "kind": "sb3",
            "agent": a,
            "space": s,
            "env": config.env,
            "seed": config.seed + k,
            "budget": config.sb3_budget,
        }
        for a in config.sb3_agents
        for s in config.spaces + config.sb3_spaces
        for k in range(config.sb3_seeds)
    ]
    return out


def run_cell(cell: dict) -> dict:
    if cell["kind"] == "episodic":
        return episodic_run(cell)
    import agents
    from benchmarks.spaces import make_space

    env = make_space(cell["space"], cell["env"])
    settings = {"step_based": True} if cell["space"] in STEP_SPACES else {}
    history = agents.make(cell["agent"], **settings).run(env, cell["budget"], seed=cell["seed"])
    ev = history.extra["evaluation"]
    return {
        "grid_hit_rate": ev["grid_hit_rate"],
        "grid_hits": int(round(ev["grid_hit_rate"] * len(ev["grid_targets"]))),
        "grid_n": len(ev["grid_targets"]),
        "grid_median_error_m": ev["grid_median_error_m"],
        "training_hits": int(sum(history.hits)),
    }


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    start = time.perf_counter()
    cs = cells(config)
    results = run_sweep(NAME, cs, run_cell, out, backend, workers, progress)
    table: dict[str, dict[str, Any]] = {}
    rows = []
    for agent in config.episodic_agents + config.sb3_agents:
        table[agent] = {}
        for space in config.spaces + (config.sb3_spaces if agent in config.sb3_agents else ()):
            rs = [r for c, r in zip(cs, results, strict=True) if c["agent"] == agent and c["space"] == space]
            if agent in config.episodic_agents:
                its = iterations(rs, config.budget)
                lo, hi = bootstrap_ci(its)
                entry = {
                    "mean_throws_to_hit": float(its.mean()),
                    "ci95": [lo, hi],
                    "worst": float(its.max()),
                    "misses": int(np.sum(its > config.budget)),
                    "per_target": its.tolist(),
                }
                value = f"{its.mean():.1f} [{lo:.1f}, {hi:.1f}]"
            else:
                hits, n = sum(r["grid_hits"] for r in rs), sum(r["grid_n"] for r in rs)
                lo, hi = wilson_ci(hits, n)
                entry = {
                    "hit_rate": hits / n,
                    "ci95": [lo, hi],
                    "median_error_m": float(np.median([r["grid_median_error_m"] for r in rs])),
                }
                value = f"{hits / n:.2f} [{lo:.2f}, {hi:.2f}]"
            table[agent][space] = entry
            rows.append(
                {
                    "agent": agent,
                    "space": space,
                    "metric": "throws_to_hit" if agent in config.episodic_agents else "hit_rate",
                    "value_ci95": value,
                }
            )
    summary = {"config": asdict(config), "table": table, "wall_time_s": time.perf_counter() - start}
    write_csv(out / f"{NAME}.csv", rows)
    from throwing_env.io import write_json_atomic

    write_json_atomic(out / f"{NAME}.json", finite(summary))
    return finite(summary)
