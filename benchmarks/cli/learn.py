"""``talos-throw learn``: one learning run of an agent in an action space, at a target."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "learn", help="learn to hit a target with an agent in an action space", description=__doc__
    )
    parser.add_argument(
        "--agent",
        default="power",
        help="power, cmaes, ppo, sac, td3, a2c or a registered / entry-point agent (default power)",
    )
    parser.add_argument(
        "--space",
        default="latent",
        help="cdmp, cdmp_cov (CDMP in the data's whitened coordinates), latent, pca, residual, joint or "
        "joint_residual (the last two step-based, SB3 agents only; default latent)",
    )
    parser.add_argument(
        "--target",
        nargs=2,
        type=float,
        metavar=("D", "H"),
        default=(1.0, 0.3),
        help="target (m); for SB3 agents the evaluation target (default 1.0 0.3)",
    )
    parser.add_argument("--env", default="throwing/TalosThrow-v2", help="base environment id")
    parser.add_argument(
        "--init",
        choices=["gpr", "default"],
        default="default",
        help="episodic agents start from the default throw or the GPR throw for the target",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--tuned",
        type=float,
        default=None,
        metavar="VALUE",
        help="the agent's tuned scalar (PoWER/CMA-ES sigma in units of the data's spread, SB3 learning "
        "rate); default: the value the benchmarks tuned for this agent, space and env "
        "(benchmarks/data/tuned_defaults.json), else the agent's own default",
    )
    parser.add_argument(
        "--scale-data",
        default=None,
        help="database whose spread is the exploration unit (default D_AE; D_s on the reality-gap env)",
    )
    parser.add_argument(
        "--budget",
        type=int,
        default=None,
        help="throws (episodic: per target, default 60; SB3: training throws = episodes, default 2000)",
    )
    parser.add_argument(
        "--n-envs",
        type=int,
        default=1,
        help="throws per step through the batched vector env (CMA-ES generations, SB3 n_envs; default 1)",
    )
    parser.add_argument("--json", type=Path, metavar="PATH", help="write the result as JSON")
    parser.add_argument("--plot", type=Path, metavar="PATH", help="save the error curve and the final throw")
    parser.set_defaults(handler=_run)


def _run(args: argparse.Namespace) -> int:
    import numpy as np
    from tqdm import tqdm

    import agents
    from benchmarks.protocol import exploration_scale, run_agent
    from benchmarks.spaces import GAP_ENV, STEP_SPACES, initial_action, make_space
    from throwing_env.io import write_json_atomic

    if args.plot:  # an unusable path fails now, not after the run
        from benchmarks.plots import check_figure_path

        check_figure_path(args.plot)
    spec = agents.spec(args.agent)
    settings, origin = _tuned_setting(args, spec.tune[0])
    episodic = spec.episodic
    step_based = args.space in STEP_SPACES
    if episodic and step_based:
        raise ValueError(f"the {args.space} space is step-based: use an SB3 agent (ppo, sac, td3, a2c)")
    if not episodic and not step_based:  # SB3 in data units: the episodic agents' tuned step
        from benchmarks.tuned_defaults import sb3_exploration

        exploration, exploration_origin = sb3_exploration(args.space, args.env)
        settings = {**settings, **exploration}
        origin += "; " + exploration_origin
    agent = agents.make(args.agent, **settings, **({"step_based": True} if step_based else {}))
    budget = args.budget if args.budget is not None else (60 if episodic else 2000)
    if budget < 1:
        raise ValueError(f"--budget must be a positive number of throws, got {budget}")
    if args.n_envs < 1:
        raise ValueError(f"--n-envs must be >= 1, got {args.n_envs}")
    env = make_space(args.space, args.env)
    target = tuple(args.target)
    env.reset(options={"target": target})  # validates the target before any learning
    # The batched vector env for the run itself (PoWER asks one throw at a time: no gain).
    run_env = make_space(args.space, args.env, num_envs=args.n_envs) if args.n_envs > 1 else env
    print(origin)
    bar = tqdm(total=budget, desc=f"{args.agent} / {args.space}", unit="throw")

    def progress(history):
        bar.update(1)
        bar.set_postfix(error=f"{history.errors[-1]:.3f}", best=f"{history.best_error:.3f}")

    # The benchmarks' exploration rule: the data's spread in this space's coordinates, around
    # the first throw (SB3 on one-step spaces too: its [-1, 1] actions are in those units).
    initial = None if step_based else initial_action(env, target, args.init, args.env)
    scale_data = None if step_based else (args.scale_data or ("D_s" if args.env == GAP_ENV else "D_AE"))
    scale = None if step_based else exploration_scale(env, scale_data)
    history = run_agent(agent, run_env, budget, args.seed, target, initial, scale, progress)
    bar.close()
    result = {
        "agent": args.agent,
        "space": args.space,
        "env": args.env,
        "target": list(target),
        "seed": args.seed,
        "budget": budget,
        "settings": settings,
        "exploration_scale": None if scale is None else scale.tolist(),
        "scale_data": scale_data,
        **history.as_dict(),
    }
    if not episodic:  # SB3: the final error is the trained policy's throw at the target
        evaluation = history.extra["evaluation"]
        result["final_error_m"] = evaluation["target_error_m"]
        result["target_hit"] = evaluation["target_hit"]
    result.pop("final_mean", None)
    hit = result["throws_to_hit"]
    print(
        f"{args.agent} in the {args.space} space, target {target}: {len(history)} throws, "
        + (f"first hit at throw {hit}" if hit else "no hit")
        + (f", final error {result['final_error_m']:.3f} m" if result["final_error_m"] is not None else "")
    )
    if not episodic:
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
        from benchmarks.plots import plot_learning_run

        final = np.asarray(history.actions[-1]) if episodic else None
        print(f"saved {plot_learning_run(args.plot, history, env, target, final)}")
    return 0


def _tuned_setting(args: argparse.Namespace, setting: str) -> tuple[dict, str]:
    """The agent's tuned scalar and where it came from: ``--tuned``, the shipped benchmark
    value for (agent, space, env), or none (the agent's own default)."""
    from benchmarks.tuned_defaults import SHIPPED, lookup

    if args.tuned is not None:
        return {setting: args.tuned}, f"{setting} = {args.tuned:.3g} (--tuned)"
    entry = lookup(args.agent, args.space, args.env)
    if entry is None or entry["setting"] != setting:
        where = f"{args.agent} / {args.space} / {args.env}"
        return {}, f"{setting}: the agent's default (no tuned value for {where})"
    return {setting: entry["value"]}, (
        f"{setting} = {entry['value']:.3g} (tuned by {entry['source']}; {SHIPPED.name}, --tuned overrides)"
    )
