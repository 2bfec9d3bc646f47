"""Agents x action spaces on the comparison protocol (``benchmarks.protocol``): per-target
searchers (PoWER, CMA-ES and any registered episodic agent: throws to a hit per target) and
SB3 PPO, SAC, TD3 and the contextual trust-region agent ``trpl`` (hit rate of the trained
policy over a target grid) across the CDMP, AE latent, PCA latent and GPR residual spaces,
and the SB3 agents also on step-based joint control (the ``joint`` column:
``TalosThrowJoint``, budget in throws = episodes, the same grid hit rate; ``trpl`` has no
step-based mode).

Every (agent, space) gets its settings tuned with the same Optuna budget (episodic: sigma
on tuning targets disjoint from the evaluation targets; SB3: the learning rate and, on the
one-step spaces, the initial noise together, on a smaller stated budget, scored by the grid
median error of seeds not used for evaluation; ``trpl``: its trust region's mean bound and its
initial noise, on SB3's trial budget and score; ``common.tune_sb3``). Episodic
runs start from the same throw theta_0 = decode(clip(encode(default))) through AE_s in every space
but the residual one, which starts at its zero (the GPR's throw for the target), and explore
in units of D_AE's spread; SB3 acts in the same units around the same throw
(``SB3Config``: its initial noise tuned in those units), and so does ``trpl``,
trained across targets on SB3's budget and evaluated on the same grid. Target-level
statistics as in ``latent-vs-cdmp`` for throws to hit, Wilson intervals for hit rates.

A second scenario, ``gap_scenario``, is the one the residual space exists for: on the reality
gap, every run starts from the simulation GPR's throw for its target, and the residual (on
that GPR) and latent (AE_g) spaces learn on the "real" robot.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

import agents
from benchmarks.experiments.common import (
    NO_LANDING,
    EpisodicProtocol,
    ExperimentConfig,
    SpaceChoice,
    episodic_protocol,
    make_runs,
    protocol_rows,
    protocol_summary,
    sb3_settings,
    space_run,
    targets,
    tune_sb3_cells,
    wilson_ci,
    write_csv,
    write_summary,
)
from benchmarks.plots import plot_profiles
from benchmarks.protocol import Run, SB3Run, run_search, train_sb3
from benchmarks.spaces import DEFAULT_ENV, GAP_ENV, SPACES, FirstThrow, is_step_based
from benchmarks.stats import error_views
from benchmarks.sweep import SweepRunner
from benchmarks.tuned_defaults import check_sb3_exploration, write_tuned
from benchmarks.tuning import describe, plot_sensitivity

NAME = "agents-x-spaces"
FIRST = FirstThrow("roundtrip", "AE_s")
RADII = np.round(np.arange(1, 26) * 0.02, 2)
"""Landing-error radii (m) of the performance profiles of the agents trained across targets."""
EVAL_STREAMS, GAP_STREAMS = (3, 4), (5, 6)
"""The target streams (evaluation, tuning) of the episodic runs and of the gap scenario's."""
GAP_FIRST, GAP_UNWRITTEN = FirstThrow("gpr"), ("first_codec",)
"""The gap scenario's first throw, and the field its cells are keyed without (their caches)."""


