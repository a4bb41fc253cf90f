"""``swarm bench {env,train,sitl}``: each prints our figure beside its peer's, same run."""

from __future__ import annotations

import argparse
import importlib
import json

from leader_brain.commands import UserError

BENCHES = {
    "env": ("leader_brain.bench_env", "add_bench_env_args", "run_bench_env", "format_bench_env"),
    "train": ("leader_brain.bench_train", "add_bench_train_args", "run_bench_train", None),
    "sitl": ("leader_brain.bench_sitl", "add_bench_sitl_args", "run_bench_sitl",
             "format_bench_sitl"),
}
"""bench name -> (module, add-args function, run function, optional formatter)"""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``bench`` subcommand and its benchmarks."""
    p = sub.add_parser("bench", help="benchmarks against their peers, in the same run")
    benches = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for name, (module, add_args, _, _) in BENCHES.items():
        bp = benches.add_parser(name, help=f"the {name} benchmark")
        bp.add_argument("--json", action="store_true", help="print one JSON object")
        getattr(importlib.import_module(module), add_args)(bp)
        bp.set_defaults(func=_runner(name))


def _runner(name: str):
    module, _, run_name, fmt_name = BENCHES[name]

    def run(args: argparse.Namespace) -> int:
        mod = importlib.import_module(module)
        try:
            result = getattr(mod, run_name)(args)
        except ValueError as exc:
            raise UserError(str(exc)) from exc
        if args.json or fmt_name is None:
            print(json.dumps(result, indent=None if args.json else 2))
        else:
            print(getattr(mod, fmt_name)(result))
        return 0

    return run
