"""The paper's comparison (Figures 6, 7 top) as an ablation ladder: PoWER (or any episodic agent)
in the full CDMP space, then with the data's covariance, then reduced to L = 4 linearly (PCA),
then non-linearly (the AE latent space), on the comparison protocol (``benchmarks.protocol``).

| rung | what it adds |
| --- | --- |
| ``cdmp`` | the full 76-D space, independent exploration per parameter |
| ``cdmp_cov`` | data-shaped exploration: the same 76-D space in D_AE's whitened coordinates |
| ``pca`` | dimension reduction to L = 4 (linear) |
| ``latent`` | the autoencoder's non-linearity (AE_s, L = 4) |
| ``tau_fixed`` | a control: the CDMP weights with tau held at theta_0's |

Every rung starts from the same throw, theta_0 = decode(clip(encode(default throw)))
through AE_s, the code clipped to the latent box (a throw the latent space represents
exactly), explores in units of D_AE's spread in its own coordinates, and has the agent's
scalar tuned with the same Optuna budget on tuning targets disjoint from the evaluation targets.
A hit is within 0.09 m; a miss counts as budget + 1.
The unit of the statistics is the target (``benchmarks.stats``): for each adjacent pair of
rungs, ``ladder`` holds the IQM ratio with a two-level bootstrap CI, the paired Wilcoxon test
and the targets better / tied / worse; ANOVA (the paper: latent faster, p = 0.0457) and
Mann-Whitney U stay beside them, unpaired. A budget curve runs each rung longer on fewer
targets (hits within 60 / 200 / 600 throws) to show whether the full space catches up.

Targets come from three random streams of ``seed``, disjoint from each other: evaluation
(stream 25), tuning (26) and held-out (27). A tuning whose curve is flat
(``benchmarks.tuning``: values indistinguishable from the best over more than a factor 2) chose
an arbitrary point of a plateau, so the ladder runs again at both ends of each flat range
(``flat_ends``; the other rungs stay at their tuned values) and each step says whether its
verdict (the IQM ratio's CI above 1, below 1 or across it: undecided) holds across the range.
The held-out run throws each rung at the shipped tuned defaults (those ``talos-throw learn``
uses: one tuning per cell, ``benchmarks.tuned_defaults``; this run's tuning where none is
shipped; the agent's default in an untuned run, ``tune_trials=0``) on fresh targets of stream
27, paired by target.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.experiments.common import (
    EpisodicProtocol,
    ExperimentConfig,
    SpaceChoice,
    best_so_far,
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
from benchmarks.plots import format_p, plot_profiles, pyplot, readable_log_axis, save_figure
from benchmarks.protocol import Run, run_search
from benchmarks.spaces import DEFAULT_ENV, FirstThrow
from benchmarks.stats import paired_by_target, two_level_bootstrap
from benchmarks.sweep import SweepRunner
from benchmarks.tuned_defaults import lookup, write_tuned
from benchmarks.tuning import plot_sensitivity

NAME = "latent-vs-cdmp"
LABELS = ("cdmp", "cdmp_cov", "pca", "latent", "tau_fixed")
#: Adjacent rungs ("a against b", what a adds) and the control.
LADDER = (
    ("cdmp_cov", "cdmp", "data-shaped exploration (whitened coordinates, still 76-D)"),
    ("pca", "cdmp_cov", "dimension reduction to L = 4 (PCA)"),
    ("latent", "pca", "the autoencoder's non-linearity (L = 4)"),
    ("tau_fixed", "cdmp", "control: tau held, the 75 weights searched"),
)
#: The held-out run's steps: the ladder's without the control, and the whole ladder at once.
HELDOUT_STEPS = (*LADDER[:3], ("latent", "cdmp", "all three (the headline)"))
EVAL_STREAM, TUNE_STREAM, HELDOUT_STREAM = 25, 26, 27
"""The target streams of ``seed`` (:func:`~benchmarks.experiments.common.targets`)."""


@dataclass(frozen=True)
class Config(ExperimentConfig):
    n_targets: int = 50
    """Random evaluation targets (the paper: 25; 50 for target-level statistics)."""
    n_seeds: int = 4
    """Runs per evaluation target (50 x 4 = 200 runs per rung)."""
    budget: int = 60
    """Throws per run; a run without a hit counts as budget + 1."""
    tune_targets: int = 10
    """Tuning targets (one run each per trial), disjoint from the evaluation targets."""
    tune_trials: int = 20
    """Optuna trials per space (the same for every space)."""
    agent: str = "power"
    seed: int = 0
    env: str = DEFAULT_ENV
    codec: str = "AE_s"
    """Latent space: the shipped AE (L = 4) trained on D_s."""
    scale_data: str = "D_AE"
    """Database whose spread sets every space's exploration unit."""
    curve_budgets: tuple[int, ...] = (60, 200, 600)
    """Budget curve: hits within each of these throws, from runs as long as the largest (an
    agent that does not know its budget makes the same throws in a shorter run)."""
    curve_targets: int = 10
    """Evaluation targets of the budget curve (the first ones of the evaluation set)."""
    curve_seeds: int = 2
    """Runs per target of the budget curve (seeds disjoint from the evaluation runs')."""
    flat_ends: bool = True
    """Where a rung's tuning curve is flat, run the ladder again at both ends of its flat range."""
    heldout_targets: int = 16
    """Held-out targets (a stream of their own, disjoint from the tuning and evaluation targets),
    thrown at the shipped tuned defaults (an untuned run, ``tune_trials=0``: at the agent's
    default; 0: no held-out run)."""
    heldout_seeds: int = 2
    """Runs per held-out target."""

    @classmethod
    def quick(cls) -> Config:
        """The CI-sized configuration (``--quick``): the same experiment with few cells and small budgets."""
        return cls(
            n_targets=2,
            n_seeds=2,
            budget=15,
            tune_targets=2,
            tune_trials=2,
            curve_budgets=(15, 30),
            curve_targets=2,
            curve_seeds=1,
            heldout_targets=3,
            heldout_seeds=1,
        )