@dataclass(frozen=True)
class Config(ExperimentConfig):
    agents: tuple[str, ...] = ("power", "cmaes", "ppo", "sac", "td3", "trpl")
    """Any names ``agents.names()`` knows (registered and entry-point agents included)."""
    spaces: tuple[str, ...] = SPACES
    sb3_spaces: tuple[str, ...] = ()
    """Step-based spaces (``STEP_SPACES``), for the SB3 agents only. Empty by default: with
    ``limits="penalize"`` a step-based throw runs its whole episode, so the 9 trainings per
    cell cost hours; ``bench step-vs-episodic`` compares them at its own budgets."""
    n_targets: int = 25
    n_seeds: int = 4
    budget: int = 60
    """Throws per episodic run."""
    tune_targets: int = 10
    tune_trials: int = 20
    """Optuna trials per (episodic agent, space)."""
    sb3_budget: int = 2000
    """Training throws per SB3 run (and per run of a contextual agent, ``agents.CONTEXTUAL``)."""
    contextual_budget: int | None = None
    """Training throws per run of a contextual agent (None: ``sb3_budget``, the protocol's
    rule; ``--quick`` gives less)."""
    sb3_seeds: int = 3
    sb3_tune_trials: int = 12
    """Optuna trials per (SB3 or contextual agent, space), the same in every cell, step-based
    ones included: a smaller budget than the episodic agents' (each trial trains a policy).
    Twice the 6 a learning rate tuned alone had: the one-step cells tune two settings together
    (learning rate and initial noise), and TPE's random first half then draws 6 points over
    their 2-D box, not 3, before its model chooses the rest."""
    sb3_exploration: float | None = None
    """SB3's (and ``trpl``'s) initial noise on the one-step spaces, in units of the data's
    spread, the same in every space: the override, only the learning rate is then tuned (such
    tunings are not written as tuned defaults). None: tuned with the learning rate per cell
    (``common.tune_sb3``)."""
    gap_spaces: tuple[str, ...] = ("latent", "residual")
    """The reality-gap scenario (episodic agents): every run starts from the simulation GPR's
    throw for its target and learns on the "real" robot in these spaces (the residual space
    corrects the simulation GPR; the latent space is AE_g). Empty: skipped."""
    seed: int = 0
    env: str = DEFAULT_ENV
    scale_data: str = "D_AE"

    @classmethod
    def quick(cls) -> Config:
        """The CI-sized configuration (``--quick``): the same experiment with few cells and small budgets."""
        return cls(
            agents=("power", "cmaes", "ppo", "trpl"),
            spaces=("cdmp", "latent"),
            n_targets=2,
            n_seeds=1,
            budget=12,
            tune_targets=2,
            tune_trials=2,
            sb3_budget=64,
            contextual_budget=8,
            sb3_seeds=1,
            sb3_tune_trials=2,
            sb3_spaces=("joint",),
            gap_spaces=("residual",),
        )


def _check(config: Config) -> None:
    known = agents.names()
    unknown = [a for a in config.agents if a not in known]
    if unknown:
        raise ValueError(f"unknown agent(s) {unknown}; known: {known}")
    if config.sb3_exploration is not None:  # a bad value fails now, not after the first cells
        check_sb3_exploration(config.sb3_exploration)


def sb3_cell(agent: str, space: str, config: Config, seed: int, settings: dict) -> SB3Run:
    """A run across targets (SB3 or contextual); on one-step spaces in data units (``SB3Config``):
    around the same first throw as the episodic runs, in units of ``scale_data``'s spread."""
    budget = config.sb3_budget
    if agent in agents.CONTEXTUAL and config.contextual_budget is not None:
        budget = config.contextual_budget
    return SB3Run.of(agent, space, config.env, seed, budget, settings, FIRST, config.scale_data)


def across_spaces(agent: str, config: Config) -> tuple[str, ...]:
    """The spaces of an agent trained across targets: every one-step space, and the step-based
    ones for the SB3 agents (a contextual agent has no step-based mode)."""
    if agent in agents.CONTEXTUAL:
        return tuple(s for s in config.spaces if not is_step_based(s))
    return config.spaces + config.sb3_spaces


def run_cell(cell: Run | SB3Run) -> dict[str, Any]:
    """One cell: a per-target search (a :class:`~benchmarks.protocol.Run`) or an SB3 training.

    A search returns its per-run numbers (:func:`~benchmarks.protocol.run_search`); an SB3 training
    (:class:`~benchmarks.protocol.SB3Run`) returns its grid hit rate, hits, grid size, median
    grid error (m), its grid errors and training hits."""
    if isinstance(cell, Run):
        return run_search(cell)
    history = train_sb3(cell)
    ev = history.extra["evaluation"]
    return {
        "grid_hit_rate": ev["grid_hit_rate"],
        "grid_hits": int(round(ev["grid_hit_rate"] * len(ev["grid_targets"]))),
        "grid_n": len(ev["grid_targets"]),
        "grid_median_error_m": ev["grid_median_error_m"],
        "grid_errors_m": ev["grid_errors_m"],
        "training_hits": int(sum(history.hits)),
        # Only a diverged training has it (the throws before its networks became NaN).
        **({"diverged_after": d} if (d := history.extra.get("diverged_after")) is not None else {}),
    }


