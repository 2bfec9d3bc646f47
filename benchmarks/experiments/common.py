"""What the experiments share: the config base, the protocol over labelled spaces, the SB3 tuning
objective, statistics of the runs and output files."""

from __future__ import annotations

import csv
import dataclasses
import io
import os
from collections.abc import Callable, Hashable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Self, TypeVar

import numpy as np

import agents
from benchmarks.protocol import Run, SB3Run, run_search
from benchmarks.spaces import FirstThrow, get_space, is_step_based
from benchmarks.stats import (
    iqm_and_profiles,
    paired_by_target,
    probability_of_improvement,
    require_rliable,
    target_means,
    tests,
    two_level_bootstrap,
)
from benchmarks.sweep import SweepRunner
from benchmarks.tuning import chosen, tune_concurrently, tune_joint_steps
from throwing_env.env import TARGET_AREA
from throwing_env.io import write_bytes_atomic, write_json_atomic


def best_so_far(errors: list[float | None], budget: int) -> np.ndarray:
    """Best error up to each iteration, held after a run stops (at its hit)."""
    e = np.array([np.inf if x is None else x for x in errors], dtype=float)
    out = np.minimum.accumulate(e) if len(e) else np.array([np.inf])
    return np.concatenate([out, np.full(max(0, budget - len(out)), out[-1])])[:budget]


def iterations(results: list[dict], budget: int) -> np.ndarray:
    """Throws to the first hit; a run without a hit counts as ``budget + 1`` (censored)."""
    return np.array([r["throws_to_hit"] or budget + 1 for r in results], dtype=float)


