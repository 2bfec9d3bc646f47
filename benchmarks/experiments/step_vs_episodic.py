"""Step-based vs episodic: learning curves of SB3 PPO and SAC in throws (= episodes).

The grid hit rate of the trained policy (the 5 x 5 target grid over the observation box, as in
``agents-x-spaces``) against the training budget in throws, for step-based joint control (the
``joint`` and ``joint_residual`` twins, 20 ms steps, ``limits="penalize"``) and the one-step AE
latent space (``latent``: SB3 acts in data units around the protocol's first throw, its initial
noise in those units tuned with its learning rate; ``SB3Config``). One training run per (agent,
space, seed) is evaluated at every checkpoint (``SB3Config.eval_at``), so a curve costs one run of the largest
budget, not one run per budget; the evaluation does not change the training.

The learning rate of every (agent, space) is tuned with the protocol of the other SB3 cells
(``common.tune_sb3``: the ``agents.spec(agent).tune`` range, Optuna, scored by the grid median
error of a seed not used for evaluation) on a smaller stated budget, together with the initial
noise on the one-step space (the step-based spaces act in the env's box: the learning rate
only), with the same trials in every cell. Whether the best trial's policy landed a valid throw
anywhere on the grid is reported (``tuning_landed``), not assumed.

The question: how many more throws does step-based control need than the latent space to reach
the same hit rate? ``throws_to_match_latent`` gives, per agent and step-based space, the first
checkpoint at which it reaches the latent space's hit rate at the latent space's smallest
checkpoint (null: at none of the checkpoints), and under ``largest`` the same against the latent
space's hit rate at its largest checkpoint.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import agents
from benchmarks.experiments.common import (
    ExperimentConfig,
    sb3_settings,
    tune_sb3_cells,
    wilson_ci,
    write_csv,
    write_summary,
)
from benchmarks.plots import pyplot, save_figure
from benchmarks.protocol import SB3Run, train_sb3
from benchmarks.spaces import DEFAULT_ENV, FirstThrow, is_step_based
from benchmarks.sweep import SweepRunner
from benchmarks.tuned_defaults import check_sb3_exploration
from benchmarks.tuning import describe

NAME = "step-vs-episodic"
FIRST = FirstThrow("roundtrip", "AE_s")
LABELS = {
    "joint": "joint (raw, step-based)",
    "joint_residual": "joint residual (step-based)",
    "latent": "AE latent (one-step)",
}


@dataclass(frozen=True)
class Config(ExperimentConfig):
    agents: tuple[str, ...] = ("ppo", "sac")
    """SB3 agents (``agents.spec(name).tune`` is their learning-rate range)."""
    spaces: tuple[str, ...] = ("joint", "joint_residual", "latent")
    """Step-based spaces (``STEP_SPACES``) and one-step spaces; the last one-step space is the
    reference of ``throws_to_match_latent``."""
    checkpoints: dict[str, tuple[int, ...]] = field(
        default_factory=lambda: {"ppo": (30, 100, 300, 1000), "sac": (20, 60, 150)}
    )
    """Per agent: training throws (episodes) after which the deterministic policy is evaluated on
    the grid; one training run of the largest per (agent, space, seed). SAC's are smaller: a
    gradient step per control step makes its step-based throws ~3 x dearer than PPO's (wall)."""
    n_seeds: int = 2
    """Training runs per (agent, space), seeds ``seed`` .. ``seed + n_seeds - 1``."""
    tune_budget: dict[str, int] = field(default_factory=lambda: {"ppo": 100, "sac": 60})
    """Per agent: training throws per tuning trial (smaller than the largest checkpoint)."""
    tune_trials: int = 6
    """Optuna trials per (agent, space), the same in every cell: twice the 3 a learning rate
    tuned alone had, since the one-step cell tunes two settings together (learning rate and
    initial noise) and TPE's random first half then draws 3 points over their 2-D box, not 1."""
    tune_max_widen: int = 1
    """How often a range whose best value sits at its edge is widened and tuned again."""
    eval_grid: int = 5
    """The policy is evaluated on an eval_grid x eval_grid target grid."""
    seed: int = 0
    env: str = DEFAULT_ENV
    """The one-step env; the step-based spaces use its twins (``benchmarks.spaces``)."""
    scale_data: str = "D_AE"
    """One-step spaces: the data whose spread is SB3's action unit."""
    sb3_exploration: float | None = None
    """One-step spaces: SB3's initial noise in units of the data's spread, the override: only the
    learning rate is then tuned. None: tuned with the learning rate (``common.tune_sb3``)."""

    @classmethod
    def quick(cls) -> Config:
        """The CI-sized configuration (``--quick``): the same experiment with few cells and small budgets."""
        return cls(
            agents=("ppo",),
            spaces=("joint_residual", "latent"),
            checkpoints={"ppo": (4, 8)},
            n_seeds=1,
            tune_budget={"ppo": 4},
            tune_trials=2,
            tune_max_widen=0,
            eval_grid=2,
        )


