"""Subcommands of the ``swarm`` CLI and their shared argument helpers."""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from pathlib import Path

from leader_brain.errors import UserError
from leader_brain.runtime.policy import PolicyFileError, check_fits, read_meta, resolve_policy_dir
from swarm_sitl.backends import BACKENDS, backend_module
from swarm_sitl.model.config import TASKS, ConfigError, Scenario, load_scenario


def add_backend_arg(parser: argparse.ArgumentParser) -> None:
    """Add ``--backend {kinematic,jsbsim}``."""
    parser.add_argument("--backend", default="kinematic", choices=BACKENDS,
                        help="each vehicle's physics: the env's kinematic model or one JSBSim "
                        "FDM per vehicle (default: kinematic)")


def check_backend(name: str) -> None:
    """Import the backend now, so a missing extra is named before anything is launched."""
    backend_module(name)


def add_scenario_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--task`` and repeated ``--set section.field=value`` to a parser."""
    parser.add_argument("--task", default="keep", choices=TASKS, help="scenario (default: keep)")
    parser.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="SECTION.FIELD=VALUE",
        help="override a scenario field, e.g. --set disturbance.sigma_uv_mps=1.5 (repeatable)",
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


MAX_SPEEDUP = 50.0
"""realtime flights faster than this are beyond what two cores keep up with: the clocks drift
and the flight no longer means anything"""


def check_seed(seed: int | None) -> None:
    """UserError unless ``seed`` is a non-negative integer (numpy's generators need one)."""
    if seed is not None and seed < 0:
        raise UserError(f"--seed must be a non-negative integer, got {seed}")


def check_speedup(speedup: float) -> None:
    """UserError unless the realtime speed-up is in (0, MAX_SPEEDUP]."""
    if not (math.isfinite(speedup) and 0 < speedup <= MAX_SPEEDUP):
        raise UserError(f"--speedup must be in (0, {MAX_SPEEDUP:g}], got {speedup}")

