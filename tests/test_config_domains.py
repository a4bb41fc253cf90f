"""Every scenario field refuses an out-of-domain value, and the error names the field.

``DOMAINS`` gives, per field, values outside its domain; the coverage test makes a new field
without an entry fail, so no field can be added unchecked. Values go in as the parsed TOML
would bring them (through ``scenario_from_dict``), the path ``--set`` and the files share.
"""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_sitl.model.config import (
    COMM_VARIANTS,
    DTYPES,
    REWARD_MODES,
    SLOT_FRAMES,
    TASKS,
    ConfigError,
    Scenario,
    scenario_from_dict,
    scenario_to_dict,
)
from swarm_sitl.model.radio_model import LOSS_MODELS

NON_FINITE = st.sampled_from([math.nan, math.inf, -math.inf])
WORDS = st.text(min_size=1, max_size=12)


def below(x: float, inclusive: bool = False) -> st.SearchStrategy[float]:
    """Finite or -inf floats under ``x`` (``x`` itself when ``inclusive``)."""
    return st.floats(max_value=x, exclude_max=not inclusive, allow_nan=False)


def above(x: float, inclusive: bool = False) -> st.SearchStrategy[float]:
    """Floats over ``x``."""
    return st.floats(min_value=x, exclude_min=not inclusive, allow_nan=False)


def not_in(choices: tuple[str, ...]) -> st.SearchStrategy[str]:
    """Strings that are none of ``choices``."""
    return WORDS.filter(lambda w: w not in choices)


def five_with(bad: st.SearchStrategy[float]) -> st.SearchStrategy[list[float]]:
    """Five slot values, one of them drawn from ``bad``."""
    return st.tuples(st.integers(0, 4), bad).map(
        lambda ib: [ib[1] if i == ib[0] else 20.0 for i in range(5)])


WRONG_LENGTH = st.lists(st.floats(1.0, 50.0), max_size=8).filter(lambda v: len(v) != 5)
UNCONSTRAINED = NON_FINITE
"""coordinates and headings: any finite number is valid"""

DOMAINS: dict[str, st.SearchStrategy[object]] = {
    "task": not_in(TASKS),
    "max_steps": st.integers(max_value=0),
    "model.dt_s": below(0.0, inclusive=True),
    "model.substeps": st.integers(max_value=0),
    "model.g_mps2": below(0.0, inclusive=True),
    "model.v_min_mps": below(0.0, inclusive=True) | above(25.0),
    "model.v_max_mps": below(10.0),
    "model.phi_max_deg": below(0.0, inclusive=True) | above(90.0, inclusive=True),
    "model.w_max_degps": below(0.0, inclusive=True),
    "model.a_v_max_mps2": below(0.0, inclusive=True),
    "model.alpha_phi_max_radps2": below(0.0, inclusive=True),
    "model.dtype": not_in(DTYPES),
    "disturbance.sigma_uv_mps": below(0.0),
    "disturbance.sigma_psi_radps": below(0.0),
    "disturbance.sigma_phi_radps": below(0.0),
    "disturbance.turbulence": not_in(("", "none", "light", "moderate", "severe")),
    "disturbance.alt_m": st.one_of(below(0.0), above(304.8)),
    "disturbance.length_m": below(0.0),
    "disturbance.wind_x_mps": UNCONSTRAINED,
    "disturbance.wind_y_mps": UNCONSTRAINED,
    "formation.leader_x_m": UNCONSTRAINED,
    "formation.leader_y_m": UNCONSTRAINED,
    "formation.heading_deg": UNCONSTRAINED,
    "formation.speed_mps": below(10.0) | above(25.0),
    "formation.slot_bearing_deg": WRONG_LENGTH | five_with(NON_FINITE),
    "formation.slot_length_m": WRONG_LENGTH | five_with(below(0.0, inclusive=True)),
    "formation.goal_bearing_deg": WRONG_LENGTH.filter(bool),
    "formation.goal_length_m": st.lists(st.floats(1.0, 50.0), min_size=1, max_size=8),
    "formation.slot_frame": not_in(SLOT_FRAMES),
    "target.x_m": UNCONSTRAINED,
    "target.y_m": UNCONSTRAINED,
    "target.radius_m": below(0.0, inclusive=True),
    "obstacle.x_m": UNCONSTRAINED,
    "obstacle.y_m": UNCONSTRAINED,
    "obstacle.radius_m": below(0.0),
    "sensor.pos_sigma_m": below(0.0) | above(100.0),
    "sensor.heading_sigma_rad": below(0.0) | above(3.2),
    "sensor.speed_sigma_mps": below(0.0) | above(20.0),
    "comm.d_com_m": below(3.0, inclusive=True),
    "comm.d_cra_m": below(0.0, inclusive=True) | above(30.0, inclusive=True),
    "comm.variant": not_in(COMM_VARIANTS),
    "comm.loss_prob": below(0.0) | above(1.0, inclusive=True),
    "comm.latency_s": below(0.0) | above(1.0, inclusive=True),
    "comm.loss_model": not_in(LOSS_MODELS),
    "comm.ge_good_loss_prob": below(0.0) | above(1.0),
    "comm.ge_bad_loss_prob": below(0.0) | above(1.0),
    "comm.ge_good_mean_s": below(0.0, inclusive=True),
    "comm.ge_bad_mean_s": below(0.0, inclusive=True),
    "comm.jitter_s": below(0.0) | above(0.0),
    "comm.duplicate_prob": below(0.0) | above(1.0),
    "randomization.enabled": st.integers() | WORDS,
    "randomization.start_xy_m": below(0.0),
    "randomization.start_heading_deg": below(0.0),
    "randomization.follower_jitter_m": below(0.0),
    "randomization.target_xy_m": below(0.0),
    "randomization.sigma_xy_min_mps": above(0.0, inclusive=True),
    "randomization.sigma_xy_max_mps": above(0.0, inclusive=True),
    "randomization.wind_max_mps": below(0.0),
    "reward.mode": not_in(REWARD_MODES),
    "reward.progress_per_m": below(0.0),
    "reward.formation_weight": below(0.0),
    "reward.formation_scale_m": below(0.0, inclusive=True),
    "reward.formation_progress_per_m": below(0.0),
    "reward.success_bonus": below(0.0),
    "reward.crash_penalty": below(0.0),
    "reward.paper_bonus": below(0.0),
    "reward.paper_penalty": below(0.0),
}
"""field -> values outside its domain, the other fields at their defaults; for the
randomization's noise range (both negative by default = off), one end alone is refused"""