def wilson_ci(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval ``(low, high)`` of a success rate ``successes / n``; ``(0, 1)`` for ``n = 0``.

    ``z`` is the normal quantile of the confidence level (1.96: 95 %)."""
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return float(centre - half), float(centre + half)


def write_csv(path: str | os.PathLike, rows: list[dict[str, Any]]) -> Path:
    """Write ``rows`` (dicts with the same keys, the first row's keys as the header) as CSV to
    ``path`` atomically; returns the path. ``rows`` must not be empty."""
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_bytes_atomic(path, buffer.getvalue().encode())
    return Path(path)


def write_summary(out: Path, name: str, summary: dict[str, Any]) -> dict[str, Any]:
    """Write ``out/name.json`` (atomically, non-finite numbers as ``None``) and return it."""
    result = finite(summary)
    write_json_atomic(out / f"{name}.json", result)
    return result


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


def targets(seed: int, stream: int, n: int) -> np.ndarray:
    """``n`` random targets over the area from their own random stream (tuning and evaluation
    targets come from different streams, so they are disjoint)."""
    return np.random.default_rng([seed, stream]).uniform(TARGET_AREA.low, TARGET_AREA.high, (n, 2))


@dataclass(frozen=True)
class ExperimentConfig:
    """The base of every experiment's ``Config`` (frozen; one docstring per field)."""

    @classmethod
    def quick(cls) -> Self:
        """The CI-sized version (``bench NAME --quick``)."""
        raise NotImplementedError

    def with_agents(self, names: tuple[str, ...]) -> Self:
        """This config with another list of agents (``bench NAME --agents``)."""
        if "agents" not in {f.name for f in dataclasses.fields(self)}:
            raise ValueError(f"{type(self).__module__} takes no list of agents")
        return dataclasses.replace(self, **{"agents": tuple(names)})  # a field of the subclass


@dataclass(frozen=True)
class SpaceChoice:
    """One labelled space of an experiment: a registered space on a base env."""

    space: str
    """A name in ``benchmarks.spaces.REGISTRY``."""
    env: str
    codec: str | None = None
    """The space's codec (None: its default)."""
    gpr: str | None = None
    """The residual space's base GPR instead of the env's own."""
    physics: dict[str, Any] | None = None
    """Overrides of the base env's physics (the codecs and data stay the nominal ones)."""


@dataclass(frozen=True)
class EpisodicProtocol:
    """The protocol for one episodic agent over labelled spaces (:func:`episodic_protocol`)."""

    name: str
    """The experiment's name: the prefix of its cell files and tuning studies."""
    agent: str
    spaces: dict[str, SpaceChoice]
    first: FirstThrow
    """Every run's first throw."""
    eval_targets: np.ndarray
    n_seeds: int
    """Runs per evaluation target."""
    tune_targets: np.ndarray
    """Disjoint from ``eval_targets``."""
    tune_trials: int
    """Optuna trials per space (0: the agent's own default, untuned)."""
    budget: int
    scale_data: str
    """The database whose spread is the exploration unit."""
    seed: int = 0
    unwritten: tuple[str, ...] = ()
    """Fields the runs' JSON leaves out when None (:attr:`benchmarks.protocol.Run.unwritten`)."""


def episodic_protocol(protocol: EpisodicProtocol, runner: SweepRunner) -> dict[str, dict[str, Any]]:
    """The protocol for one episodic agent over labelled spaces: exploration scale from
    ``scale_data``, the agent's scalar tuned with ``tune_trials`` trials on ``tune_targets``
    (0: the agent's default, untuned), then ``n_seeds`` runs on each evaluation target with the
    tuned value. The spaces' studies run side by side and their evaluation runs in one sweep;
    each space gets the tuning it gets alone. Returns per label: ``scale``, ``tuned``, ``cells``
    (its runs) and ``results`` (seed-major), and ``iterations`` as a ``(seeds, targets)`` array."""
    p = protocol
    require_rliable()
    overlap = {tuple(t) for t in np.round(p.tune_targets, 9).tolist()} & {
        tuple(t) for t in np.round(p.eval_targets, 9).tolist()
    }
    if overlap:
        raise ValueError(f"tuning and evaluation targets overlap: {sorted(overlap)}")
    setting, low, high = agents.spec(p.agent).tune
    bases = {
        label: space_run(p.agent, choice, p.first, p.budget, p.scale_data, p.eval_targets[0], p.unwritten)
        for label, choice in p.spaces.items()
    }

    def make_cells(label: str, ts: np.ndarray, value: float, seeds: range, stream: int) -> list[Run]:
        return make_runs(bases[label], ts, {setting: value}, seeds, stream, p.seed)

    def evaluate(trials: list[tuple[str, dict[str, float]]]) -> list[np.ndarray]:
        """Per-target throws to hit (one run per tuning target) of each trial: its score and its
        interval. The trials of all the spaces' studies run in one sweep."""
        # One trial per unfinished study in a round: the space labels the trial.
        cells = {
            label: make_cells(label, p.tune_targets, values[setting], range(1), 1) for label, values in trials
        }
        results = runner.run_groups(f"{p.name}-tune", cells, run_search)
        return [iterations(results[label], p.budget) for label, _ in trials]

    # Each space's study is sequential, the spaces' studies run side by side: every record is
    # the one the space's tuning gets alone (benchmarks.tuning.tune_concurrently).
    if p.tune_trials == 0:  # untuned: the agent's own default (e.g. CMA-ES as it is meant to run)
        tunings = {label: untuned(p.agent) for label in p.spaces}
    else:
        steps = {
            label: tune_joint_steps(
                f"{p.name}-{p.agent}-{label}",
                {setting: (low, high)},
                runner.out,
                p.tune_trials,
                seed=p.seed,
                identity={"cell": bases[label].identity(), "targets": p.tune_targets.tolist()},
            )
            for label in p.spaces
        }
        tunings = tune_concurrently(steps, evaluate)
    seeds = range(p.n_seeds)
    runs = {label: make_cells(label, p.eval_targets, t["value"], seeds, 0) for label, t in tunings.items()}
    results = runner.run_groups(p.name, runs, run_search, counted=True)
    out_by_label: dict[str, dict[str, Any]] = {}
    for label, cs in runs.items():
        rs = results[label]
        out_by_label[label] = {
            "scale": bases[label].scale,
            "tuned": tunings[label],
            "cells": cs,
            "results": rs,
            "iterations": iterations(rs, p.budget).reshape(p.n_seeds, len(p.eval_targets)),
        }
    return out_by_label


def default_setting(agent: str) -> float:
    """The agent's own default value of its tuned setting."""
    setting = agents.spec(agent).tune[0]
    config = getattr(
        agents.make(agent), "config", None
    )  # the built-ins' settings (not in the Agent protocol)
    if not hasattr(config, setting):
        raise ValueError(f"agent {agent!r} has no config.{setting}, its default tuned setting")
    return float(getattr(config, setting))


def untuned(agent: str) -> dict[str, Any]:
    """The tuning record of an agent run at its own default setting (no trials)."""
    setting = agents.spec(agent).tune[0]
    return {
        "setting": setting,
        "value": default_setting(agent),
        "score": None,
        "n_trials": 0,
        "range": None,
        "ranges_tried": [],
        "sensitivity": {"value": [], "mean_throws_to_hit": []},
        "at_range_edge": False,
        "untuned": True,
    }


def space_run(
    agent: str,
    choice: SpaceChoice,
    first: FirstThrow,
    budget: int,
    scale_data: str,
    target: Any,
    unwritten: tuple[str, ...] = (),
) -> Run:
    """What every run of ``agent`` in ``choice`` shares, the exploration scale included (the
    space built for the first throw at ``target``). The first throw is ``first``, the same in
    every space, except in the residual space, which starts at its zero: the GPR's throw for
    the target (:meth:`benchmarks.spaces.ActionSpace.start`)."""
    sp = get_space(choice.space)
    first = sp.start(first, choice.env, choice.gpr)
    env = sp.make(choice.env, choice.codec, gpr=choice.gpr, first=first.theta(target))
    return Run(
        agent=agent,
        space=choice.space,
        env=choice.env,
        codec=choice.codec,
        gpr=choice.gpr,
        budget=budget,
        first=first.kind,
        first_codec=first.codec,
        first_gpr=first.gpr if first.kind == "gpr" and first.gpr != FirstThrow.gpr else None,
        physics=choice.physics,
        scale=sp.exploration_scale(env, scale_data).tolist(),
        unwritten=unwritten,
    )


def make_runs(
    base: Run, ts: np.ndarray, settings: dict[str, Any], seeds: range, stream: int, seed: int
) -> list[Run]:
    """Runs of ``base``: for each seed index, one per target (seed-major)."""
    return [
        dataclasses.replace(
            base, target=t.tolist(), seed=seed + 1000 * stream + 100 * s + i, settings=settings
        )
        for s in seeds
        for i, t in enumerate(ts)
    ]


NO_LANDING = 1e3
"""The SB3 tuning score (m) of a policy without a valid landing on the grid."""


def sb3_score(result: dict[str, Any]) -> float:
    """An SB3 training's tuning score: the grid median error (m), :data:`NO_LANDING` without one."""
    error = result["grid_median_error_m"]
    return float(error) if np.isfinite(error) else NO_LANDING


EXPLORATION = (0.03, 3.0)
"""The range (x the data's spread) in which SB3's initial noise is tuned on a one-step space. Its
upper end is ``SB3Config.reach``: a std of 3 spreads is the whole [-1, 1] action, and more only
clips. Its lower end is a factor 3 below the steps the tuned episodic searchers take in the
76-D CDMP and residual spaces (about 0.1 spreads: independent noise of a whole spread in 76
coordinates walks off the data), so a 76-D cell's best can lie inside it; the edge rule widens
it where it does not."""


def explores_in_data_units(agent: str, space: str) -> bool:
    """Whether an agent trained across targets has an initial noise in data units in ``space``:
    a one-step space (a step-based space acts in the env's box, where the noise is the
    learner's own) and an agent with an ``exploration`` setting (SB3's, ``trpl``'s)."""
    if is_step_based(space):
        return False
    return hasattr(getattr(agents.make(agent), "config", None), "exploration")


def tune_sb3(
    runner: SweepRunner,
    name: str,
    agent: str,
    space: str,
    trial: Callable[[dict[str, Any]], SB3Run],
    fn: Callable[[SB3Run], dict[str, Any]],
    n_trials: int,
    seed: int,
    max_widen: int = 3,
    exploration: float | None = None,
) -> dict[str, Any]:
    """The settings of ``agent`` (trained across targets) in ``space``, tuned by :func:`sb3_score`
    of ``trial(settings)``'s training (``fn``, in sweep ``name-tune``), ``n_trials`` trials per
    study and the edge rule for each setting (:func:`benchmarks.tuning.tune_joint`).

    Where the agent explores in data units (:func:`explores_in_data_units`), its own setting
    (``agents.spec(agent).tune``: SB3's learning rate) and its initial noise ``exploration``
    (over :data:`EXPLORATION`) are tuned together: how fast a policy learns depends on how far
    it explores. On a step-based space only its own setting is tuned (the noise is the
    learner's own there, and a given ``exploration`` is ignored). ``exploration`` given
    (``sb3_exploration``, the override): the noise is fixed to it, only the agent's own setting
    is tuned, and the record says so (``given``; such tunings are not shipped as defaults).
    :func:`sb3_settings` gives the runs' settings. :func:`tune_sb3_cells` tunes several cells
    side by side."""
    cells = {0: (agent, space, trial)}
    return tune_sb3_cells(runner, name, cells, fn, n_trials, seed, max_widen, exploration)[0]


K = TypeVar("K", bound=Hashable)


def tune_sb3_cells(
    runner: SweepRunner,
    name: str,
    cells: Mapping[K, tuple[str, str, Callable[[dict[str, Any]], SB3Run]]],
    fn: Callable[[SB3Run], dict[str, Any]],
    n_trials: int,
    seed: int,
    max_widen: int = 3,
    exploration: float | None = None,
) -> dict[K, dict[str, Any]]:
    """:func:`tune_sb3` of every ``(agent, space, trial)`` of ``cells`` (by key), side by side:
    each round trains the next trial of every unfinished study in one sweep call, so the
    trainings of different cells run in parallel (one study's trials depend on each other and
    run one after another). Every record equals the one :func:`tune_sb3` gives that cell alone
    (:func:`benchmarks.tuning.tune_concurrently`)."""
    given: dict[K, dict[str, float]] = {}
    steps = {}
    for key, (agent, space, trial) in cells.items():
        setting, low, high = agents.spec(agent).tune
        ranges = {setting: (low, high)}
        given[key] = {}
        if explores_in_data_units(agent, space):
            if exploration is None:
                ranges["exploration"] = EXPLORATION
            else:
                given[key] = {"exploration": exploration}
        steps[key] = tune_joint_steps(
            f"{name}-{agent}-{space}",
            ranges,
            runner.out,
            n_trials,
            seed=seed,
            identity={"cell": trial(given[key]).as_dict()},
            max_widen=max_widen,
        )

    def evaluate(trials: list[tuple[K, dict[str, float]]]) -> list[float]:
        runs = [cells[key][2]({**given[key], **values}) for key, values in trials]
        return [sb3_score(r) for r in runner.run(f"{name}-tune", runs, fn)]

    records = tune_concurrently(steps, evaluate)
    for key, tuned in records.items():
        tuned["score_name"] = "grid median error (m), tuning seed"
        if given[key]:
            tuned["given"] = given[key]
    return records


def sb3_settings(tuned: dict[str, Any]) -> dict[str, float]:
    """The settings of an SB3 cell's runs from :func:`tune_sb3`'s record: the tuned and the given."""
    return {**tuned.get("given", {}), **chosen(tuned)}


STATISTICS = (
    "The unit is the target. Main test: paired Wilcoxon signed-rank over per-target means "
    "(paired); CIs: two-level bootstrap, targets then seeds within targets (iqm ci95, "
    "paired iqm_ratio_ci, paired probability_of_improvement: rliable's, the chance that a run of "
    "one space needs fewer throws than a run of the other on the same target, averaged over the "
    "targets, 0.5 when neither is better). Unpaired, beside them: one-way ANOVA and Mann-Whitney "
    "U over all runs (anova_p, mannwhitney_p, tests) and rliable's within-target bootstrap "
    "(ci95_within_targets)."
)


def protocol_summary(runs: dict[str, dict[str, Any]], budget: int, pairs: list[tuple[str, str]]) -> dict:
    """The protocol's keys for labelled spaces: iterations (seed-major, and per-target means),
    for each pair ``(a, b)`` ("a against b") the target-level comparison (``paired``: Wilcoxon,
    the targets ``a`` needs fewer / as many / more throws on than ``b``, and the IQM ratio
    ``IQM(b) / IQM(a)``, > 1 when ``a`` is faster, with its two-level bootstrap CI, and the
    probability that ``a`` improves on ``b``, rliable's, with the same kind of CI) and the
    unpaired tests (``tests``), the first pair's p-values at the top level; IQM with two-level
    CIs (``ci95``; ``ci95_within_targets``: rliable's stratified one), performance profiles,
    valid and clip fractions, first-throw errors, exploration scales and tuned values."""
    its = {k: r["iterations"] for k, r in runs.items()}
    summary: dict[str, Any] = {"statistics": STATISTICS}
    for label, r in runs.items():
        summary[f"iterations_{label}"] = r["iterations"].ravel().tolist()
    summary["target_means"] = {k: target_means(v).tolist() for k, v in its.items()}
    summary["tests"] = {f"{a}_vs_{b}": tests(its[a], its[b]) for a, b in pairs}
    boot = two_level_bootstrap(its, [(b, a) for a, b in pairs])
    summary["paired"] = {
        f"{a}_vs_{b}": {
            **paired_by_target(its[b], its[a]),
            "iqm_ratio": boot["iqm_ratio"][f"{b}_vs_{a}"]["value"],
            "iqm_ratio_ci": boot["iqm_ratio"][f"{b}_vs_{a}"]["ci95"],
            "probability_of_improvement": probability_of_improvement(its[a], its[b]),
        }
        for a, b in pairs
    }
    summary.update(summary["tests"][f"{pairs[0][0]}_vs_{pairs[0][1]}"])
    summary["wilcoxon_p"] = summary["paired"][f"{pairs[0][0]}_vs_{pairs[0][1]}"]["wilcoxon_p"]
    summary.update(iqm_and_profiles(its, budget))
    for k, v in summary["iqm"].items():
        v["ci95_within_targets"] = v["ci95"]
        v["ci95"] = boot["iqm"][k]["ci95"]
    summary["valid_fraction"] = {
        k: _ratio(
            sum(x["valid_throws"] for x in r["results"]), sum(x["exploration_throws"] for x in r["results"])
        )
        for k, r in runs.items()
    }
    summary["variance_clip_fraction"] = {
        k: _mean([x["variance_clip_fraction"] for x in r["results"]]) for k, r in runs.items()
    }
    summary["first_throw_error"] = {
        k: _mean([x["first_throw_error"] for x in r["results"]]) for k, r in runs.items()
    }
    summary["first_throw_errors"] = {
        k: [x["first_throw_error"] for x in r["results"]] for k, r in runs.items()
    }
    summary["exploration_scale"] = {k: r["scale"] for k, r in runs.items()}
    summary["tuned"] = {k: r["tuned"] for k, r in runs.items()}
    for k, r in runs.items():
        its = r["iterations"].ravel()
        summary[k] = {
            "mean": float(its.mean()),
            "std": float(its.std(ddof=1)) if len(its) > 1 else 0.0,
            "median": float(np.median(its)),
            "worst": float(its.max()),
            "misses": int(np.sum(its > budget)),
            "runs": len(its),
        }
    return summary


def _ratio(a: float, b: float) -> float | None:
    return a / b if b else None


def _mean(values: list) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def protocol_rows(runs: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One CSV row per evaluation run."""
    return [
        {
            "space": label,
            "target_d": c["target"][0],
            "target_h": c["target"][1],
            "seed": c["seed"],
            "throws_to_hit": x["throws_to_hit"],
            "first_throw_error": x["first_throw_error"],
            "valid_throws": x["valid_throws"],
            "exploration_throws": x["exploration_throws"],
        }
        for label, r in runs.items()
        for c, x in zip((c.as_dict() for c in r["cells"]), r["results"], strict=True)
    ]
