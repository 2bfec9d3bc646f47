"""Environment throughput: ``env.step`` against the physics floor, and the batch API.

The floor is the same number of ``mj_step`` calls (one MuJoCo rollout, in C) on the same
compiled model with precomputed controls, and nothing else; ``throughput_ratio`` is env
throws per second over floor throws per second, measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=int, default=100, help="throws per measurement (default 100)")
    parser.add_argument("--workers", type=int, default=None, help="batch threads (default: all CPUs)")
    parser.add_argument("--seed", type=int, default=0)


def valid_random_actions(n: int, seed: int) -> np.ndarray:
    """Valid throws drawn from the demonstrated swing styles (D_AE's candidates). Uniform
    random actions in the v1 box are almost never valid throws, so they cannot be used."""
    from latent_wrappers.generator import ThrowStyles
    from throwing_env.physics import NOMINAL
    from throwing_env.throw import ThrowSimulator

    sim = ThrowSimulator(NOMINAL)
    styles = ThrowStyles()
    kept, i = [], 0
    while len(kept) < n:
        if i > 50 * n:
            raise RuntimeError(f"only {len(kept)} valid throws in {i} swing-style candidates")
        theta, target, _ = styles.candidates(seed, i, i + 1)
        i += 1
        if sim.execute(theta[0], target[0]).valid:
            kept.append(theta[0])
    return np.array(kept)


def run(args: argparse.Namespace) -> dict:
    import gymnasium as gym
    import mujoco

    import throwing_env  # noqa: F401  (registers the ids)
    from throwing_env.batch import throw_batch

    if args.n < 1:
        raise ValueError(f"--n must be >= 1, got {args.n}")
    actions = valid_random_actions(args.n, args.seed)
    env = gym.make("throwing/TalosThrow-v0")
    env.reset(seed=args.seed)
    area = env.unwrapped.target_area
    targets = env.unwrapped.np_random.uniform(area.low, area.high, (args.n, 2))

    steps = []
    start = time.perf_counter()
    for action, target in zip(actions, targets, strict=True):
        env.reset(options={"target": target})
        steps.append(env.step(action)[4]["n_physics_steps"])
    t_env = time.perf_counter() - start

    # Physics floor: the same step counts, one rollout each, controls precomputed.
    sim = env.unwrapped.simulator
    model, data = sim.model, mujoco.MjData(sim.model)
    runner = mujoco.rollout.Rollout(nthread=0)
    hold = sim.initial_state[1 : 1 + 7]
    controls = [np.repeat(hold[None], k, axis=0)[None] for k in steps]
    start = time.perf_counter()
    for ctrl in controls:
        runner.rollout([model], [data], sim.initial_state[None], ctrl, nstep=ctrl.shape[1], skip_checks=True)
    t_floor = time.perf_counter() - start

    workers = args.workers or os.cpu_count() or 1
    throw_batch(actions[:workers], targets[:workers], workers=workers)  # warm the threads' simulators
    start = time.perf_counter()
    throw_batch(actions, targets, workers=1)
    t_single = time.perf_counter() - start
    start = time.perf_counter()
    throw_batch(actions, targets, workers=workers)
    t_batch = time.perf_counter() - start
    n = args.n
    return {
        "n_throws": n,
        "mean_physics_steps": float(np.mean(steps)),
        "throws_per_s": n / t_env,
        "physics_floor_throws_per_s": n / t_floor,
        "throughput_ratio": t_floor / t_env,
        "batch_workers": workers,
        "batch_throws_per_s": n / t_batch,
        "single_thread_throws_per_s": n / t_single,
        "batch_speedup": t_single / t_batch,
    }
