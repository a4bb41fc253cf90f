"""``swarm bench {env,train,sitl,leader,fdm}``: each prints our figure beside its peer's, same run.

The flags live here; the benchmark modules (``leader_brain.bench``) import torch and
gymnasium, so each is imported only when its benchmark runs.
"""

from __future__ import annotations

import argparse
import importlib
import json
from collections.abc import Callable
from typing import Any

from leader_brain.commands import (
    add_backend_arg,
    add_scenario_args,
    check_backend,
    scenario_from_args,
)
from leader_brain.errors import UserError
from leader_brain.runtime.controllers import CONTROLLERS


def _env_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--num-envs", type=int, default=1024, help="sub-envs in both (default 1024)")
    p.add_argument("--steps", type=int, default=300, help="native vector steps (default 300)")
    p.add_argument("--peer-steps", type=int, default=10,
                   help="SyncVectorEnv steps (default 10; it is much slower)")
    p.add_argument("--scaling", action="store_true",
                   help="also time the native env and the ceiling at 1, 4, 16, ... 16384 envs")
    add_scenario_args(p)


def _train_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--full", action="store_true",
                   help="the full comparison (larger budgets; ~35 min) instead of ~5 min")
    p.add_argument("--steps", type=int, default=None,
                   help="like-for-like step budget per side (default 16384, full 131072)")
    p.add_argument("--cap-s", type=float, default=None,
                   help="time-to-quality wall cap per side in s (default 120, full 900)")
    p.add_argument("--eval-episodes", type=int, default=200,
                   help="held-out episodes per quality check (default 200)")
    p.add_argument("--seed", type=int, default=0, help="training seed of both sides")


def _sitl_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seeds", type=int, default=3,
                   help="lockstep flights (seeds 0..N-1) to time (default: 3)")
    p.add_argument("--controller", default="slot", choices=CONTROLLERS,
                   help="pilot for every flight (default: slot)")
    p.add_argument("--rt-duration", type=float, default=20.0, metavar="S",
                   help="simulation seconds of the realtime transit flight (default: 20)")
    p.add_argument("--rt-speedup", type=float, default=2.0,
                   help="speed-up of the realtime transit flight (default: 2)")
    add_backend_arg(p)


def _leader_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", default=None,
                   help="policy folder (default: the task's shipped policy)")
    p.add_argument("--seed", type=int, default=0, help="seed of the recorded flight")
    p.add_argument("--passes", type=int, default=10,
                   help="replays of the recorded flight per runtime (default 10)")
    p.add_argument("--inference-calls", type=int, default=20000,
                   help="single inference calls timed alone per runtime (default 20000)")
    add_scenario_args(p)


def _fdm_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=100,
                   help="decision steps of one UAV per round and side (default 100)")
    p.add_argument("--rounds", type=int, default=4,
                   help="rounds, each side once per round, alternating (default 4)")
    p.add_argument("--seed", type=int, default=0, help="seed of the commands and winds")
    add_scenario_args(p)


BENCHES: dict[str, tuple[Callable[[argparse.ArgumentParser], None], str, str, str | None]] = {
    "env": (_env_args, "leader_brain.bench.env", "run_bench_env", "format_bench_env"),
    "train": (_train_args, "leader_brain.bench.train", "run_bench_train", "format_bench_train"),
    "sitl": (_sitl_args, "leader_brain.bench.sitl", "run_bench_sitl", "format_bench_sitl"),
    "leader": (_leader_args, "leader_brain.bench.leader", "run_bench_leader",
               "format_bench_leader"),
    "fdm": (_fdm_args, "leader_brain.bench.fdm", "run_bench_fdm", "format_bench_fdm"),
}
"""bench name -> (its flags, module, run function, optional formatter)"""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``bench`` subcommand and its benchmarks."""
    p = sub.add_parser("bench", help="benchmarks against their peers, in the same run")
    benches = p.add_subparsers(dest="bench", required=True, metavar="BENCH")
    for name, (add_args, _, _, _) in BENCHES.items():
        bp = benches.add_parser(name, help=f"the {name} benchmark")
        bp.add_argument("--json", action="store_true", help="print one JSON object")
        add_args(bp)
        bp.set_defaults(func=_runner(name))


def _runner(name: str) -> Callable[[argparse.Namespace], int]:
    _, module, run_name, fmt_name = BENCHES[name]

    def run(args: argparse.Namespace) -> int:
        if hasattr(args, "backend"):
            check_backend(args.backend)
        mod = importlib.import_module(module)
        extra: tuple[Any, ...] = ()
        if hasattr(args, "overrides"):
            extra = (scenario_from_args(args.task, args.overrides),)
        try:
            result = getattr(mod, run_name)(args, *extra)
        except ValueError as exc:
            raise UserError(str(exc)) from exc
        if args.json or fmt_name is None:
            print(json.dumps(result, indent=None if args.json else 2))
        else:
            print(getattr(mod, fmt_name)(result))
        return 0

    return run
