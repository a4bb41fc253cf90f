"""Scenario numbers have physical domains, and errors name what the user wrote, briefly."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm_sitl.model.config import CONFIG_DIR, ConfigError, load_scenario
from swarm_sitl.model.config_domains import MAX_SHOWN_CHARS


@pytest.mark.parametrize(("override", "named"), [
    ("model.substeps=1000000000", "model.substeps: must be in [1, 100]"),
    ("noise.sigma_xy_mps=1e308", "noise.sigma_xy_mps: must be in [0, 20]"),
    ("model.dt_s=1e-300", "model.dt_s: must be in [0.01, 5]"),
    ("max_steps=100000000", "max_steps: must be in [1, 100000]"),
    ("reward.formation_weight=1e300", "reward.formation_weight: must be in"),
    ("formation.slot_length_m=[20, 40, 20, 40, 1e30]", "formation.slot_length_m: must be in"),
])
def test_a_value_outside_its_physical_domain_is_refused_by_its_own_name(override: str,
                                                                       named: str) -> None:
    with pytest.raises(ConfigError) as err:
        load_scenario("keep", [override])
    assert str(err.value).startswith(named), err.value
    assert "crash_penalty" not in str(err.value)


def test_a_huge_value_is_quoted_briefly() -> None:
    huge = "x" * 50_000_000
    for override in (f"task={huge}", f"model.dt_s={huge}", f"{huge}=1"):
        with pytest.raises(ConfigError) as err:
            load_scenario("keep", [override])
        assert len(str(err.value)) < 2 * MAX_SHOWN_CHARS + 200


def test_bytes_that_are_not_utf8_give_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b'task = "keep"\n# caf\xe9\n')
    with pytest.raises(ConfigError, match=r"not UTF-8 text \(byte 0xe9"):
        load_scenario("keep", path=bad)
    with pytest.raises(ConfigError) as err:  # an argument in a non-UTF-8 locale
        load_scenario("keep", ["task=caf\udce9"])
    assert str(err.value).isascii()


def test_the_shipped_file_of_one_task_does_not_fly_another(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch
                                                           ) -> None:
    configs = tmp_path / "configs"
    (configs / "scenarios").mkdir(parents=True)
    keep = (CONFIG_DIR / "scenarios" / "keep.toml").read_text()
    (configs / "scenarios" / "keep.toml").write_text(keep.replace('task = "keep"',
                                                                 'task = "obstacle"'))
    monkeypatch.setattr("swarm_sitl.model.config.CONFIG_DIR", configs)
    with pytest.raises(ConfigError, match="says task = 'obstacle', but task 'keep'"):
        load_scenario("keep")