def _spaces(config: Config) -> dict[str, SpaceChoice]:
    return {
        "cdmp": SpaceChoice("cdmp", config.env),
        "cdmp_cov": SpaceChoice("cdmp_cov", config.env),
        "pca": SpaceChoice("pca", config.env),
        "latent": SpaceChoice("latent", config.env, config.codec),
        "tau_fixed": SpaceChoice("tau-fixed", config.env),
    }


def cells(config: Config) -> list[Run]:
    """The evaluation runs at the agent's own defaults (``run`` uses the tuned value; an agent
    need not have a default of its tuned setting): what the CLI's progress bar counts."""
    settings: dict[str, float] = {}
    return [
        c
        for sp in _spaces(config).values()
        for c in make_runs(
            space_run(config.agent, sp, _first(config), config.budget, config.scale_data, (1.0, 0.3)),
            targets(config.seed, EVAL_STREAM, config.n_targets),
            settings,
            range(config.n_seeds),
            0,
            config.seed,
        )
    ]


def _first(config: Config) -> FirstThrow:
    return FirstThrow("roundtrip", config.codec)


def run_cell(cell: Run) -> dict[str, Any]:
    """One per-target search (:func:`~benchmarks.protocol.run_search`): its per-run numbers as a dict."""
    return run_search(cell)


def protocol(config: Config) -> EpisodicProtocol:
    """The ladder's protocol: its rungs, first throw, targets and tuning."""
    return EpisodicProtocol(
        name=NAME,
        agent=config.agent,
        spaces=_spaces(config),
        first=_first(config),
        eval_targets=targets(config.seed, EVAL_STREAM, config.n_targets),
        n_seeds=config.n_seeds,
        tune_targets=targets(config.seed, TUNE_STREAM, config.tune_targets),
        tune_trials=config.tune_trials,
        budget=config.budget,
        scale_data=config.scale_data,
        seed=config.seed,
    )


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    """Run the experiment ``config`` into folder ``out``; returns the summary (``latent-vs-cdmp.json``).

    Finished cells are cached under ``out/cells``, so an interrupted run resumes where it
    stopped; ``backend`` (``"local"``, joblib, or ``"ray"``) and ``workers`` (None: every core)
    set where the cells run, and ``progress`` is called with 1 per finished cell. Also writes
    ``out/latent-vs-cdmp.csv`` (one row per run), the figures and
    ``out/tuned-defaults.json``."""
    start = time.perf_counter()
    runner = SweepRunner(Path(out), backend, workers, progress)
    runs = episodic_protocol(protocol(config), runner)
    summary = {
        "config": asdict(config),
        **protocol_summary(runs, config.budget, [(a, b) for a, b, _ in LADDER]),
        "paper": {"anova_p": 0.0457, "finding": "latent faster"},
    }
    summary["ladder"] = [
        {"rung": a, "against": b, "adds": adds, **summary["paired"][f"{a}_vs_{b}"]} for a, b, adds in LADDER
    ]
    summary["flat_range"] = {k: r["tuned"].get("flat_range") for k, r in runs.items()}
    _flat_ends(config, runs, runner, summary)
    summary["heldout"] = _heldout(config, runs, runner)
    summary["budget_curve"] = _budget_curve(config, runs, runner)
    write_csv(out / f"{NAME}.csv", protocol_rows(runs))
    _plot(
        out / f"{NAME}.png",
        {k: r["results"] for k, r in runs.items()},
        config.budget,
        p_value=summary["wilcoxon_p"],
        agent=config.agent,
    )
    _plot_curve(out / f"{NAME}-budget.png", summary["budget_curve"], config.agent)
    plot_steps(out / f"{NAME}-steps.png", summary)
    write_tuned(out / "tuned-defaults.json", {config.agent: summary["tuned"]}, config.env, f"bench {NAME}")
    plot_sensitivity(out / f"{NAME}-tuning.png", summary["tuned"], config.budget, f"{NAME}: {config.agent}")
    plot_profiles(out / f"{NAME}-profiles.png", [(f"{NAME}: {config.agent}", summary)])
    summary["wall_time_s"] = time.perf_counter() - start
    return write_summary(out, NAME, summary)


