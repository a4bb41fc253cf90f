"""Shared fixtures."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from follower_firmware.keys import KEY_ENV
from swarm_sitl.model.config import Scenario, load_scenario

if TYPE_CHECKING:
    from leader_brain.sitl.flight import Flight

pytest_plugins = ("pytester",)  # tests/test_slow_marker.py runs this conftest in a small suite

PARITY_ENV = ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "OPENBLAS_CORETYPE",
              "NPY_DISABLE_CPU_FEATURES", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
              "OPENBLAS_NUM_THREADS")
"""what the Makefile's parity reruns set to pick kernels and threads"""

SLOW_ENV = "SWARM_SLOW"
"""set to 1 to run the ``slow`` tests locally (as ``--runslow`` does)"""
SLOW_SKIPPED = pytest.StashKey[int]()
"""how many collected tests this session skips as ``slow``"""
SKIP_SLOW = pytest.mark.skip(reason="slow: runs in CI; locally with --runslow or SWARM_SLOW=1")


def _flag(name: str) -> bool:
    """Whether an environment flag is set to something other than empty, 0 or false."""
    return os.environ.get(name, "").strip().lower() not in {"", "0", "false", "no"}


def run_slow(config: pytest.Config) -> bool:
    """Whether this session runs the ``slow`` tests: in CI (``CI=true``, as CI services set
    it and ``.ci/run`` is run), with ``--runslow``, or with ``SWARM_SLOW=1``."""
    return bool(config.getoption("runslow")) or _flag("CI") or _flag(SLOW_ENV)


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--runslow``: run the tests marked ``slow`` too (a local ``make test`` skips them)."""
    parser.addoption("--runslow", action="store_true", default=False,
                     help="run the tests marked slow too (the default in CI, CI=true)")


@pytest.hookimpl(trylast=True)  # after -m/-k deselected: count only what would have run
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Skip the ``slow`` tests unless asked for: skipped, not deselected, so that a local
    run's summary counts them and ``-rs`` says how to run them."""
    if run_slow(config):
        return
    skipped = 0
    for item in items:
        if item.get_closest_marker("slow") is not None:
            item.add_marker(SKIP_SLOW)
            skipped += 1
    config.stash[SLOW_SKIPPED] = skipped


@pytest.fixture
def keep() -> Scenario:
    """The default keep scenario."""
    return load_scenario("keep")


@pytest.fixture(scope="session", autouse=True)
def swarm_key_file(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """One signing key file for the whole session, never the user's own.

    Session-scoped and autouse so that module-scoped flight fixtures see it too.
    """
    path = tmp_path_factory.mktemp("swarm-key") / "swarm.key"
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv(KEY_ENV, str(path))
        yield path


@pytest.fixture(scope="session")
def keep_flight_seed3(tmp_path_factory: pytest.TempPathFactory) -> Flight:
    """The seeded lockstep keep flight of the slot controller (seed 3, the ground station
    pointed at a dead port), flown once for every test that compares a flight with it:
    test_sitl_lockstep's second flight of the seed, test_attacks' attacked one."""
    from leader_brain.sitl.flight import FlightSpec, fly  # a flight's imports, only if flown

    spec = FlightSpec(scenario=load_scenario("keep"), seed=3, controller="slot",
                      gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path_factory.mktemp("seed3"))
    flight = fly(spec)
    assert flight.result.ok, flight.result.message
    return flight


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter,
                            config: pytest.Config) -> None:
    """After a parity rerun (``-m parity``, see the Makefile): which kernels and threads ran
    (shown under -q too, unlike the report header); and how many ``slow`` tests a local run
    left out, so that a green local run is not taken for the whole suite."""
    skipped = config.stash.get(SLOW_SKIPPED, 0)
    if skipped:
        terminalreporter.write_line(f"{skipped} slow test(s) skipped: CI runs them; run them "
                                    "here with --runslow or SWARM_SLOW=1")
    if "parity" not in str(config.getoption("markexpr")):
        return
    import torch

    env = " ".join(f"{k}={os.environ.get(k, '-')}" for k in PARITY_ENV)
    terminalreporter.write_line(f"parity run: torch {torch.backends.cpu.get_cpu_capability()} "
                                f"kernels, {torch.get_num_threads()} thread(s); {env}")
