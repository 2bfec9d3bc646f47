"""``talos-throw bench NAME``: speed benchmarks and (later) the paper's experiments."""

from __future__ import annotations

import argparse
import importlib
import json
from pathlib import Path

#: name -> (module with ``add_arguments(parser)`` and ``run(args) -> dict``, one-line help)
BENCHMARKS: dict[str, tuple[str, str]] = {
    "cdmp": ("benchmarks.cdmp_speed", "CDMP integration: batched against one at a time"),
    "env": ("benchmarks.env_speed", "environment throughput against the physics floor; batch API"),
    "reach": ("benchmarks.reachability", "target-area reachability (n x n grid) and the reality gap effect"),
}


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("bench", help="run a benchmark", description=__doc__)
    names = parser.add_subparsers(dest="benchmark", required=True, metavar="NAME")
    for name, (module_name, help_text) in BENCHMARKS.items():
        sub = names.add_parser(name, help=help_text, description=help_text)
        sub.add_argument("--json", type=Path, metavar="PATH", help="also write the results as JSON")
        importlib.import_module(module_name).add_arguments(sub)
        sub.set_defaults(handler=_run, module=module_name)


def _run(args: argparse.Namespace) -> int:
    from throwing_env.io import write_json_atomic

    results = importlib.import_module(args.module).run(args)
    print(json.dumps(results, indent=2))
    if args.json is not None:
        write_json_atomic(args.json, results)
        print(f"wrote {args.json}")
    return 0