def verdict(ratio_ci: list[float]) -> str:
    """A step's verdict from its IQM ratio's 95 % CI (> 1: the rung is faster)."""
    lo, hi = ratio_ci
    return "faster" if lo > 1 else "slower" if hi < 1 else "undecided"


def _steps(its: dict[str, np.ndarray], steps: tuple[tuple[str, str, str], ...]) -> list[dict[str, Any]]:
    """Each step "a against b" paired by target: the IQM ratio IQM(b) / IQM(a) with its two-level
    bootstrap CI, the paired Wilcoxon test and the verdict."""
    boot = two_level_bootstrap(its, [(b, a) for a, b, _ in steps])["iqm_ratio"]
    out = []
    for a, b, adds in steps:
        ratio = boot[f"{b}_vs_{a}"]
        out.append(
            {
                "rung": a,
                "against": b,
                "adds": adds,
                "iqm_ratio": ratio["value"],
                "iqm_ratio_ci": ratio["ci95"],
                "verdict": verdict(ratio["ci95"]),
                **paired_by_target(its[b], its[a]),
            }
        )
    return out


def _rerun(
    config: Config, runs: dict, runner: SweepRunner, values: dict[str, float], sweep: str, ts, seeds, stream
) -> dict[str, np.ndarray]:
    """Each rung's throws to hit, ``(seeds, targets)``, with its tuned setting at ``values[rung]``
    on targets ``ts`` (seeds of ``stream``, :func:`make_runs`)."""
    its = {}
    for label, value in values.items():
        base = runs[label]["cells"][0]
        settings = {runs[label]["tuned"]["setting"]: value}
        results = runner.run(sweep, make_runs(base, ts, settings, seeds, stream, config.seed), run_search)
        its[label] = iterations(results, base.budget).reshape(len(seeds), len(ts))
    return its


def _flat_ends(config: Config, runs: dict, runner: SweepRunner, summary: dict) -> None:
    """The ladder again at the low and the high end of every flat range (the other rungs at their
    tuned values): each step's ``at_flat_ends`` and whether its verdict holds across the ranges
    (None where neither rung of the step is flat or ``flat_ends`` is off)."""
    flat = {k for k, v in summary["flat_range"].items() if v}
    ends: dict[str, list[dict[str, Any]]] = {}
    if config.flat_ends and flat:
        ts = targets(config.seed, EVAL_STREAM, config.n_targets)
        for i, end in enumerate(("low", "high")):
            values = {
                k: summary["flat_range"][k][i] if k in flat else r["tuned"]["value"] for k, r in runs.items()
            }
            its = _rerun(config, runs, runner, values, NAME, ts, range(config.n_seeds), 0)
            ends[end] = _steps(its, LADDER)
    for i, step in enumerate(summary["ladder"]):
        step["verdict"] = verdict(step["iqm_ratio_ci"])
        involved = {step["rung"], step["against"]} & flat
        if not ends or not involved:
            step["at_flat_ends"], step["holds_across_flat_range"] = None, None
            continue
        step["at_flat_ends"] = {
            end: {k: ends[end][i][k] for k in ("iqm_ratio", "iqm_ratio_ci", "wilcoxon_p", "verdict")}
            for end in ends
        }
        step["holds_across_flat_range"] = all(
            e["verdict"] == step["verdict"] for e in step["at_flat_ends"].values()
        )