def leaf_fields(cls: type = Scenario, prefix: str = "") -> list[tuple[str, object]]:
    """(dotted name, default) of every scalar or list field of the scenario tree."""
    out = []
    for f in dataclasses.fields(cls):
        default = f.default_factory() if f.default_factory is not dataclasses.MISSING else f.default
        if dataclasses.is_dataclass(default):
            out += leaf_fields(type(default), f"{prefix}{f.name}.")
        else:
            out.append((f"{prefix}{f.name}", default))
    return out


FIELDS = dict(leaf_fields())


def with_value(path: str, value: object) -> dict:
    """The default scenario as a raw mapping with one field replaced."""
    data = scenario_to_dict(Scenario())
    node = data
    *sections, name = path.split(".")
    for part in sections:
        node = node[part]
    node[name] = value
    return data


def wrong_type(default: object) -> object:
    """A value of the wrong type for a field with this default."""
    if isinstance(default, bool):
        return 1
    if isinstance(default, int | float):
        return "fast"
    if isinstance(default, str):
        return 3.0
    return "20, 40"  # a list field given a string


def test_every_field_has_an_out_of_domain_entry() -> None:
    assert set(DOMAINS) == set(FIELDS)


@pytest.mark.parametrize("path", sorted(FIELDS))
def test_wrong_type_is_refused_naming_the_field(path: str) -> None:
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(with_value(path, wrong_type(FIELDS[path])))
    assert str(err.value).startswith(path + ":")


@pytest.mark.parametrize("path", sorted(DOMAINS))
@settings(max_examples=25, deadline=None)
@given(data=st.data())
def test_out_of_domain_value_is_refused_naming_the_field(path: str, data: st.DataObject) -> None:
    value = data.draw(DOMAINS[path], label=path)
    with pytest.raises(ConfigError) as err:
        scenario_from_dict(with_value(path, value))
    assert path in str(err.value)


def test_the_shipped_defaults_are_inside_every_domain() -> None:
    assert scenario_from_dict(scenario_to_dict(Scenario())) == Scenario()
