"""An autopilot tuned slower or faster than the adapters assume: the adapters identify its
roll response from its reports and lead by what they measured, so the bank the leader
predicts (the kinematic model under the firmware's commands) is still the bank flown."""

from __future__ import annotations

import math

import numpy as np
import pytest

from follower_firmware.autopilot import AdapterConfig, make_adapter
from follower_firmware.autopilot.arduplane import ArduPlaneAdapter
from follower_firmware.autopilot.identify import GAIN_RANGE, RollResponse
from follower_firmware.params import FirmwareParams
from swarm_sitl.autopilots.trial import bank_command, bank_prediction_error_deg, fly_trial

TURNS = [(0.0, 0.0), (3.0, 25.0), (9.0, -25.0), (15.0, 10.0), (19.0, -30.0), (25.0, 0.0)]
"""quick reversals: each one a roll the autopilot's lag shows in"""
PARAMS = FirmwareParams()


def test_roll_response_finds_a_lag_twice_as_slow_as_its_prior() -> None:
    """Recursive least squares on w' = a w + b u: from the prior of a 0.5 s roll time
    constant, a response of 1.0 s is found within 5 % from 10 s of holds; holds with no
    input and no change teach nothing; the estimate stays within its bounds."""
    a0 = math.exp(-1.0)
    est = RollResponse(a0, (1 - a0) / 0.5)
    rng = np.random.default_rng(0)
    true_a, true_gain = math.exp(-1.0), 1.0 / 1.0
    w = 0.0
    for _ in range(100):
        est.update(w, 0.0, w)  # a quiet hold: skipped
        u = float(rng.choice([-1.0, 1.0]) * rng.uniform(0.05, 0.3))
        w_next = true_a * w + true_gain * (1 - true_a) * u
        est.update(w, u, w_next)
        w = w_next
    assert est.updates == 100
    assert est.gain == pytest.approx(true_gain, rel=0.05)
    assert est.lag_s(0.1) == pytest.approx(0.1, rel=0.05)
    wild = RollResponse(a0, (1 - a0) / 0.5)
    for _ in range(50):  # a rate that answers nothing: the gain stops at its bound
        wild.update(0.0, 0.3, 0.0)
    assert wild.gain == pytest.approx(2.0 / GAIN_RANGE)


def test_a_fresh_adapter_leads_by_its_configured_constants() -> None:
    """Before any report the estimate is the prior: the configured RLL2SRV_TCONST and lag."""
    adapter = make_adapter("arduplane", 2, PARAMS)
    assert isinstance(adapter, ArduPlaneAdapter)
    cfg = AdapterConfig()
    assert adapter.roll_tc_s == pytest.approx(cfg.roll_tc_s)
    assert adapter.rate_tc_s == pytest.approx(cfg.rate_tc_s)


@pytest.fixture(scope="module")
def matched_error_deg() -> float:
    """The bank prediction error behind an ArduPlane tuned as the adapter assumes."""
    pytest.importorskip("jsbsim")
    trace = fly_trial("arduplane", "new", bank_command(TURNS, PARAMS), 30.0)
    return bank_prediction_error_deg(trace, PARAMS)


def test_arduplane_twice_as_slow_flies_the_bank_the_leader_predicts(
        matched_error_deg: float) -> None:
    """RLL2SRV_TCONST 1.0 s where the adapter assumes 0.5 s: leading by the assumed constant
    asked for half the roll rate and the bank ran 1.1 deg (rms) off the leader's 0.5 s
    prediction, which made the formation oscillate apart; leading by the measured one keeps
    it within 0.7 deg, and a matched autopilot within 0.4."""
    trace = fly_trial("arduplane", "new", bank_command(TURNS, PARAMS), 30.0, tc_scale=2.0)
    assert trace.diverged is None
    assert matched_error_deg < 0.4
    assert bank_prediction_error_deg(trace, PARAMS) < 0.7


def test_px4_twice_as_slow_flies_the_bank_the_leader_predicts() -> None:
    """PX4's rate-controller gains halved: the roll rate sent sits at FW_R_RMAX through a
    quick reversal while the slow loop catches up, and chasing the bank lag that left
    carried the bank 0.86 deg (rms) off the leader's prediction; with the reference's bank
    given back where the rate is cut (anti-windup) it stays within 0.7 deg, as behind
    ArduPlane, and a matched PX4 within 0.25."""
    pytest.importorskip("jsbsim")
    trace = fly_trial("px4", "new", bank_command(TURNS, PARAMS), 30.0, tc_scale=2.0)
    assert trace.diverged is None
    assert bank_prediction_error_deg(trace, PARAMS) < 0.7
    matched = fly_trial("px4", "new", bank_command(TURNS, PARAMS), 30.0)
    assert bank_prediction_error_deg(matched, PARAMS) < 0.25
