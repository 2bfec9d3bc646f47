"""``talos-throw learn``: one learning run of an agent in an action space, at a target."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import agents
from benchmarks.cli import checks
from benchmarks.cli.data import DATABASE_NAMES
from benchmarks.protocol import EPISODIC_BUDGET, INITS, SB3_BUDGET, Learning
from benchmarks.spaces import REGISTRY


def _agent_help() -> str:
    names = agents.names()
    return f"one of {', '.join(names)} (registered and entry-point agents included; default power)"


def _space_help() -> str:
    lines = [f"{name}: {space.summary}" for name, space in REGISTRY.items()]
    return "; ".join(lines) + " (default latent)"


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``learn`` command with its options and handler to ``talos-throw``'s ``subparsers``."""
    defaults = Learning()
    parser = subparsers.add_parser(
        "learn", help="learn to hit a target with an agent in an action space", description=__doc__
    )
    parser.add_argument("--agent", default=defaults.agent, help=_agent_help())
    parser.add_argument("--space", default=defaults.space, choices=list(REGISTRY), help=_space_help())
    parser.add_argument(
        "--target",
        nargs=2,
        type=float,
        metavar=("D", "H"),
        default=defaults.target,
        help="target (m); for SB3 agents the evaluation target (default 1.0 0.3)",
    )
    parser.add_argument("--env", default=defaults.env, help="base environment id")
    parser.add_argument(
        "--init",
        choices=list(INITS),
        default=defaults.init,
        help="the first throw, the same in every space: roundtrip = decode(clip(encode(default "
        "throw))) through AE_s, the benchmarks' (default); default = the default throw; gpr = the GPR "
        "throw for the target",
    )
    checks.add_seed(parser, "the agent's exploration and networks", defaults.seed)
    parser.add_argument(
        "--tuned",
        type=checks.positive_number,
        default=None,
        metavar="VALUE",
        help="the agent's tuned scalar (PoWER/CMA-ES sigma in units of the data's spread, SB3 learning "
        "rate, trpl mean bound); default: the value the benchmarks tuned for this agent, space and env "
        "(benchmarks/data/tuned_defaults.json), else the agent's own default; the cell's other tuned "
        "settings (SB3's and trpl's initial noise on a one-step space) are used either way",
    )
    parser.add_argument(
        "--scale-data",
        default=None,
        choices=DATABASE_NAMES,
        help="database whose spread is the exploration unit (default D_AE; D_s on the reality-gap env)",
    )
    parser.add_argument(
        "--budget",
        type=checks.positive,
        default=None,
        help=f"throws (episodic: per target, default {EPISODIC_BUDGET}; SB3: training throws = episodes, "
        f"default {SB3_BUDGET})",
    )
    parser.add_argument(
        "--n-envs",
        type=checks.positive,
        default=defaults.n_envs,
        help="throws per step through the batched vector env (CMA-ES generations, SB3 n_envs; default 1)",
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the result as JSON")
    parser.add_argument("--plot", type=Path, metavar="PATH", help="save the error curve and the final throw")
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    from benchmarks.plots import plot_learning_run
    from benchmarks.protocol import plan_learning
    from throwing_env.io import write_json_atomic

    # Every argument is checked before the envs are made and the agent runs.
    checks.output_file("--json", args.json)
    checks.figure_file("--plot", args.plot)
    if args.agent not in agents.names():
        hint = checks.did_you_mean(args.agent, agents.names())
        raise checks.UsageError(
            "--agent", f"unknown agent {args.agent!r}{hint} (one of {', '.join(agents.names())})"
        )
    checks.env_id("--env", args.env)
    plan = plan_learning(
        Learning(
            agent=args.agent,
            space=args.space,
            target=tuple(args.target),
            env=args.env,
            init=args.init,
            seed=args.seed,
            tuned=args.tuned,
            scale_data=args.scale_data,
            budget=args.budget,
            n_envs=args.n_envs,
        )
    )
    print(plan.origin)
    print(plan.start)
    bar = tqdm(total=plan.budget, desc=f"{args.agent} / {args.space}", unit="throw")

    def progress(history):
        bar.update(1)
        bar.set_postfix(error=f"{history.errors[-1]:.3f}", best=f"{history.best_error:.3f}")

    try:
        history, result = plan.run(progress)
    except agents.TrainingDiverged as diverged:  # a setting the user chose: the one-line error
        raise ValueError(str(diverged)) from diverged
    bar.close()
    hit = result["throws_to_hit"]
    print(
        f"{args.agent} in the {args.space} space, target {tuple(args.target)}: {len(history)} throws, "
        + (f"first hit at throw {hit}" if hit else "no hit")
        + (f", final error {result['final_error_m']:.3f} m" if result["final_error_m"] is not None else "")
    )
    if not plan.episodic:
        ev = history.extra["evaluation"]
        error = ev["target_error_m"]
        at_target = "no valid landing" if error is None else f"error {error:.3f} m"
        print(
            f"trained policy: {at_target} at the target, "
            f"hit rate {ev['grid_hit_rate']:.2f} on a {len(ev['grid_targets'])}-target grid"
        )
    if args.json:
        write_json_atomic(args.json, json.loads(json.dumps(result, default=float)))
        print(f"wrote {args.json}")
    if args.plot:
        final = np.asarray(history.actions[-1]) if plan.episodic else None
        print(f"saved {plot_learning_run(args.plot, history, plan.env, tuple(args.target), final)}")
    return 0
