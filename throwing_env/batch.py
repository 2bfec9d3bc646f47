"""Many throws at once: batched planning and batched ``mujoco.rollout`` calls.

A batch is planned in one vectorised IK solve and simulated in ``mujoco.rollout`` calls that
step all its throws together on MuJoCo's own threads (``workers`` of them; the rollouts
release the GIL). One simulator per calling thread and physics is kept for the process.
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

#: Throws per ``execute_many`` call and worker: enough to keep the threads busy in every
#: rollout segment, few enough to bound the memory of the recorded states.
THROWS_PER_WORKER = 16

_local = threading.local()


def simulator(physics: PhysicsParams = NOMINAL) -> ThrowSimulator:
    """This thread's simulator for ``physics`` (built on first use)."""
    cache = getattr(_local, "sims", None)
    if cache is None:
        cache = _local.sims = {}
    if physics not in cache:
        cache[physics] = ThrowSimulator(physics)
    return cache[physics]


def check_actions(thetas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validated actions ``(B, 76)`` clipped to the action bounds, and which were clipped."""
    thetas = DEFAULT_LAYOUT.validate(np.atleast_2d(np.asarray(thetas, dtype=float)))
    low, high = (b.astype(float) for b in action_bounds())
    clipped = np.clip(thetas, low, high)
    return clipped, np.any(clipped != thetas, axis=1)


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
    bounds: clipped and flagged). ``workers`` (MuJoCo rollout threads) defaults to the number
    of CPUs. With execution noise, throw ``i`` uses ``numpy.random.default_rng([seed,
    first_index + i])``; a throw's result depends neither on the number of workers nor on the
    other throws of the batch, nor on how a long job is split into calls.
    ``progress(n)`` is called after each finished group of ``n`` throws.
    """
    clipped, was_clipped = check_actions(thetas)
    targets = np.atleast_2d(np.asarray(targets, dtype=float))
    if targets.shape != (len(clipped), 2) or not np.all(np.isfinite(targets)):
        raise ValueError(f"targets must be finite with shape ({len(clipped)}, 2), got {targets.shape}")
    workers = max(1, min(workers or os.cpu_count() or 1, len(clipped)))
    sim = simulator(physics)
    sim.set_threads(workers if workers > 1 else 0)
    base = seed if seed is not None else 0
    out: list[dict | None] = [None] * len(clipped)

    def collect(idx: np.ndarray, results) -> None:
        for i, result in zip(idx, results, strict=True):
            info = result.info()
            info["action_clipped"] = bool(was_clipped[i])
            info["target"] = targets[i].copy()
            out[i] = info
        if progress is not None:
            progress(len(idx))

    # Groups of throws with similar durations: a group's rollouts run until its last ball is
    # down, so mixing short and long throws would leave threads idle at the end of each group.
    # (A throw's result does not depend on its group.)
    group = THROWS_PER_WORKER * workers
    order = np.argsort(clipped[:, DEFAULT_LAYOUT.tau], kind="stable")
    groups = [order[lo : lo + group] for lo in range(0, len(order), group)]

    def prepare(idx: np.ndarray):
        rngs = [np.random.default_rng([base, first_index + int(i)]) for i in idx]
        return sim.prepare(clipped[idx], targets[idx], rngs)

    if workers == 1:
        for idx in groups:
            collect(idx, sim.finish(prepare(idx)))
        return out
    # A two-stage pipeline: plan group j + 1 (GIL) while group j rolls out on MuJoCo's threads.
    with ThreadPoolExecutor(max_workers=1) as pool:
        pending = None
        for idx in groups:
            prepared = prepare(idx)
            if pending is not None:
                collect(pending[0], pending[1].result())
            pending = (idx, pool.submit(sim.finish, prepared))
        collect(pending[0], pending[1].result())
    return out
