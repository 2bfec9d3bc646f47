"""Many throws at once: a thread pool with one simulator (one ``MjData``) per thread.

MuJoCo's rollouts release the GIL, so threads run the physics in parallel; the planning
(CDMP, IK) is Python and interleaves.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from throwing_env.env import action_bounds
from throwing_env.layout import DEFAULT_LAYOUT
from throwing_env.physics import NOMINAL, PhysicsParams
from throwing_env.throw import ThrowSimulator


def throw_batch(
    thetas: np.ndarray,
    targets: np.ndarray,
    physics: PhysicsParams = NOMINAL,
    workers: int | None = None,
    seed: int | None = None,
    progress: Callable[[int], None] | None = None,
    first_index: int = 0,
) -> list[dict]:
    """Execute ``thetas`` ``(B, 76)`` at ``targets`` ``(B, 2)``; returns one info dict per throw.

    Actions are checked like ``env.step`` (NaN/inf or wrong shape: ``ValueError``; out of
    bounds: clipped and flagged). ``workers`` defaults to the number of CPUs. With execution
    noise, throw ``i`` uses ``numpy.random.default_rng([seed, first_index + i])``, so results do
    not depend on the number of workers, nor on how a long job is split into calls.
    ``progress(n)`` is called after each finished throw.
    """
    thetas = DEFAULT_LAYOUT.validate(np.atleast_2d(np.asarray(thetas, dtype=float)))
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    if targets.shape != (len(thetas), 2) or not np.all(np.isfinite(targets)):
        raise ValueError(f"targets must be finite with shape ({len(thetas)}, 2), got {targets.shape}")
    low, high = (b.astype(float) for b in action_bounds())
    clipped = np.clip(thetas, low, high)
    was_clipped = np.any(clipped != thetas, axis=1)
    workers = max(1, min(workers or os.cpu_count() or 1, len(thetas)))
    local = threading.local()

    def one(i: int) -> dict:
        sim = getattr(local, "sim", None)
        if sim is None:
            sim = local.sim = ThrowSimulator(physics)
        rng = np.random.default_rng([seed if seed is not None else 0, first_index + i])
        info = sim.execute(clipped[i], targets[i], rng=rng).info()
        info["action_clipped"] = bool(was_clipped[i])
        info["target"] = targets[i].copy()
        if progress is not None:
            progress(1)
        return info

    if workers == 1:
        return [one(i) for i in range(len(thetas))]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(one, range(len(thetas))))
