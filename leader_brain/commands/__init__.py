"""Subcommands of the ``swarm`` CLI and their shared argument helpers."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

from leader_brain.errors import UserError
from leader_brain.runtime.policy import PolicyFileError, check_fits, read_meta, resolve_policy_dir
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


def add_force_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--force``: fly a policy trained for another task or comm variant."""
    parser.add_argument("--force", action="store_true",
                        help="use a policy trained for another task or comm variant")


def policy_for_scenario(spec: str, scenario: Scenario, force: bool) -> Path:
    """The policy folder ``spec`` names (``default``: the scenario task's shipped one),
    checked to be readable and, unless ``force``, trained for this task and comm variant."""
    try:
        path = resolve_policy_dir(spec, scenario.task)
        meta = read_meta(path)
        if not force:
            check_fits(meta, scenario.task, scenario.comm.variant)
    except PolicyFileError as exc:
        raise UserError(f"--policy {spec}: {exc}") from exc
    return path