def _heldout(config: Config, runs: dict, runner: SweepRunner) -> dict[str, Any] | None:
    """The held-out run: the ladder's rungs (the control aside) at the shipped tuned defaults on
    fresh targets of their own stream, paired by target."""
    if config.heldout_targets == 0:
        return None
    ts = targets(config.seed, HELDOUT_STREAM, config.heldout_targets)
    labels = sorted({x for a, b, _ in HELDOUT_STEPS for x in (a, b)}, key=LABELS.index)
    values, sources = {}, {}
    for label in labels:
        tuned = runs[label]["tuned"]
        if tuned.get("untuned"):  # an untuned ladder (tune_trials=0) is checked at its own default
            values[label], sources[label] = tuned["value"], "the agent's default, untuned as in this run"
            continue
        shipped = lookup(config.agent, _spaces(config)[label].space, config.env)
        entry = shipped.get(tuned["setting"])
        if entry is not None:
            values[label], sources[label] = entry["value"], f"shipped ({entry['source']})"
        else:
            values[label], sources[label] = runs[label]["tuned"]["value"], "this run's tuning (none shipped)"
    its = _rerun(config, runs, runner, values, f"{NAME}-heldout", ts, range(config.heldout_seeds), 3)
    boot = two_level_bootstrap(its, [])["iqm"]
    return {
        "targets": (
            f"{len(ts)} targets of stream {HELDOUT_STREAM} of seed {config.seed}, disjoint from the "
            f"evaluation (stream {EVAL_STREAM}) and tuning (stream {TUNE_STREAM}) targets"
        ),
        "n_targets": len(ts),
        "n_seeds": config.heldout_seeds,
        "settings": {k: {"value": values[k], "source": sources[k]} for k in labels},
        "iqm": {k: boot[k] for k in labels},
        "steps": _steps(its, HELDOUT_STEPS),
    }


def _budget_curve(config: Config, runs: dict, runner: SweepRunner) -> dict:
    """Each rung at its tuned value, run for the largest curve budget on the first
    ``curve_targets`` evaluation targets: the fraction of runs that hit within each budget and
    the IQM of throws to hit censored at that budget (a miss counts as budget + 1)."""
    if not config.curve_budgets:
        return {}
    longest = max(config.curve_budgets)
    ts = targets(config.seed, EVAL_STREAM, config.n_targets)[: config.curve_targets]
    curve: dict[str, Any] = {
        "budgets": list(config.curve_budgets),
        "targets": len(ts),
        "seeds": config.curve_seeds,
    }
    for label, r in runs.items():
        base = dataclasses.replace(r["cells"][0], budget=longest)
        cs = make_runs(base, ts, base.settings, range(config.curve_seeds), 2, config.seed)
        results = runner.run(f"{NAME}-curve", cs, run_search)
        hit = np.array([x["throws_to_hit"] or np.inf for x in results]).reshape(config.curve_seeds, len(ts))
        entry: dict[str, list] = {"hit_fraction": [], "iqm": [], "iqm_ci95": []}
        for b in config.curve_budgets:
            censored = np.where(hit <= b, hit, b + 1)
            boot = two_level_bootstrap({label: censored}, [])["iqm"][label]
            entry["hit_fraction"].append(float(np.mean(hit <= b)))
            entry["iqm"].append(boot["value"])
            entry["iqm_ci95"].append(boot["ci95"])
        curve[label] = entry
    return curve


def _plot_curve(path: Path, curve: dict, agent: str) -> None:
    """Hit fraction against the budget, one line per rung."""
    if not curve:
        return
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6, 4))
    _draw_curve(ax, curve)
    size = f"{curve['targets']} targets x {curve['seeds']} seeds, n = {curve['targets'] * curve['seeds']}"
    ax.set_title(f"{agent}: hits within the budget ({size})")
    save_figure(fig, path)


def _draw_curve(ax, curve: dict) -> None:
    """The budget curve on ``ax``: each rung's hit fraction against the budget (log axis)."""
    for label in LABELS:
        if label in curve:
            ax.plot(curve["budgets"], curve[label]["hit_fraction"], "o-", color=COLORS[label], label=label)
    if curve:
        ax.set_xscale("log")
        ax.set_xticks(curve["budgets"], [str(b) for b in curve["budgets"]])
        ax.minorticks_off()
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("budget (throws per run)")
    ax.set_ylabel("fraction of runs that hit")
    ax.legend(fontsize=8)