def _check(config: Config) -> None:
    for a in config.agents:
        if agents.is_episodic(a):
            raise ValueError(f"{a!r} is episodic: this experiment compares SB3 (step-based) agents")
    for a in config.agents:
        if a not in config.checkpoints or a not in config.tune_budget:
            raise ValueError(f"checkpoints and tune_budget need an entry for {a!r}")
        at = list(config.checkpoints[a])
        if not at or at != sorted(set(at)) or at[0] < 1:
            raise ValueError(f"checkpoints[{a!r}] must be increasing positive integers, got {at}")
    if config.sb3_exploration is not None:  # a bad value fails now, not after the first cells
        check_sb3_exploration(config.sb3_exploration)


def sb3_cell(agent: str, space: str, config: Config, seed: int, settings: dict, budget: int) -> SB3Run:
    """One SB3 training run; on one-step spaces in data units around the protocol's first throw."""
    settings = {"eval_grid": config.eval_grid, **settings}
    return SB3Run.of(agent, space, config.env, seed, budget, settings, FIRST, config.scale_data)


def run_cell(cell: SB3Run) -> dict[str, Any]:
    """Train, evaluate at the checkpoints (``settings["eval_at"]``) and at the end."""
    start = time.perf_counter()
    history = train_sb3(cell)
    ev = history.extra["evaluation"]
    n = len(ev["grid_targets"])
    errors = np.asarray(history.errors, dtype=float)
    return {
        "evaluations": history.extra.get("evaluations", []),
        "grid_hit_rate": ev["grid_hit_rate"],
        "grid_hits": int(round(ev["grid_hit_rate"] * n)),
        "grid_n": n,
        "grid_median_error_m": ev["grid_median_error_m"],
        "grid_landed": sum(e is not None for e in ev["grid_errors_m"]),
        "training_hits": int(sum(history.hits)),
        "training_landed_fraction": float(np.mean(np.isfinite(errors))) if errors.size else 0.0,
        "wall_s": time.perf_counter() - start,
        # Only a diverged training has it (the throws before its networks became NaN).
        **({"diverged_after": d} if (d := history.extra.get("diverged_after")) is not None else {}),
    }


def _entries(config: Config, runner: SweepRunner) -> dict[tuple[str, str], dict]:
    """Every (agent, space): the learning rate tuned (and on the one-step space the initial
    noise with it, ``common.tune_sb3_cells``: the cells' studies side by side) on
    ``tune_budget`` throws, then ``n_seeds`` runs to the largest checkpoint, each evaluated at
    every checkpoint (all cells' runs in one sweep)."""
    keys = [(a, s) for a in config.agents for s in config.spaces]

    def trial_of(agent: str, space: str):
        def trial(settings: dict[str, Any]) -> SB3Run:
            return sb3_cell(agent, space, config, config.seed + 500, settings, config.tune_budget[agent])

        return trial

    trials = {key: trial_of(*key) for key in keys}
    tunings = tune_sb3_cells(
        runner,
        NAME,
        {key: (*key, trials[key]) for key in keys},
        run_cell,
        config.tune_trials,
        config.seed,
        config.tune_max_widen,
        exploration=config.sb3_exploration,
    )
    # The best trial's training again (read back from the tuning's cells): did it land?
    chosen = [trials[k](sb3_settings(tunings[k])) for k in keys]
    best = dict(zip(keys, runner.run(f"{NAME}-tune", chosen, run_cell), strict=True))
    settings = {k: {**sb3_settings(tunings[k]), "eval_at": list(config.checkpoints[k[0]])} for k in keys}
    cells = {}
    for agent, space in keys:
        last = config.checkpoints[agent][-1]
        cells[agent, space] = [
            sb3_cell(agent, space, config, config.seed + i, settings[agent, space], last)
            for i in range(config.n_seeds)
        ]
    results = runner.run_groups(NAME, cells, run_cell, counted=True)
    return {k: _entry(config, k[0], tunings[k], best[k], settings[k], results[k]) for k in keys}


def _entry(config: Config, agent: str, tuned: dict, best: dict, settings: dict, rs: list[dict]) -> dict:
    """One cell's learning curve and tuning record, from its best tuning trial and its runs."""
    at = tuple(config.checkpoints[agent])
    curve = []
    for i, throws in enumerate(at):
        evs = [r["evaluations"][i] for r in rs]
        n = config.eval_grid**2
        hits = sum(int(round(e["grid_hit_rate"] * n)) for e in evs)
        one_step = sum(int(round((e["grid_hit_rate_one_step"] or 0.0) * n)) for e in evs)
        lo, hi = wilson_ci(hits, n * len(evs))
        curve.append(
            {
                "throws": throws,
                "hit_rate": hits / (n * len(evs)),
                "ci95": [lo, hi],
                "hits": hits,
                "n": n * len(evs),
                "hit_rate_one_step": one_step / (n * len(evs)),
                "median_error_m": float(np.median([e["grid_median_error_m"] for e in evs])),
                "landed_fraction": sum(e["grid_landed"] for e in evs) / (n * len(evs)),
                "per_seed_hit_rate": [e["grid_hit_rate"] for e in evs],
            }
        )
    return {
        "curve": curve,
        "tuned": tuned,
        "tuning_landed": best["grid_landed"] > 0,
        "tuning_landed_fraction": best["grid_landed"] / best["grid_n"],
        "tuning_hit_rate": best["grid_hit_rate"],
        "training_hits": [r["training_hits"] for r in rs],
        "training_landed_fraction": [r["training_landed_fraction"] for r in rs],
        "run_wall_s": [r["wall_s"] for r in rs],
        **({"exploration": settings["exploration"]} if "exploration" in settings else {}),
    }


