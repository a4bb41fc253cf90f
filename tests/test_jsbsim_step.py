"""The JSBSim UAV step: faster than the by-name step it replaced, and the same flight."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from follower_firmware.kinematics import FlightLimits, advance_rates, advance_rates_scalar
from leader_brain.bench.fdm import by_name_advance, fly
from leader_brain.cli import main
from swarm_sitl.backends.jsbsim_fdm import AIR_PROPERTIES, FT_M, JsbsimBackend, air_state
from swarm_sitl.model.config import Scenario

LIMITS = FlightLimits(v_min_mps=10.0, v_max_mps=25.0, phi_max_rad=math.radians(35.0),
                      w_max_radps=math.radians(20.0))


def test_scalar_rates_are_the_numpy_rates_bit_for_bit() -> None:
    rng = np.random.default_rng(3)
    # inside the limits, saturated at both ends of both, and a NaN command
    cases = [(15.0, 0.1, a, alpha, h) for a, alpha, h in zip(
        rng.uniform(-30, 30, 400), rng.uniform(-2, 2, 400), rng.uniform(0, 1, 400),
        strict=True)]
    cases += [(25.0, 0.349, 1.0, 1.0, 1.0), (10.0, -0.349, -1.0, -1.0, 1.0),
              (15.0, 0.0, math.nan, math.nan, 0.1)]
    saturated = 0
    for v, w, a, alpha, h in cases:
        ours = advance_rates_scalar(v, w, a, alpha, h, LIMITS)
        numpy = advance_rates(v, w, a, alpha, h, LIMITS)
        for x, y in zip(ours, numpy, strict=True):
            assert (math.isnan(x) and math.isnan(y)) or x == float(y)
        saturated += ours[0] in (LIMITS.v_min_mps, LIMITS.v_max_mps)
    assert saturated > 50  # the saturation was exercised, not only the interior


def test_the_fdm_step_flies_the_by_name_step_bit_for_bit(keep: Scenario) -> None:
    ours, _ = fly(keep, 30, 7, lambda b, command, _dt: b.advance(command, b.params))
    peer, _ = fly(keep, 30, 7, by_name_advance)
    assert np.array_equal(ours, peer)
    # a flight that turns and changes speed, so the comparison covers the loops at work
    assert np.ptp(ours[:, 2]) > 0.5 and np.ptp(ours[:, 4]) > 1.0


def test_the_air_read_through_nodes_is_the_air_read_by_name(keep: Scenario) -> None:
    b = JsbsimBackend(keep, np.array([0.0, 0.0, 0.3, 0.2, 16.0, 0.1]), (1.0, -2.0))
    b.advance((0.5, 0.2), b.params)
    by_name = [b.fdm[name] for name in AIR_PROPERTIES]
    by_name[6:] = [x * FT_M for x in by_name[6:]]
    assert list(b.air_state) == by_name == list(air_state(b.fdm))


def test_bench_fdm_prints_both_figures_and_that_they_flew_the_same(
        capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "fdm", "--steps", "3", "--rounds", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["bit_identical"] is True
    assert out["fdm_steps_per_side"] == 3 * 60
    ours, peer = out["ours_us_per_fdm_step"], out["peer_us_per_fdm_step"]
    assert 0 < ours < math.inf and 0 < peer < math.inf
    assert out["speedup"] == peer / ours
