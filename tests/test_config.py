"""Scenario loading, overrides and the errors a user sees for bad values."""

from __future__ import annotations

import pytest

from swarm_sitl.model.config import (
    TASKS,
    ConfigError,
    Scenario,
    load_scenario,
    scenario_from_dict,
    scenario_to_toml,
)


@pytest.mark.parametrize("task", TASKS)
def test_every_shipped_scenario_loads(task: str) -> None:
    sc = load_scenario(task)
    assert sc.task == task
    assert sc.max_steps == 200


def test_embedded_defaults_equal_keep_file() -> None:
    assert load_scenario("keep") == Scenario()


def test_override_takes_effect_and_parses_types() -> None:
    sc = load_scenario("keep", ["noise.sigma_xy_mps=1.5", "comm.variant=flooding",
                                "randomization.enabled=false", "max_steps=50"])
    assert sc.noise.sigma_xy_mps == 1.5
    assert sc.comm.variant == "flooding"
    assert sc.randomization.enabled is False
    assert sc.max_steps == 50


@pytest.mark.parametrize(
    ("override", "names"),
    [
        ("model.bogus=1", ["model.bogus", "unknown key", "v_max_mps"]),
        ("model.v_min_mps=30", ["model.v_min_mps", "v_max_mps"]),
        ("randomization.start_xy_m=-5", ["randomization.start_xy_m", ">= 0"]),
        ("task=fly", ["task", "keep", "change", "obstacle"]),
        ("reward.mode=fancy", ["reward.mode", "paper"]),
        ("comm.variant=mesh", ["comm.variant", "flooding", "direct"]),
        ("model.dt_s=fast", ["model.dt_s", "number"]),
        ("reward.crash_penalty=1", ["reward.crash_penalty", "must exceed"]),
    ],
)
def test_bad_values_name_the_field_and_allowed_values(override: str, names: list[str]) -> None:
    with pytest.raises(ConfigError) as err:
        load_scenario("keep", [override])
    for name in names:
        assert name in str(err.value)


def test_unknown_task_file() -> None:
    with pytest.raises(ConfigError, match="must be one of"):
        load_scenario("loop")


def test_toml_round_trip(tmp_path) -> None:
    import tomllib

    sc = load_scenario("change", ["noise.wind_x_mps=2.0"])
    text = scenario_to_toml(sc)
    assert scenario_from_dict(tomllib.loads(text)) == sc
