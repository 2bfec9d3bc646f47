"""PoWER in the full CDMP space against PoWER in the AE latent space (paper Figures 6, 7 top).

Random targets over the area, the same initial throw (the default throw) for all, a hit
within 0.09 m. Reports iterations to the first hit per target and space (mean, std, worst),
a one-way ANOVA on them (the paper: latent faster, p = 0.0457) and error-versus-iteration
curves with variance bands.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from benchmarks.experiments.common import best_so_far, episodic_run, finite, iterations, write_csv
from benchmarks.sweep import run_sweep

NAME = "latent-vs-cdmp"


@dataclass(frozen=True)
class Config:
    n_targets: int = 25
    """Random targets (the paper: 25)."""
    budget: int = 60
    """Throws per run; a run without a hit counts as budget + 1."""
    seed: int = 0
    env: str = "throwing/TalosThrow-v0"
    codec: str = "AE_s"
    """Latent space: the shipped AE (L = 4) trained on D_s."""

    @classmethod
    def quick(cls) -> Config:
        return cls(n_targets=4, budget=25)


def cells(config: Config) -> list[dict]:
    from throwing_env.env import TARGET_AREA

    targets = np.random.default_rng([config.seed, 25]).uniform(
        TARGET_AREA.low, TARGET_AREA.high, (config.n_targets, 2)
    )
    return [
        {
            "agent": "power",
            "space": space,
            "env": config.env,
            "target": t.tolist(),
            "seed": config.seed + i,
            "budget": config.budget,
            "init": "default",
            "codec": config.codec if space == "latent" else None,
        }
        for space in ("cdmp", "latent")
        for i, t in enumerate(targets)
    ]


run_cell = episodic_run


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    from scipy.stats import f_oneway

    start = time.perf_counter()
    cs = cells(config)
    results = run_sweep(NAME, cs, run_cell, out, backend, workers, progress)
    by_space = {
        s: [r for c, r in zip(cs, results, strict=True) if c["space"] == s] for s in ("cdmp", "latent")
    }
    its = {s: iterations(rs, config.budget) for s, rs in by_space.items()}
    anova = f_oneway(its["cdmp"], its["latent"])
    summary = {
        "config": asdict(config),
        "iterations_cdmp": its["cdmp"].tolist(),
        "iterations_latent": its["latent"].tolist(),
        "anova_p": float(anova.pvalue) if np.isfinite(anova.pvalue) else None,
        "paper": {"anova_p": 0.0457, "finding": "latent faster"},
        "wall_time_s": time.perf_counter() - start,
    }
    for s in ("cdmp", "latent"):
        summary[s] = {
            "mean": float(its[s].mean()),
            "std": float(its[s].std(ddof=1)) if len(its[s]) > 1 else 0.0,
            "worst": float(its[s].max()),
            "misses": int(np.sum(its[s] > config.budget)),
        }
    rows = [
        {
            "space": c["space"],
            "target_d": c["target"][0],
            "target_h": c["target"][1],
            "throws_to_hit": r["throws_to_hit"],
        }
        for c, r in zip(cs, results, strict=True)
    ]
    write_csv(out / f"{NAME}.csv", rows)
    _plot(out / f"{NAME}.png", by_space, config.budget, p_value=summary["anova_p"])
    from throwing_env.io import write_json_atomic

    write_json_atomic(out / f"{NAME}.json", finite(summary))
    return finite(summary)


def _plot(path: Path, by_space: dict[str, list[dict]], budget: int, p_value: float | None = None) -> None:
    """Median and interquartile band of the best error so far: quantiles, unlike mean +- std,
    never leave the range of errors that happened (a log axis cuts a negative mean - std)."""
    from benchmarks.plots import format_p, pyplot, readable_log_axis, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = np.arange(1, budget + 1)
    for space, color in (("cdmp", "tab:orange"), ("latent", "tab:blue")):
        curves = np.array([best_so_far(r["errors"], budget) for r in by_space[space]])
        curves = np.where(np.isfinite(curves), curves, np.nan)  # no valid throw yet
        q25, median, q75 = np.nanquantile(curves, [0.25, 0.5, 0.75], axis=0)
        n = len(curves)
        ax.plot(x, median, color=color, label=f"PoWER in {space} space: median, 25-75 % (n = {n})")
        ax.fill_between(x, q25, q75, color=color, alpha=0.2)
    ax.axhline(0.09, color="g", ls="--", label="hit radius 0.09 m")
    ax.set_yscale("log")
    readable_log_axis(ax, "y")
    ax.set_xlabel("iteration (throw)")
    ax.set_ylabel("best landing error so far (m)")
    ax.set_title(
        f"throws to the first hit, one-way ANOVA: p = {format_p(p_value)} (paper: p = 0.0457, latent faster)",
        fontsize=9,
    )
    ax.legend(fontsize=8)
    save_figure(fig, path)
