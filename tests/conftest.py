"""Shared fixtures."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from follower_firmware.keys import KEY_ENV
from swarm_sitl.model.config import Scenario, load_scenario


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
