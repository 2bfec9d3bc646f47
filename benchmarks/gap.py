"""The reality gap, one component at a time: how far it moves the same throws, and whether
GPR throws still hit.

Components are the :class:`~throwing_env.physics.PhysicsParams` fields in which
``REALITY_GAP`` differs from ``NOMINAL`` (``ball_mass`` and ``ball_radius`` together: one
ball). For each component alone (``NOMINAL`` with that field from ``REALITY_GAP``) and for
all together (``REALITY_GAP``), the nominal GPR's throws (``gpr_ae``) for an ``n x n`` grid
of targets are executed with seeded noise; reported are the landing shift against the same
throws on ``NOMINAL`` (median, p90, over throws valid on both) and the hit rate. The
``combined`` entry also gives the hit rate of the "real" GPR (``gpr_real``, trained on D_r)
on its first throw at each target.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

#: Fields that vary together as one component.
GROUPS = {"ball_radius": "ball_mass"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--grid", type=int, default=5, help="targets per axis (default 5)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None, help="threads (default: all CPUs)")
    parser.add_argument(
        "--data", type=Path, default=None, help="folder with gpr_ae.npz and gpr_real.npz (default: shipped)"
    )
    parser.add_argument(
        "--physics",
        nargs="*",
        default=[],
        metavar="KEY=VALUE",
        help="PhysicsParams overrides applied to NOMINAL and REALITY_GAP alike",
    )


def components(nominal, gap) -> dict[str, dict[str, float]]:
    """Component name -> the overrides that make it, from the fields that differ."""
    out: dict[str, dict[str, float]] = {}
    for f in dataclasses.fields(nominal):
        a, b = getattr(nominal, f.name), getattr(gap, f.name)
        if a != b:
            name = GROUPS.get(f.name, f.name)
            out.setdefault(name, {})[f.name] = b
    return out


def _parse_overrides(items: list[str]) -> dict[str, float]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--physics expects KEY=VALUE, got {item!r}")
        try:
            out[key] = float(value)
        except ValueError as exc:
            raise ValueError(f"--physics {key}: {value!r} is not a number") from exc
    return out


def run(args: argparse.Namespace) -> dict:
    from latent_wrappers.databases import load_gpr
    from throwing_env.batch import throw_batch
    from throwing_env.env import TARGET_AREA
    from throwing_env.physics import NOMINAL, REALITY_GAP

    if args.grid < 2:
        raise ValueError(f"--grid must be >= 2, got {args.grid}")
    overrides = _parse_overrides(args.physics)
    nominal, gap = NOMINAL.replace(overrides), REALITY_GAP.replace(overrides)
    targets = TARGET_AREA.grid(args.grid)
    thetas = load_gpr("gpr_ae", args.data).predict(targets)

    def execute(physics, theta=thetas):
        return throw_batch(theta, targets, physics=physics, workers=args.workers, seed=args.seed)

    base = execute(nominal)
    base_landing = np.array([i["landing"] for i in base])

    def entry(infos) -> dict:
        valid = np.array([i["valid"] for i in infos]) & np.array([i["valid"] for i in base])
        shift = np.linalg.norm(np.array([i["landing"] for i in infos])[valid] - base_landing[valid], axis=1)
        return {
            "landing_shift_median_m": float(np.median(shift)) if len(shift) else None,
            "landing_shift_p90_m": float(np.percentile(shift, 90)) if len(shift) else None,
            "hit_rate": float(np.mean([i["hit"] for i in infos])),
            "n_valid": int(sum(i["valid"] for i in infos)),
        }

    results: dict = {
        "grid": args.grid,
        "n_targets": len(targets),
        "physics_overrides": overrides,
        "nominal": {
            "hit_rate": float(np.mean([i["hit"] for i in base])),
            "n_valid": int(sum(i["valid"] for i in base)),
        },
    }
    for name, fields in components(nominal, gap).items():
        results[name] = {"fields": fields, **entry(execute(nominal.replace(fields)))}
    combined = entry(execute(gap))
    real = execute(gap, load_gpr("gpr_real", args.data).predict(targets))
    combined["gpr_real_hit_rate"] = float(np.mean([i["hit"] for i in real]))
    combined["gpr_real_n_valid"] = int(sum(i["valid"] for i in real))
    results["combined"] = combined
    return results
