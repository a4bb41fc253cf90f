"""Subcommands of the ``swarm`` CLI and their shared argument helpers."""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from leader_brain.errors import UserError
from swarm_sitl.backends import BACKENDS, backend_module
from swarm_sitl.config import TASKS, ConfigError, Scenario, load_scenario


def add_backend_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--backend {kinematic,jsbsim}``."""
    parser.add_argument("--backend", default="kinematic", choices=BACKENDS,
                        help="each vehicle's physics: the env's kinematic model or one JSBSim "
                        "FDM per vehicle (needs the [jsbsim] extra; default: kinematic)")


def check_backend(name: str) -> None:
    """Import the backend now, so a missing extra is named before anything is launched."""
    backend_module(name)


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