def _across(config: Config, runner: SweepRunner) -> dict[tuple[str, str], dict]:
    """Every cell of the agents trained across targets (SB3, contextual), by ``(agent, space)``:
    its settings tuned (``common.tune_sb3_cells``: the learning rate, and the initial noise on
    one-step spaces unless ``sb3_exploration`` gives it), then ``sb3_seeds`` runs. The cells'
    tunings run side by side and all their runs in one sweep, so ``--workers`` trains several
    policies at once; each cell's record is the one it gets alone."""
    keys = [(a, s) for a in config.agents if not agents.is_episodic(a) for s in across_spaces(a, config)]

    def trial_of(agent: str, space: str):
        def trial(settings: dict[str, Any]) -> SB3Run:
            return sb3_cell(agent, space, config, config.seed + 500, settings)

        return trial

    tunings = tune_sb3_cells(
        runner,
        NAME,
        {(a, s): (a, s, trial_of(a, s)) for a, s in keys},
        run_cell,
        config.sb3_tune_trials,
        config.seed,
        exploration=config.sb3_exploration,
    )
    runs = {}
    for key in keys:
        tuned = tunings[key]
        # A tuning in which no trial landed validly chose its settings at random: say so.
        tuned["tuning_landed"] = bool(tuned["score"] < NO_LANDING)
        settings = sb3_settings(tuned)
        runs[key] = [sb3_cell(*key, config, config.seed + k, settings) for k in range(config.sb3_seeds)]
    results = runner.run_groups(NAME, runs, run_cell, counted=True)
    entries = {}
    for key in keys:
        rs = results[key]
        hits, n = sum(r["grid_hits"] for r in rs), sum(r["grid_n"] for r in rs)
        lo, hi = wilson_ci(hits, n)
        entries[key] = {
            "hit_rate": hits / n,
            "ci95": [lo, hi],
            "median_error_m": float(np.median([r["grid_median_error_m"] for r in rs])),
            "tuned": tunings[key],
            "per_run_grid_errors_m": [r["grid_errors_m"] for r in rs],
        }
    return entries


def _across_views(by_space: dict[str, dict]) -> dict[str, Any]:
    """rliable's views of one agent trained across targets, over its spaces: the profile of its
    grid landing errors and each space's probability of landing closer than in the first."""
    errors = {
        s: np.array([[np.inf if e is None else e for e in run] for run in e["per_run_grid_errors_m"]])
        for s, e in by_space.items()
    }
    labels = list(errors)
    pairs = [(s, labels[0]) for s in labels[1:]] or [(labels[0], labels[0])]
    return error_views(errors, pairs, RADII)


def _gap_spaces(config: Config) -> dict[str, SpaceChoice]:
    """The gap scenario's spaces: on the reality gap, the residual space relative to the
    simulation GPR (so its zero is the first throw)."""
    return {s: SpaceChoice(s, GAP_ENV, gpr="gpr_ae" if s == "residual" else None) for s in config.gap_spaces}


