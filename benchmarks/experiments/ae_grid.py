"""Autoencoder error against training-set size and latent dimension (paper Figure 5).

Cells: latent dimension L x training size x network m; each network is trained on a random
subset (seed m) of D_AE without its K held-out throws, and scored on those K throws with
``MSE_pos``, ``MSE_phi`` and ``MSE_theta`` (eq. 14-16, averaged over networks as eq. 18-20),
and with what eq. 14-16 cannot see: the mean tau error, and the landing shift of the decoded
throws executed on the nominal env against the original landing (median, p90, over the K
held-out throws) with the fraction of decoded throws that stay valid (also network means).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from benchmarks.experiments.common import ExperimentConfig, write_csv, write_summary
from benchmarks.plots import mark_paper, pyplot, readable_log_axis, save_figure
from benchmarks.sweep import SweepRunner
from latent_wrappers.codecs import AECodec, AETrainConfig, reconstruction_metrics
from latent_wrappers.databases import LATEST, check_version, data_dir, load_database
from latent_wrappers.training import decoded_throw_metrics

NAME = "ae-grid"
METRICS = ("MSE_pos", "MSE_phi", "MSE_theta")
#: Metrics of the decoded throws (latent_wrappers.training.decoded_throw_metrics).
THROW_METRICS = ("tau_error_s", "landing_shift_median_m", "landing_shift_p90_m", "decoded_valid_fraction")


@dataclass(frozen=True)
class Config(ExperimentConfig):
    latents: tuple[int, ...] = (2, 3, 4, 5, 6, 7, 8, 9, 10)
    sizes: tuple[int, ...] = (25, 50, 100, 200, 300, 500, 760)
    networks: int = 10
    """M networks per cell (different seeds and subsets)."""
    held_out: int = 40
    """K held-out throws of D_AE."""
    max_epochs: int = 4000
    seed: int = 0
    version: str = LATEST
    """The physics version whose D_AE is read and on which the decoded throws are executed."""

    def __post_init__(self) -> None:
        check_version(self.version)  # an unknown version fails here, before any folder or cell

    @classmethod
    def quick(cls) -> Config:
        """The CI-sized configuration (``--quick``): the same experiment with few cells and small budgets."""
        return cls(latents=(2, 4), sizes=(50, 200), networks=1, max_epochs=300)


def cells(config: Config) -> list[dict]:
    """The sweep's cells, one dict per latent dimension x training size x network of ``config``."""
    return [
        {
            "latent": L,
            "size": n,
            "network": m,
            "held_out": config.held_out,
            "max_epochs": config.max_epochs,
            "seed": config.seed,
            "version": config.version,
        }
        for L in config.latents
        for n in config.sizes
        for m in range(config.networks)
    ]


def run_cell(cell: dict) -> dict:
    """Train one AE on ``cell["size"]`` ``D_AE`` throws and score it on the held-out throws.

    Returns ``MSE_pos``, ``MSE_phi``, ``MSE_theta`` (paper eq 14-16), the tau error (s), the
    decoded throws' landing shift (median and p90, m), their valid fraction and the training time."""
    # Cells carry their physics version, so a folder of an older version's cells is not read
    # back as this one's.
    db = load_database("D_AE", data_dir(cell["version"]))
    theta = db.theta
    order = np.random.default_rng([cell["seed"], 40]).permutation(len(theta))
    held, pool = order[: cell["held_out"]], order[cell["held_out"] :]
    rng = np.random.default_rng([cell["seed"], cell["size"], cell["network"]])
    train = rng.choice(pool, min(cell["size"], len(pool)), replace=False)
    start = time.perf_counter()
    codec = AECodec.fit(
        theta[train],
        cell["latent"],
        AETrainConfig(n_networks=1, subset=1.0, seed=cell["network"], max_epochs=cell["max_epochs"]),
    )
    seconds = time.perf_counter() - start
    thrown = decoded_throw_metrics(
        codec, theta[held], db.q[held], landings=db.q[held], workers=1, version=cell["version"]
    )
    thrown = {k: thrown[k] for k in THROW_METRICS}
    return {**reconstruction_metrics(codec, theta[held]), **thrown, "seconds": seconds}


