"""Helpers shared by the experiments: one PoWER/agent run as a cell, statistics, output files."""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import Any

import numpy as np

CMAES_BATCH = 8


def episodic_run(cell: dict[str, Any]) -> dict[str, Any]:
    """One per-target search: ``agent``, ``space``, ``env``, ``target``, ``seed``, ``budget``,
    ``init`` (``gpr``/``default``), optional ``codec`` and agent ``settings``."""
    import agents
    from benchmarks.spaces import initial_action, make_space

    # CMA-ES throws its generations through the batched vector env (same results as one by
    # one, tested; CMAES_BATCH throws per step).
    num_envs = CMAES_BATCH if cell["agent"] == "cmaes" else None
    env = make_space(cell["space"], cell["env"], codec=cell.get("codec"), num_envs=num_envs)
    target = tuple(cell["target"])
    init_env = cell.get("init_env", cell["env"])
    initial = initial_action(env, target, cell["init"], init_env)
    history = agents.make(cell["agent"], **cell.get("settings", {})).run(
        env, cell["budget"], seed=cell["seed"], target=target, initial=initial
    )
    errors = [e if np.isfinite(e) else None for e in history.errors]
    return {"throws_to_hit": history.throws_to_hit, "errors": errors, "throws": len(history)}


def best_so_far(errors: list[float | None], budget: int) -> np.ndarray:
    """Best error up to each iteration, held after a run stops (at its hit)."""
    e = np.array([np.inf if x is None else x for x in errors], dtype=float)
    out = np.minimum.accumulate(e) if len(e) else np.array([np.inf])
    return np.concatenate([out, np.full(max(0, budget - len(out)), out[-1])])[:budget]


def iterations(results: list[dict], budget: int) -> np.ndarray:
    """Throws to the first hit; a run without a hit counts as ``budget + 1`` (censored)."""
    return np.array([r["throws_to_hit"] or budget + 1 for r in results], dtype=float)


def bootstrap_ci(values: np.ndarray, seed: int = 0, n: int = 2000) -> tuple[float, float]:
    values = np.asarray(values, dtype=float)
    if len(values) < 2:
        return float(values.mean()), float(values.mean())
    rng = np.random.default_rng(seed)
    means = rng.choice(values, (n, len(values)), replace=True).mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def wilson_ci(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(centre - half), float(centre + half)


def write_csv(path: str | os.PathLike, rows: list[dict[str, Any]]) -> Path:
    from throwing_env.io import write_bytes_atomic

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(path, buffer.getvalue().encode())
    return Path(path)


def finite(x):
    """JSON-safe: inf/nan become None, numpy scalars plain floats."""
    if isinstance(x, dict):
        return {k: finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [finite(v) for v in x]
    if isinstance(x, np.ndarray):
        return finite(x.tolist())
    if isinstance(x, float | np.floating):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    return x