def _gap_scenario(config: Config, runner: SweepRunner, views: list[tuple[str, dict]]) -> dict:
    """Per episodic agent: the protocol on the reality-gap env in ``gap_spaces``, every run
    starting from the simulation GPR's throw for its target (``first="gpr"``); the residual
    space is relative to that same simulation GPR, so its zero is the first throw."""
    spaces = _gap_spaces(config)
    scenario: dict[str, Any] = {
        "env": GAP_ENV,
        "first": "gpr_ae: the simulation GPR's throw for each target",
    }
    for agent in (a for a in config.agents if agents.is_episodic(a)):
        # The scenario's runs are keyed without a first_codec (their cached cells and studies).
        runs = _episodic(config, agent, spaces, GAP_FIRST, GAP_STREAMS, f"{NAME}-gap", runner, GAP_UNWRITTEN)
        labels = list(spaces)
        pairs = [(labels[-1], labels[0])] if len(labels) > 1 else [(labels[0], labels[0])]
        summary = protocol_summary(runs, config.budget, pairs)
        views.append((f"{agent}, reality gap", summary))
        scenario[agent] = {
            **{s: _space_entry(summary, s) for s in labels},
            "performance_profile": summary["performance_profile"],
            "paired": summary["paired"],
            "tests": summary["tests"],
        }
    return scenario


def _episodic(
    config: Config,
    agent: str,
    spaces: dict[str, SpaceChoice],
    first: FirstThrow,
    streams: tuple[int, int],
    name: str,
    runner: SweepRunner,
    unwritten: tuple[str, ...] = (),
) -> dict[str, dict[str, Any]]:
    """The episodic protocol for ``agent`` over ``spaces``; ``streams``: the random streams of
    the evaluation and tuning targets."""
    protocol = EpisodicProtocol(
        name=name,
        agent=agent,
        spaces=spaces,
        first=first,
        eval_targets=targets(config.seed, streams[0], config.n_targets),
        n_seeds=config.n_seeds,
        tune_targets=targets(config.seed, streams[1], config.tune_targets),
        tune_trials=config.tune_trials,
        budget=config.budget,
        scale_data=config.scale_data,
        seed=config.seed,
        unwritten=unwritten,
    )
    return episodic_protocol(protocol, runner)


def _space_entry(summary: dict, s: str) -> dict:
    """One space's row of an episodic table, from :func:`protocol_summary`."""
    return {
        **summary[s],
        "iqm": summary["iqm"][s],
        "valid_fraction": summary["valid_fraction"][s],
        "variance_clip_fraction": summary["variance_clip_fraction"][s],
        "first_throw_error": summary["first_throw_error"][s],
        "exploration_scale": summary["exploration_scale"][s],
        "tuned": summary["tuned"][s],
        "per_run": summary[f"iterations_{s}"],
    }


