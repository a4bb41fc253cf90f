"""``swarm export RUN --to DIR``: copy a run's final policy folder somewhere else.

``make policy`` uses it to install a trained run as the shipped ``--policy default``.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from leader_brain.errors import UserError
from leader_brain.runtime.policy import PolicyFileError, load_policy, resolve_policy_dir


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``export`` subcommand."""
    p = sub.add_parser("export", help="copy a run's policy folder (e.g. to ship it)",
                       description=__doc__)
    p.add_argument("run", type=Path, help="run folder (or policy folder)")
    p.add_argument("--to", type=Path, required=True, help="destination policy folder")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Validate the source policy by loading it, then copy it over the destination."""
    src = resolve_policy_dir(args.run)
    try:
        load_policy(src)
    except PolicyFileError as exc:
        raise UserError(str(exc)) from exc
    if args.to.exists():
        shutil.rmtree(args.to)
    shutil.copytree(src, args.to)
    size_kb = sum(f.stat().st_size for f in args.to.iterdir()) / 1024
    print(f"exported {src} -> {args.to} ({size_kb:.0f} kB)")
    return 0
