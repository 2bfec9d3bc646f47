"""PoWER in the latent spaces of AE_s (trained on the simulated database D_s) and AE_g
(trained on the generalised database D_g) on the reality-gap env (paper Figures 7 bottom, 9).

Both start from the same GPR throw, the simulation's (GPR of D_AE), which misses on the
"real" env and so leaves something to learn. The paper's 3 targets x 3 runs, plus a larger
run (``n_targets`` random targets x ``n_seeds``) with a one-way ANOVA on iterations to hit.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from benchmarks.experiments.common import episodic_run, finite, iterations, write_csv
from benchmarks.sweep import run_sweep

NAME = "sim-vs-generalised"
GAP = "throwing/TalosThrowRealityGap-v0"


@dataclass(frozen=True)
class Config:
    paper_runs: int = 3
    """Runs per paper target (the paper: 3 targets x 3 runs)."""
    n_targets: int = 50
    """Random targets of the larger run."""
    n_seeds: int = 4
    """Runs per random target (50 x 4 = 200 runs per latent space)."""
    budget: int = 60
    seed: int = 0

    @classmethod
    def quick(cls) -> Config:
        return cls(paper_runs=1, n_targets=2, n_seeds=1, budget=20)


def cells(config: Config) -> list[dict]:
    from latent_wrappers.databases import RL_QUERIES
    from throwing_env.env import TARGET_AREA

    random_targets = np.random.default_rng([config.seed, 9]).uniform(
        TARGET_AREA.low, TARGET_AREA.high, (config.n_targets, 2)
    )
    runs = [("paper", t, s) for t in RL_QUERIES for s in range(config.paper_runs)]
    runs += [("large", t, s) for t in random_targets for s in range(config.n_seeds)]
    return [
        {
            "agent": "power",
            "space": "latent",
            "codec": codec,
            "env": GAP,
            "init_env": "throwing/TalosThrow-v0",
            "target": np.asarray(t).tolist(),
            "seed": config.seed + 100 * s + i,
            "budget": config.budget,
            "init": "gpr",
            "set": which,
        }
        for codec in ("AE_s", "AE_g")
        for i, (which, t, s) in enumerate(runs)
    ]


run_cell = episodic_run


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    from scipy.stats import f_oneway

    start = time.perf_counter()
    cs = cells(config)
    results = run_sweep(NAME, cs, run_cell, out, backend, workers, progress)

    def its(codec: str, which: str | None = None) -> np.ndarray:
        rs = [
            r
            for c, r in zip(cs, results, strict=True)
            if c["codec"] == codec and (which is None or c["set"] == which)
        ]
        return iterations(rs, config.budget)

    summary: dict = {"config": asdict(config), "wall_time_s": None}
    for which, key in (("paper", "paper_targets"), ("large", "large_run")):
        a, b = its("AE_s", which), its("AE_g", which)
        p = f_oneway(a, b).pvalue if len(a) > 1 and len(b) > 1 and (a.std() + b.std()) > 0 else float("nan")
        summary[key] = {
            "iterations_ae_s": a.tolist(),
            "iterations_ae_g": b.tolist(),
            "mean_ae_s": float(a.mean()),
            "mean_ae_g": float(b.mean()),
            "anova_p": p,
        }
    a, b = its("AE_s"), its("AE_g")
    p = f_oneway(a, b).pvalue if (a.std() + b.std()) > 0 else float("nan")
    summary.update(
        {
            "iterations_ae_s": a.tolist(),
            "iterations_ae_g": b.tolist(),
            "anova_p": p,
            "first_throw_hits_ae_s": float(np.mean(a == 1)),
            "first_throw_hits_ae_g": float(np.mean(b == 1)),
            "paper_reference": {"finding": "AE_g faster than AE_s on the real robot"},
        }
    )
    summary["wall_time_s"] = time.perf_counter() - start
    write_csv(
        out / f"{NAME}.csv",
        [
            {
                "codec": c["codec"],
                "set": c["set"],
                "target_d": c["target"][0],
                "target_h": c["target"][1],
                "seed": c["seed"],
                "throws_to_hit": r["throws_to_hit"],
            }
            for c, r in zip(cs, results, strict=True)
        ],
    )
    _plot(out / f"{NAME}.png", a, b, config.budget, p_value=p)
    from throwing_env.io import write_json_atomic

    write_json_atomic(out / f"{NAME}.json", finite(summary))
    return finite(summary)


def _plot(path: Path, a: np.ndarray, b: np.ndarray, budget: int, p_value: float | None = None) -> None:
    from benchmarks.plots import format_p, mark_paper, pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    ax.boxplot(
        [a, b], tick_labels=[f"AE_s (simulated D_s)\nn = {len(a)}", f"AE_g (generalised D_g)\nn = {len(b)}"]
    )
    ax.axhline(budget + 1, color="r", ls=":", label="no hit within budget")
    # Section 4.2 (real robot, 3 targets x 3 runs): at most 14 throws with AE_s, 13 with AE_g.
    mark_paper(ax, [1, 2], [14, 13], "paper's worst case: 14 (AE_s), 13 (AE_g) throws")
    ax.set_ylabel("throws to the first hit (reality-gap env)")
    ax.set_title(f"one-way ANOVA: p = {format_p(p_value)} (paper: p > 0.05)", fontsize=9)
    ax.legend(fontsize=8)
    save_figure(fig, path)
