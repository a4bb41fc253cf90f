"""The firmware's surface loops: pure parts, and step responses flown on the x8 in JSBSim.

Figures at the defaults (``SurfaceGains()``, x8 at 15 m/s, 120 Hz), rise 10-90 %:
roll rate 0 -> 20 deg/s: rise 0.09 s, overshoot 12 %, error 0.4 deg/s (mean of the last s);
airspeed 15 -> 17 m/s: rise 2.3 s, overshoot 6 %, error 0.02 m/s after 15 s;
altitude +5 m: rise 3.7 s, overshoot 0 %, error 0.07 m after 15 s;
turn entry (20 deg/s roll into 35 deg), body yaw rate to the coordinated 21.7 deg/s: rise
1.47 s (the roll takes 1.75 s), overshoot 5 %, error 1.2 deg/s, steady sideslip 2.6 deg.
The bounds below leave margin over these.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from follower_firmware.kinematics import FlightLimits
from follower_firmware.surfaces import (
    G_MPS2,
    AirState,
    Reference,
    SurfaceGains,
    advance_reference,
    roll_rate_target,
)

LIMITS = FlightLimits(v_min_mps=10.0, v_max_mps=25.0, phi_max_rad=math.radians(35.0),
                      w_max_radps=math.radians(20.0))


def test_reference_integrates_and_saturates_like_the_kinematic_model() -> None:
    ref = Reference(15.0, 0.0)
    ref = advance_reference(ref, (1.5, 0.5), 0.0, 0.5, LIMITS)
    assert ref == pytest.approx(Reference(15.75, 0.25))
    ref = advance_reference(ref, (1.5, 0.5), 0.0, 10.0, LIMITS)
    assert ref == pytest.approx(Reference(25.0, LIMITS.w_max_radps))
    # at the bank limit, a rate pushing further stops; one back is kept
    assert advance_reference(ref, (0.0, 0.0), LIMITS.phi_max_rad, 0.01, LIMITS).w_radps == 0.0
    back = advance_reference(Reference(15.0, -0.2), (0.0, 0.0), LIMITS.phi_max_rad, 0.01,
                             LIMITS)
    assert back.w_radps == pytest.approx(-0.2)


def test_beyond_the_bank_limit_the_target_rolls_back() -> None:
    g = SurfaceGains()
    over = LIMITS.phi_max_rad + 0.1
    assert roll_rate_target(Reference(15.0, 0.3), over, LIMITS, g) == pytest.approx(-0.2)
    assert roll_rate_target(Reference(15.0, 0.3), 0.1, LIMITS, g) == 0.3


@pytest.mark.parametrize("field,value", [("roll_kp_per_radps", -1.0), ("ff_speed_mps", 0.0),
                                         ("throttle_trim", 1.5), ("rudder_k_per_rad", math.nan)])
def test_gains_out_of_domain_are_refused(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=field):
        SurfaceGains(**{field: value})


def test_air_state_fields_are_the_loops_inputs() -> None:
    assert AirState._fields == ("phi_rad", "theta_rad", "phidot_radps", "q_radps", "r_radps",
                                "beta_rad", "airspeed_mps", "alt_m", "climb_mps")


# --------------------------------------------------------------- step responses in JSBSim
def _settled():
    pytest.importorskip("jsbsim")
    from swarm_sitl.backends.flight_test import record, solo

    backend = solo(15.0)
    record(backend, 8.0)  # past the start's throttle ramp and the untrimmed transient
    return backend


def _step(backend, seconds, signal, apply, y0, y1):
    from swarm_sitl.backends.flight_test import record, step_metrics

    def hook(b, t_s: float) -> None:
        if abs(t_s - 1.0) < 1e-9:
            apply(b)

    tr = record(backend, seconds, hook=hook)
    return step_metrics(tr["t_s"], tr[signal], 1.0, y0, y1)


def test_roll_rate_step_to_aileron() -> None:
    b = _settled()
    step = math.radians(20.0)
    # 1.5 s after the step: the 35 deg bank limit ends the roll after 1.75 s
    m = _step(b, 2.5, "phidot_radps", lambda b: setattr(b.loops, "ref", Reference(15.0, step)),
              0.0, step)
    assert m.rise_s < 0.2
    assert m.overshoot < 0.2
    assert m.steady_error < math.radians(1.5)


def test_airspeed_step_to_throttle() -> None:
    b = _settled()
    m = _step(b, 16.0, "airspeed_mps", lambda b: setattr(b.loops, "ref", Reference(17.0, 0.0)),
              15.0, 17.0)
    assert m.rise_s < 3.5
    assert m.overshoot < 0.15
    assert m.steady_error < 0.1


def test_altitude_step_to_elevator() -> None:
    b = _settled()
    h0 = b.alt_ref_m
    m = _step(b, 16.0, "alt_m", lambda b: setattr(b.loops, "alt_ref_m", h0 + 5.0), h0, h0 + 5.0)
    assert m.rise_s < 5.0
    assert m.overshoot < 0.1
    assert m.steady_error < 0.3


def test_turn_entry_yaw_rate_to_rudder() -> None:
    """The coordination loop's job: a 20 deg/s roll into the 35 deg bank (1.75 s) must
    bring the body yaw rate to the coordinated turn's, g sin(phi) / V."""
    pytest.importorskip("jsbsim")
    from swarm_sitl.backends.flight_test import record, step_metrics

    b = _settled()

    def hook(b, t_s: float) -> None:
        if abs(t_s - 1.0) < 1e-9:
            b.loops.ref = Reference(15.0, math.radians(20.0))

    tr = record(b, 8.0, hook=hook)
    last = tr["t_s"] >= 7.0
    coordinated = float(np.mean(G_MPS2 / tr["airspeed_mps"][last]
                                * np.sin(tr["phi_rad"][last])))
    m = step_metrics(tr["t_s"], tr["r_radps"], 1.0, 0.0, coordinated)
    assert m.rise_s < 2.0  # the roll itself takes 1.75 s
    assert m.overshoot < 0.1
    assert m.steady_error < 0.08 * coordinated
    assert np.abs(tr["beta_rad"][last]).max() < math.radians(3.0)
