"""Shared fixtures."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from follower_firmware.keys import KEY_ENV
from swarm_sitl.model.config import Scenario, load_scenario

PARITY_ENV = ("ATEN_CPU_CAPABILITY", "MKL_ENABLE_INSTRUCTIONS", "OPENBLAS_CORETYPE",
              "NPY_DISABLE_CPU_FEATURES", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
              "OPENBLAS_NUM_THREADS")
"""what the Makefile's parity reruns set to pick kernels and threads"""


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


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter,
                            config: pytest.Config) -> None:
    """After a parity rerun (``-m parity``, see the Makefile): which kernels and threads ran
    (shown under -q too, unlike the report header)."""
    if "parity" not in str(config.getoption("markexpr")):
        return
    import torch

    env = " ".join(f"{k}={os.environ.get(k, '-')}" for k in PARITY_ENV)
    terminalreporter.write_line(f"parity run: torch {torch.backends.cpu.get_cpu_capability()} "
                                f"kernels, {torch.get_num_threads()} thread(s); {env}")
