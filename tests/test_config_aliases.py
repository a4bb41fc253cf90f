"""``[disturbance]`` is the air's section and ``sigma_uv_mps`` its intensity; the old names
``[noise]`` and ``sigma_xy_mps`` are read as them, one for one, with a one-line warning."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_sitl.model import config_aliases
from swarm_sitl.model.config import (
    CONFIG_DIR,
    TASKS,
    ConfigError,
    load_scenario,
    scenario_from_dict,
    scenario_to_dict,
)


@pytest.fixture(autouse=True)
def _fresh_warnings(monkeypatch: pytest.MonkeyPatch) -> None:
    """Each test sees the once-per-process warning afresh."""
    monkeypatch.setattr(config_aliases, "_told", set())


@pytest.mark.parametrize("task", TASKS)
def test_shipped_files_use_the_new_names_and_load_without_a_warning(task: str, capsys) -> None:
    text = (CONFIG_DIR / "scenarios" / f"{task}.toml").read_text()
    assert "[disturbance]" in text and "\n[noise]" not in text
    assert "\nsigma_uv_mps" in text and "\nsigma_xy_mps" not in text
    load_scenario(task)
    assert capsys.readouterr().err == ""


def test_the_shipped_grid_uses_the_new_names() -> None:
    assert "noise." not in (CONFIG_DIR / "robustness" / "keep.toml").read_text()


def test_old_names_in_set_are_the_new_fields_with_one_warning_line(capsys) -> None:
    old = load_scenario("keep", ["noise.sigma_xy_mps=1.5", "noise.wind_x_mps=-4.0"])
    first = capsys.readouterr().err
    new = load_scenario("keep", ["disturbance.sigma_uv_mps=1.5", "disturbance.wind_x_mps=-4.0"])
    assert old == new
    assert new.disturbance.sigma_uv_mps == 1.5 and new.disturbance.wind_x_mps == -4.0
    assert new.noise is new.disturbance and new.disturbance.sigma_xy_mps == 1.5
    assert len(first.strip().splitlines()) == 1
    assert "[noise] -> [disturbance]" in first and "sigma_uv_mps" in first
    load_scenario("keep", ["noise.wind_x_mps=1.0"])
    assert capsys.readouterr().err == ""  # once per process


def test_a_file_in_the_old_names_loads_as_the_new(tmp_path: Path, capsys) -> None:
    text = (CONFIG_DIR / "scenarios" / "keep.toml").read_text()
    old = tmp_path / "old.toml"
    old.write_text(text.replace("[disturbance]", "[noise]").replace(
        "sigma_uv_mps = 1.0", "sigma_xy_mps = 2.0"))
    sc = load_scenario("keep", path=old)
    assert sc.disturbance.sigma_uv_mps == 2.0
    assert sc == load_scenario("keep", ["disturbance.sigma_uv_mps=2.0"])
    assert str(old) in capsys.readouterr().err


def test_an_override_under_one_name_replaces_the_files_value_under_the_other(
        tmp_path: Path) -> None:
    text = (CONFIG_DIR / "scenarios" / "keep.toml").read_text()
    old = tmp_path / "old.toml"
    old.write_text(text.replace("[disturbance]", "[noise]"))
    sc = load_scenario("keep", ["disturbance.sigma_uv_mps=0.5"], path=old)
    assert sc.disturbance.sigma_uv_mps == 0.5
    assert load_scenario("keep", ["noise.sigma_xy_mps=0.25"]).disturbance.sigma_uv_mps == 0.25


def test_two_spellings_of_one_field_are_refused_naming_both() -> None:
    data = scenario_to_dict(load_scenario("keep"))
    data["noise"] = {"sigma_xy_mps": 2.0}
    with pytest.raises(ConfigError, match=r"noise\.sigma_xy_mps and disturbance\.sigma_uv_mps"):
        scenario_from_dict(data)


def test_an_error_names_the_field_as_written() -> None:
    with pytest.raises(ConfigError, match=r"^noise\.sigma_xy_mps: must be in \[0, 20\]"):
        load_scenario("keep", ["noise.sigma_xy_mps=50"])
    with pytest.raises(ConfigError, match=r"^disturbance\.sigma_uv_mps: must be in \[0, 20\]"):
        load_scenario("keep", ["disturbance.sigma_uv_mps=50"])
    with pytest.raises(ConfigError, match=r"'noise\.bogus': unknown key"):
        load_scenario("keep", ["noise.bogus=1"])


def test_a_scenario_is_written_under_the_new_names() -> None:
    data = scenario_to_dict(load_scenario("keep", ["noise.wind_x_mps=2.0"]))
    assert "noise" not in data and data["disturbance"]["wind_x_mps"] == 2.0
    assert "sigma_uv_mps" in data["disturbance"] and "sigma_xy_mps" not in data["disturbance"]