def plot_steps(path: Path, summary: dict) -> Path:
    """The ladder at a glance: each step's IQM ratio with its 95 % CI (log axis, > 1: the rung
    is faster than the one below it) at the tuned values, at both ends of any flat range and
    on the held-out targets; beside it, the budget curve. Drawn from a summary alone, so a
    saved ``latent-vs-cdmp.json`` redraws it."""
    plt = pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4.2), gridspec_kw={"width_ratios": [1.4, 1]})
    steps = summary["ladder"]
    held = summary.get("heldout") or {}
    heldout = {(h["rung"], h["against"]): h for h in held.get("steps", [])}
    config = summary["config"]
    kinds = [  # (kind, marker, colour, legend, vertical offset within the step's row)
        ("tuned", "o", "black", f"tuned ({config['n_targets']} targets x {config['n_seeds']} seeds)", 0.0),
        ("low", "<", "tab:purple", "low end of a flat range", -0.18),
        ("high", ">", "tab:purple", "high end of a flat range", -0.09),
        ("held-out", "s", "tab:cyan", f"held-out ({held.get('n_targets')} x {held.get('n_seeds')})", 0.18),
    ]
    used = set()
    for row, step in enumerate(steps):
        y = len(steps) - 1 - row
        points = {"tuned": step}
        points.update((step.get("at_flat_ends") or {}).items())
        if (step["rung"], step["against"]) in heldout:
            points["held-out"] = heldout[(step["rung"], step["against"])]
        for kind, marker, color, label, offset in kinds:
            point = points.get(kind)
            if point is None or point["iqm_ratio"] is None:
                continue
            lo, hi = point["iqm_ratio_ci"]
            value = point["iqm_ratio"]
            ax.errorbar(
                value,
                y + offset,
                xerr=[[value - lo], [hi - value]] if None not in (lo, hi) else None,
                fmt=marker,
                color=color,
                capsize=3,
                label=label if kind not in used else None,
            )
            used.add(kind)
    ax.axvline(1.0, color="gray", lw=1)
    ax.set_xscale("log")
    readable_log_axis(ax, "x")
    ax.set_yticks(range(len(steps)), [f"{s['rung']}\nvs {s['against']}" for s in reversed(steps)])
    ax.set_xlabel("IQM ratio of throws to hit, 95 % CI (> 1: the rung is faster)")
    ax.set_title(f"{config['agent']}: what each step buys", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    curve = summary.get("budget_curve") or {}
    _draw_curve(bx, curve)
    if curve:
        n = curve["targets"] * curve["seeds"]
        bx.set_title(f"hits within the budget (n = {n} runs per rung)", fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)


COLORS = {
    "cdmp": "tab:orange",
    "cdmp_cov": "tab:red",
    "pca": "tab:green",
    "latent": "tab:blue",
    "tau_fixed": "tab:gray",
}


def _plot(
    path: Path,
    by_space: dict[str, list[dict]],
    budget: int,
    p_value: float | None = None,
    agent: str = "power",
) -> None:
    """Median and interquartile band of the best error so far: quantiles, unlike mean +- std,
    never leave the range of errors that happened (a log axis cuts a negative mean - std)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7, 4.2))
    x = np.arange(1, budget + 1)
    for space, color in ((s, c) for s, c in COLORS.items() if s in by_space):
        curves = np.array([best_so_far(r["errors"], budget) for r in by_space[space]])
        curves = np.where(np.isfinite(curves), curves, np.nan)  # no valid throw yet
        q25, median, q75 = np.nanquantile(curves, [0.25, 0.5, 0.75], axis=0)
        n = len(curves)
        ax.plot(x, median, color=color, label=f"{space}: median, 25-75 % (n = {n})")
        ax.fill_between(x, q25, q75, color=color, alpha=0.2)
    ax.axhline(0.09, color="g", ls="--", label="hit radius 0.09 m")
    ax.set_yscale("log")
    readable_log_axis(ax, "y")
    ax.set_xlabel("iteration (throw)")
    ax.set_ylabel("best landing error so far (m)")
    ax.set_title(
        f"{agent}: best error so far per rung; cdmp_cov vs cdmp: paired Wilcoxon p = {format_p(p_value)}\n"
        "(the paper, latent vs CDMP: one-way ANOVA p = 0.0457, latent faster)",
        fontsize=9,
    )
    ax.legend(fontsize=7, loc="lower left")
    save_figure(fig, path)
