"""Measure the x8 airframe's envelope behind the surface loops .

    python tools/x8_envelope.py

Prints: the trim table (level flight held by the loops at each airspeed: throttle, angle of
attack, elevator), the stall speed (a slow deceleration at constant altitude until the
angle of attack passes the lift peak or the altitude can no longer be held), the roll-rate
response to a 20 deg/s step, the steady 35 deg turn, the acceleration at full throttle, and
the deceleration at idle throttle (level: drag alone slows it, the altitude is held).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from follower_firmware.surfaces import Reference
from swarm_sitl.backends.flight_test import alt_error_m, record, solo, step_metrics
from swarm_sitl.backends.jsbsim_fdm import JsbsimBackend

ALPHA_STALL_RAD = math.radians(12.0)
"""the lift peak of the x8's C_L table"""


def fly_to(speed_mps: float) -> JsbsimBackend:
    """An x8 started at 15 m/s, brought to ``speed_mps`` at 0.5 m/s^2 (the loops' way)."""
    b = solo(15.0)
    b.loops.limits = dataclasses.replace(b.loops.limits, v_min_mps=min(speed_mps, 10.0))
    record(b, 3.0)
    a_v = math.copysign(0.5, speed_mps - 15.0)
    record(b, abs(speed_mps - 15.0) / 0.5, command=(a_v, 0.0))
    return b


def trim_table() -> None:
    """Level flight at each airspeed, averaged over the last 5 s of 25 s held."""
    print("trim (level, wings level, loops holding speed and altitude)")
    print("  V m/s  throttle  alpha deg  elevator  alt err m")
    for speed in (9.5, 10.0, 11.0, 12.0, 13.0, 15.0, 18.0, 21.0, 25.0):
        b = fly_to(speed)
        tr = record(b, 25.0)
        last = tr["t_s"] >= 20.0
        print(f"  {speed:5.1f}  {tr['throttle'][last].mean():8.3f}  "
              f"{math.degrees(tr['alpha_rad'][last].mean()):9.2f}  "
              f"{tr['elevator'][last].mean():8.3f}  {alt_error_m(b):9.2f}")


def stall_speed() -> None:
    """Decelerate at 0.25 m/s^2 below the loops' v_min, altitude held, until it stalls."""
    b = fly_to(12.0)
    b.loops.limits = dataclasses.replace(b.loops.limits, v_min_mps=1.0)
    tr = record(b, 30.0, command=(-0.25, 0.0))
    stalled = (tr["alpha_rad"] > ALPHA_STALL_RAD) | (tr["alt_m"] - b.alt_ref_m < -2.0)
    i = int(np.argmax(stalled)) if stalled.any() else len(stalled) - 1
    print(f"stall: alpha {math.degrees(tr['alpha_rad'][i]):.1f} deg / alt error "
          f"{tr['alt_m'][i] - b.alt_ref_m:+.1f} m at airspeed {tr['airspeed_mps'][i]:.2f} m/s "
          f"(decelerating 0.25 m/s^2 from 12 m/s)")


def roll_rate() -> None:
    """A 20 deg/s roll-rate step from wings level at 15 m/s; then the 35 deg turn."""
    b = solo(15.0)
    step = math.radians(20.0)

    def hook(backend: JsbsimBackend, t_s: float) -> None:
        if abs(t_s - 1.0) < 1e-9:
            backend.loops.ref = Reference(15.0, step)

    tr = record(b, 2.6, hook=hook)
    window = tr["t_s"] <= 2.5  # the bank limit (35 deg) stops the roll at 2.75 s
    m = step_metrics(tr["t_s"][window], tr["phidot_radps"][window], 1.0, 0.0, step)
    print(f"roll rate step 0 -> 20 deg/s at 15 m/s: rise {m.rise_s:.3f} s, overshoot "
          f"{100 * m.overshoot:.1f} %, error {math.degrees(m.steady_error):.2f} deg/s, "
          f"peak aileron {np.abs(tr['aileron']).max():.2f}")
    turn = record(b, 20.0)
    last = turn["t_s"] >= 15.0
    print(f"35 deg turn: bank {math.degrees(turn['phi_rad'][last].mean()):.1f} deg, alt error "
          f"{alt_error_m(b):+.2f} m, sideslip {math.degrees(turn['beta_rad'][last].mean()):+.2f}"
          f" deg, throttle {turn['throttle'][last].mean():.2f}, airspeed "
          f"{turn['airspeed_mps'][last].mean():.2f} m/s")
    b = solo(15.0)
    b.loops.gains = b.loops.gains.__class__(**{**b.loops.gains.__dict__,
                                               "roll_ff_per_radps": 10.0})
    b.loops.ref = Reference(15.0, math.radians(200.0))
    b.loops.limits = dataclasses.replace(b.loops.limits, w_max_radps=4.0, phi_max_rad=1.3)
    full = record(b, 0.6)
    print(f"roll rate at full aileron, 15 m/s: {math.degrees(full['phidot_radps'].max()):.0f} "
          "deg/s")


def acceleration() -> None:
    """Full throttle from level flight at 15 m/s: dV/dt over the first second."""
    for bank_deg in (0.0, 35.0):
        b = solo(15.0)
        record(b, 5.0)  # past the start's throttle ramp
        if bank_deg:
            b.loops.ref = Reference(15.0, math.radians(20.0))
            record(b, 1.75)
            b.loops.ref = Reference(15.0, 0.0)
            record(b, 8.0)
        b.loops.ref = Reference(25.0, 0.0)
        v0 = b.truth[4]
        tr = record(b, 1.0)
        print(f"acceleration at full throttle from {v0:.1f} m/s, bank {bank_deg:.0f} deg: "
              f"{tr['airspeed_mps'][-1] - v0:.2f} m/s^2 (throttle {tr['throttle'].mean():.2f})")


def deceleration() -> None:
    """The scenario's hardest slow-down, a_v = -1.5 m/s^2, from level flight at 15, 18 and
    21 m/s: the throttle goes to idle at once, and dV/dt over 4 s is what drag alone gives."""
    for speed in (15.0, 18.0, 21.0):
        b = fly_to(speed) if speed != 15.0 else solo(15.0)
        record(b, 5.0)  # settled (and past the start's throttle ramp)
        v0 = b.truth[4]
        tr = record(b, 4.0, command=(-1.5, 0.0))
        print(f"deceleration at a_v -1.5 from {v0:.1f} m/s: "
              f"{(v0 - tr['airspeed_mps'][-1]) / 4.0:.2f} m/s^2 over 4 s (throttle "
              f"{tr['throttle'].mean():.2f}, alt error at the end {alt_error_m(b):+.1f} m)")


if __name__ == "__main__":
    trim_table()
    stall_speed()
    roll_rate()
    acceleration()
    deceleration()