def cells(config: Config) -> list[Run | SB3Run]:
    """Every evaluation cell that ``run`` counts, at the agents' own defaults (``run`` uses the
    tuned settings; an agent need not have a default of its tuned setting): the episodic runs
    (the gap scenario's included) and the runs of the agents trained across targets. The CLI's
    progress bar counts them."""
    episodic = [a for a in config.agents if agents.is_episodic(a)]
    plain = {s: SpaceChoice(s, config.env) for s in config.spaces}
    runs: list[Run | SB3Run] = []
    gap = _gap_spaces(config)
    scenarios = ((plain, FIRST, EVAL_STREAMS, ()), (gap, GAP_FIRST, GAP_STREAMS, GAP_UNWRITTEN))
    for agent in episodic:
        for spaces, first, (stream, _), unwritten in scenarios:
            ts = targets(config.seed, stream, config.n_targets)
            for choice in spaces.values():
                base = space_run(agent, choice, first, config.budget, config.scale_data, ts[0], unwritten)
                runs += make_runs(base, ts, {}, range(config.n_seeds), 0, config.seed)
    runs += [
        sb3_cell(a, s, config, config.seed + k, {})
        for a in config.agents
        if not agents.is_episodic(a)
        for s in across_spaces(a, config)
        for k in range(config.sb3_seeds)
    ]
    return runs


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    """Run the experiment ``config`` into folder ``out``; returns the summary (``agents-x-spaces.json``).

    Finished cells are cached under ``out/cells``, so an interrupted run resumes where it
    stopped; ``backend`` (``"local"``, joblib, or ``"ray"``) and ``workers`` (None: every core)
    set where the cells run, and ``progress`` is called with 1 per finished cell. Also writes
    ``out/agents-x-spaces.csv``, the per-run CSV, the tuning figures (``-tuning.png``: the
    episodic agents; ``-sb3-tuning.png``: the agents trained across targets, one panel per
    tuned setting) and the profiles figure."""
    _check(config)
    start = time.perf_counter()
    runner = SweepRunner(Path(out), backend, workers, progress)
    table: dict[str, dict[str, Any]] = {}
    rows, run_rows = [], []
    views: list[tuple[str, dict]] = []  # rliable's views of each episodic table
    spaces = {s: SpaceChoice(s, config.env) for s in config.spaces}
    trained = _across(config, runner)  # every SB3 and contextual cell, tuned side by side
    for agent in config.agents:
        if agents.is_episodic(agent):
            runs = _episodic(config, agent, spaces, FIRST, EVAL_STREAMS, NAME, runner)
            pairs = [(s, config.spaces[0]) for s in config.spaces[1:]] or [(config.spaces[0],) * 2]
            summary = protocol_summary(runs, config.budget, pairs)
            views.append((agent, summary))
            table[agent] = {s: _space_entry(summary, s) for s in config.spaces}
            table[agent]["performance_profile"] = summary["performance_profile"]
            table[agent]["paired"] = summary["paired"]  # the main test: targets as the unit
            table[agent]["tests"] = summary["tests"]
            for s in config.spaces:
                iqm = summary["iqm"][s]
                rows.append(
                    {
                        "agent": agent,
                        "space": s,
                        "metric": "throws_to_hit_iqm",
                        "value_ci95": f"{iqm['value']:.1f} [{iqm['ci95'][0]:.1f}, {iqm['ci95'][1]:.1f}]",
                        "tuned": describe(summary["tuned"][s]),
                    }
                )
            run_rows += [dict(r, agent=agent) for r in protocol_rows(runs)]
        else:
            table[agent] = {}
            for s in across_spaces(agent, config):
                entry = trained[(agent, s)]
                table[agent][s] = entry
                rows.append(
                    {
                        "agent": agent,
                        "space": s,
                        "metric": "hit_rate",
                        "value_ci95": "{:.2f} [{:.2f}, {:.2f}]".format(entry["hit_rate"], *entry["ci95"]),
                        "tuned": describe(entry["tuned"]),
                    }
                )
            table[agent].update(_across_views(table[agent]))
            views.append((agent, table[agent]))
    gap = _gap_scenario(config, runner, views) if config.gap_spaces else {}
    summary = {
        "config": asdict(config),
        "table": table,
        "gap_scenario": gap,
        "wall_time_s": time.perf_counter() - start,
    }
    write_csv(out / f"{NAME}.csv", rows)
    if run_rows:
        write_csv(out / f"{NAME}-runs.csv", run_rows)
    not_spaces = ("tests", "paired", "performance_profile")
    spaces_of = {a: {s: e for s, e in table[a].items() if s not in not_spaces} for a in config.agents}
    tuned = {f"{a}/{s}": e["tuned"] for a in config.agents for s, e in spaces_of[a].items()}
    by_agent = {a: {s: e["tuned"] for s, e in spaces_of[a].items()} for a in config.agents}
    write_tuned(out / "tuned-defaults.json", by_agent, config.env, f"bench {NAME}")
    episodic = {k: t for k, t in tuned.items() if agents.is_episodic(k.rpartition("/")[0])}
    if episodic:
        plot_sensitivity(out / f"{NAME}-tuning.png", episodic, config.budget, NAME)
    if len(episodic) < len(tuned):  # the agents trained across targets: SB3's and trpl's settings
        across = {k: t for k, t in tuned.items() if k not in episodic}
        plot_sensitivity(out / f"{NAME}-sb3-tuning.png", across, config.budget, f"{NAME}: across targets")
    if views:
        plot_profiles(out / f"{NAME}-profiles.png", views)
    return write_summary(out, NAME, summary)