def run(config: Config, out: Path, backend: str = "local", workers: int | None = None, progress=None) -> dict:
    """Run the experiment ``config`` into folder ``out``; returns the summary (``ae-grid.json``).

    Finished cells are cached under ``out/cells``, so an interrupted run resumes where it
    stopped; ``backend`` (``"local"``, joblib, or ``"ray"``) and ``workers`` (None: every core)
    set where the cells run, and ``progress`` is called with 1 per finished cell. Also writes
    ``out/ae-grid.csv`` (one row per latent dimension and size) and the figure ``out/ae-grid.png``."""
    start = time.perf_counter()
    cs = cells(config)
    results = SweepRunner(Path(out), backend, workers, progress).run(NAME, cs, run_cell, counted=True)
    grid = {m: np.zeros((len(config.latents), len(config.sizes))) for m in METRICS + THROW_METRICS}
    rows = []
    for i, L in enumerate(config.latents):
        for j, n in enumerate(config.sizes):
            rs = [r for c, r in zip(cs, results, strict=True) if c["latent"] == L and c["size"] == n]
            row = {"latent": L, "size": n}
            for m in METRICS + THROW_METRICS:
                values = [np.nan if r.get(m) is None else r[m] for r in rs]
                grid[m][i, j] = np.nanmean(values) if np.any(np.isfinite(values)) else np.nan
                row[m] = grid[m][i, j]
            rows.append(row)
    # Plateau: the smallest (L, size) whose MSE_pos is within 10 % of the best cell's.
    best = grid["MSE_pos"].min()
    plateau = next(
        (
            (L, n)
            for j, n in enumerate(config.sizes)
            for i, L in enumerate(config.latents)
            if grid["MSE_pos"][i, j] <= 1.1 * best
        ),
        None,
    )
    summary = {
        "config": asdict(config),
        "MSE_pos_m": grid["MSE_pos"].tolist(),
        "MSE_phi_rad": grid["MSE_phi"].tolist(),
        "MSE_theta": grid["MSE_theta"].tolist(),
        **{m: grid[m].tolist() for m in THROW_METRICS},
        "plateau": {"latent": plateau[0], "size": plateau[1]} if plateau else None,
        "at_L4_300": _at(grid, config, 4, 300),
        "paper": {"latent": 4, "size": 300, "MSE_pos_m": 0.01, "MSE_phi_deg": 3.0},
        "seconds_per_network": float(np.mean([r["seconds"] for r in results])),
        "wall_time_s": time.perf_counter() - start,
    }
    write_csv(out / f"{NAME}.csv", rows)
    _plot(out / f"{NAME}.png", grid, config)
    return write_summary(out, NAME, summary)


def _at(grid, config: Config, L: int, n: int):
    if L in config.latents and n in config.sizes:
        i, j = config.latents.index(L), config.sizes.index(n)
        return {
            "MSE_pos_m": grid["MSE_pos"][i, j],
            "MSE_phi_deg": float(np.degrees(grid["MSE_phi"][i, j])),
            "MSE_theta": grid["MSE_theta"][i, j],
            **{m: grid[m][i, j] for m in THROW_METRICS},
        }
    return None


def _plot(path: Path, grid, config: Config) -> None:
    plt = pyplot()
    fig, axes = plt.subplots(1, 5, figsize=(24, 4.4), layout="constrained")
    fig.get_layout_engine().set(wspace=0.06)
    scale = {
        "MSE_pos": (1e3, "MSE_pos (mm)"),
        "MSE_phi": (np.degrees(1.0), "MSE_phi (deg)"),
        "MSE_theta": (1.0, "MSE_theta (CDMP weights: m for x, z; rad for rot_y)"),
        "tau_error_s": (1e3, "mean |tau error| (ms)"),
        "landing_shift_median_m": (1e2, "median landing shift (cm)"),
    }
    paper = {"MSE_pos": 10.0, "MSE_phi": 3.0}  # section 4.1: ~1 cm and ~3 deg at L = 4, 300 throws
    for ax, m in zip(axes, scale, strict=True):
        factor, label = scale[m]
        for i, L in enumerate(config.latents):
            ax.plot(config.sizes, grid[m][i] * factor, "o-", ms=3, label=f"L = {L}")
        if m in paper:
            mark_paper(ax, 300, paper[m], "paper, L = 4, 300 throws")
            ax.annotate(
                "paper (L = 4)", (300, paper[m]), xytext=(6, -12), textcoords="offset points", fontsize=8
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        readable_log_axis(ax, "x", ticks=config.sizes)
        readable_log_axis(ax, "y")
        ax.set_xlabel("training throws")
        ax.set_ylabel(label)
        ax.grid(True, which="major", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside right center", fontsize=8)
    fig.suptitle(
        f"AE reconstruction error on {config.held_out} held-out throws, mean of M = {config.networks}"
    )
    save_figure(fig, path)