def throws_to_match(table: dict, reference: str) -> dict:
    """Per agent: the reference space's hit rate at its smallest checkpoint, and for every other
    space the first checkpoint at which it reaches that rate (None: it never does here); under
    ``largest`` the same against the reference's hit rate at its largest checkpoint."""

    def first_reaching(curve: list, rate: float):
        return next((c["throws"] for c in curve if c["hit_rate"] >= rate), None)

    out: dict[str, Any] = {}
    for agent, spaces in table.items():
        if reference not in spaces:
            continue
        entries = {}
        for key, point in (
            ("smallest", spaces[reference]["curve"][0]),
            ("largest", spaces[reference]["curve"][-1]),
        ):
            entry: dict[str, Any] = {
                "reference": reference,
                "hit_rate": point["hit_rate"],
                "throws": point["throws"],
            }
            for s, e in spaces.items():
                if s != reference:
                    entry[s] = first_reaching(e["curve"], point["hit_rate"])
            entries[key] = entry
        out[agent] = {**entries["smallest"], "largest": entries["largest"]}
    return out


def plot(path: Path, table: dict) -> Path:
    """Grid hit rate against training throws: one panel per agent, one line per space (Wilson
    95 % intervals as bands)."""
    plt = pyplot()
    names = list(table)
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 3.8), sharey=True, squeeze=False)
    for ax, agent in zip(axes[0], names, strict=True):
        for space, entry in table[agent].items():
            x = [c["throws"] for c in entry["curve"]]
            y = [c["hit_rate"] for c in entry["curve"]]
            lo = [c["ci95"][0] for c in entry["curve"]]
            hi = [c["ci95"][1] for c in entry["curve"]]
            (line,) = ax.plot(x, y, marker="o", label=LABELS.get(space, space))
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15)
        ax.set_xscale("log")
        ticks = sorted({c["throws"] for e in table[agent].values() for c in e["curve"]})
        ax.set_xticks(ticks, [str(t) for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("training throws (episodes)")
        ax.set_title(agent.upper())
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("grid hit rate (5 x 5 targets)")
    axes[0][-1].legend(loc="upper left", fontsize=8)
    fig.tight_layout()
    return save_figure(fig, path)


def cells(config: Config) -> list[SB3Run]:
    """The evaluation runs at default settings (their learning rates depend on tuning)."""
    return [
        sb3_cell(
            a, s, config, config.seed + k, {"eval_at": list(config.checkpoints[a])}, config.checkpoints[a][-1]
        )
        for a in config.agents
        for s in config.spaces
        for k in range(config.n_seeds)
    ]


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    """Run the experiment ``config`` into folder ``out``; returns the summary (``step-vs-episodic.json``).

    Finished cells are cached under ``out/cells``, so an interrupted run resumes where it
    stopped; ``backend`` (``"local"``, joblib, or ``"ray"``) and ``workers`` (None: every core)
    set where the cells run, and ``progress`` is called with 1 per finished cell. Also writes
    ``out/step-vs-episodic.csv`` (one row per checkpoint) and the figure ``out/step-vs-episodic.png``."""
    _check(config)
    start = time.perf_counter()
    out = Path(out)
    runner = SweepRunner(out, backend, workers, progress)
    table: dict[str, dict[str, Any]] = {}
    rows = []
    entries = _entries(config, runner)  # every cell, tuned side by side
    for agent in config.agents:
        table[agent] = {}
        for space in config.spaces:
            entry = entries[agent, space]
            table[agent][space] = entry
            for c in entry["curve"]:
                rows.append(
                    {
                        "agent": agent,
                        "space": space,
                        "throws": c["throws"],
                        "hit_rate_ci95": "{:.2f} [{:.2f}, {:.2f}]".format(c["hit_rate"], *c["ci95"]),
                        "hit_rate_one_step": f"{c['hit_rate_one_step']:.2f}",
                        "median_error_m": f"{c['median_error_m']:.3f}",
                        "tuned": describe(entry["tuned"]),
                        "tuning_landed": entry["tuning_landed"],
                    }
                )
    one_step = [s for s in config.spaces if not is_step_based(s)]
    summary = {
        "config": asdict(config),
        "table": table,
        "throws_to_match_latent": throws_to_match(table, one_step[-1]) if one_step else {},
        "tuning_all_landed": all(e["tuning_landed"] for a in table.values() for e in a.values()),
        "wall_time_s": time.perf_counter() - start,
    }
    write_csv(out / f"{NAME}.csv", rows)
    plot(out / f"{NAME}.png", table)
    return write_summary(out, NAME, summary)
