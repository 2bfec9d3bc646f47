"""PoWER in the latent spaces of AE_s (trained on the simulated database D_s) and AE_g
(trained on the generalised database D_g) on the reality-gap env (paper Figures 7 bottom, 9),
on the comparison protocol (``benchmarks.protocol``, docs/results.md).

Both start from the same throw, the simulation's GPR throw for the target (GPR of D_AE),
executed as throw 1 in both spaces (it misses on the "real" env, so something is left to
learn); the search then starts from each codec's encoding of it. Exploration is in units of
D_s's spread in each latent space; PoWER's sigma is tuned per space with the same Optuna
budget on disjoint tuning targets. ``n_targets`` random targets x ``n_seeds`` runs, plus the
paper's 3 targets x ``paper_runs`` with the tuned values.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.experiments.common import (
    EpisodicProtocol,
    ExperimentConfig,
    SpaceChoice,
    episodic_protocol,
    iterations,
    make_runs,
    protocol_rows,
    protocol_summary,
    space_run,
    targets,
    write_csv,
    write_summary,
)
from benchmarks.plots import format_p, mark_paper, plot_profiles, pyplot, save_figure
from benchmarks.protocol import Run, run_search
from benchmarks.spaces import GAP_ENV, FirstThrow
from benchmarks.sweep import SweepRunner
from benchmarks.tuning import plot_sensitivity
from latent_wrappers.databases import RL_QUERIES

NAME = "sim-vs-generalised"
GAP = GAP_ENV
FIRST = FirstThrow("gpr")


@dataclass(frozen=True)
class Config(ExperimentConfig):
    paper_runs: int = 3
    """Runs per paper target (the paper: 3 targets x 3 runs), with the tuned values."""
    n_targets: int = 25
    """Random evaluation targets."""
    n_seeds: int = 4
    """Runs per random target (25 x 4 = 100 runs per latent space)."""
    budget: int = 60
    tune_targets: int = 10
    tune_trials: int = 20
    agent: str = "power"
    seed: int = 0
    scale_data: str = "D_s"
    """Database whose spread sets both spaces' exploration unit (the same throws for both)."""

    @classmethod
    def quick(cls) -> Config:
        """The CI-sized configuration (``--quick``): the same experiment with few cells and small budgets."""
        return cls(paper_runs=1, n_targets=2, n_seeds=2, budget=15, tune_targets=2, tune_trials=2)


SPACES = {
    "ae_s": SpaceChoice("latent", GAP, "AE_s"),
    "ae_g": SpaceChoice("latent", GAP, "AE_g"),
}


def cells(config: Config) -> list[Run]:
    """The evaluation runs at the agent's own defaults (``run`` uses the tuned value; an agent
    need not have a default of its tuned setting): what the CLI's progress bar counts."""
    settings: dict[str, float] = {}
    return [
        c
        for sp in SPACES.values()
        for c in make_runs(
            space_run(config.agent, sp, FIRST, config.budget, config.scale_data, (1.0, 0.3)),
            targets(config.seed, 9, config.n_targets),
            settings,
            range(config.n_seeds),
            0,
            config.seed,
        )
    ]


def run_cell(cell: Run) -> dict[str, Any]:
    """One per-target search (:func:`~benchmarks.protocol.run_search`): its per-run numbers as a dict."""
    return run_search(cell)


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    """Run the experiment ``config`` into folder ``out``; returns the summary (``sim-vs-generalised.json``).

    Finished cells are cached under ``out/cells``, so an interrupted run resumes where it
    stopped; ``backend`` (``"local"``, joblib, or ``"ray"``) and ``workers`` (None: every core)
    set where the cells run, and ``progress`` is called with 1 per finished cell. Also writes
    ``out/sim-vs-generalised.csv`` (one row per run), the figure and the tuning figure."""
    start = time.perf_counter()
    runner = SweepRunner(Path(out), backend, workers, progress)
    protocol = EpisodicProtocol(
        name=NAME,
        agent=config.agent,
        spaces=SPACES,
        first=FIRST,
        eval_targets=targets(config.seed, 9, config.n_targets),
        n_seeds=config.n_seeds,
        tune_targets=targets(config.seed, 10, config.tune_targets),
        tune_trials=config.tune_trials,
        budget=config.budget,
        scale_data=config.scale_data,
        seed=config.seed,
    )
    runs = episodic_protocol(protocol, runner)
    summary = {
        "config": asdict(config),
        **protocol_summary(runs, config.budget, [("ae_g", "ae_s")]),
        "paper_reference": {"finding": "AE_g faster than AE_s on the real robot"},
    }
    for label, r in runs.items():
        summary[f"first_throw_hits_{label}"] = float(np.mean(r["iterations"] == 1))
    # The paper's three targets, with the tuned values (not used for tuning).
    paper = {}
    for label, r in runs.items():
        first_run = r["cells"][0]
        cs = make_runs(first_run, RL_QUERIES, first_run.settings, range(config.paper_runs), 2, config.seed)
        paper[label] = iterations(runner.run(NAME, cs, run_search), config.budget)
    summary["paper_targets"] = {
        "targets": RL_QUERIES.tolist(),
        **{f"iterations_{k}": v.tolist() for k, v in paper.items()},
        **{f"mean_{k}": float(v.mean()) for k, v in paper.items()},
    }
    write_csv(out / f"{NAME}.csv", protocol_rows(runs))
    _plot(
        out / f"{NAME}.png",
        runs["ae_s"]["iterations"].ravel(),
        runs["ae_g"]["iterations"].ravel(),
        config.budget,
        p_value=summary["anova_p"],
    )
    plot_sensitivity(out / f"{NAME}-tuning.png", summary["tuned"], config.budget, f"{NAME}: {config.agent}")
    plot_profiles(out / f"{NAME}-profiles.png", [(f"{NAME}: {config.agent}", summary)])
    summary["wall_time_s"] = time.perf_counter() - start
    return write_summary(out, NAME, summary)


def _plot(path: Path, a: np.ndarray, b: np.ndarray, budget: int, p_value: float | None = None) -> None:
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
