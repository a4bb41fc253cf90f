"""Shared fixtures."""

from __future__ import annotations

import pytest

from swarm_sitl.config import Scenario, load_scenario


@pytest.fixture
def keep() -> Scenario:
    """The default keep scenario."""
    return load_scenario("keep")
