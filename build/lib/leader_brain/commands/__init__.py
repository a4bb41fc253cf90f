"""Subcommands of the ``swarm`` CLI and their shared argument helpers."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from leader_brain.errors import UserError
from swarm_sitl.config import TASKS, ConfigError, Scenario, load_scenario


def add_scenario_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--task`` and repeated ``--set section.field=value`` to a parser."""
    parser.add_argument("--task", default="keep", choices=TASKS, help="scenario (default: keep)")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
        help="override a scenario field, e.g. --set noise.sigma_xy_mps=1.5 (repeatable)",
    )


def scenario_from_args(task: str, overrides: Sequence[str]) -> Scenario:
    """Load a scenario, turning configuration errors into UserError."""
    try:
        return load_scenario(task, overrides)
    except ConfigError as exc:
        raise UserError(str(exc)) from exc
