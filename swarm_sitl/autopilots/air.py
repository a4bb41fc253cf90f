"""The personalities on an airframe with height (JSBSim): what they fly there, to surfaces.

On the planar model a personality's loops end in the backend's ``(a_v, alpha_phi)``. On an
airframe that has pitch and height, each loop step a personality says instead what its
attitude controllers demand, an :class:`AirDemand`, and :class:`ServoLoops` (the
airframe's tuned servo gains, :class:`~follower_firmware.surfaces.SurfaceGains`, as an
autopilot's rate-controller gains are tuned per airframe) fly it on the surfaces at the
FDM's rate:

* roll rate -> aileron (feed-forward and PI on the rate error);
* pitch attitude -> elevator (PI on the pitch error, damping of the pitch rate beyond the
  demanded body pitch rate, so a turn's nose-up rate is not fought);
* body yaw rate -> rudder (held at the demanded one);
* throttle -> motor, as demanded.

Where the demand comes from is each autopilot's: ArduPlane's roll and pitch controllers
on ``nav_roll`` / ``nav_pitch`` and TECS (:class:`Tecs`) or a forced throttle; PX4's rate
controller on the body rates it receives (``swarm_sitl.autopilots.px4``).

:class:`Tecs` is a simple total-energy controller in the manner of ArduPilot's
``libraries/AP_TECS/AP_TECS.cpp`` (written here from its structure, not its code): the
throttle controls the total specific energy ``g h + v^2 / 2``, the pitch the balance
``g h - v^2 / 2`` (``TECS_SPDWEIGHT`` 1), each on its error over ``TECS_TIME_CONST`` plus a
damping of its rate error and an integrator (``TECS_INTEG_GAIN``); the throttle's gain
spreads its authority over the energy rates between ``TECS_SINK_MIN`` and ``TECS_CLMB_MAX``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from follower_firmware.surfaces import AirState, SurfaceGains, Surfaces, aileron
from follower_firmware.swarm import G_MPS2


class AirDemand(NamedTuple):
    """What an autopilot's attitude controllers ask of the airframe for one loop step."""

    roll_rate_radps: float
    pitch_rad: float
    """pitch attitude target"""
    pitch_rate_radps: float
    """the body pitch rate the target moves with (a turn's nose-up rate): not damped"""
    yaw_rate_radps: float
    throttle: float
    """motor command in [0, 1]"""


def _clip(value: float, lo: float, hi: float) -> float:
    return min(max(value, lo), hi)


def turn_rates(air: AirState) -> tuple[float, float]:
    """Body (pitch, yaw) rates of a level coordinated turn at the measured bank."""
    v = max(air.airspeed_mps, 1.0)
    return (G_MPS2 * math.sin(air.phi_rad) * math.tan(air.phi_rad) / v,
            G_MPS2 * math.sin(air.phi_rad) / v)


class ServoLoops:
    """The demand flown on the surfaces (module doc), one FDM step at a time."""

    def __init__(self, gains: SurfaceGains | None = None) -> None:
        self.gains = gains if gains is not None else SurfaceGains()
        self._i_roll = 0.0
        self._i_pitch = 0.0

    def step(self, demand: AirDemand, air: AirState, dt_s: float) -> Surfaces:
        """The surface commands for ``demand`` now."""
        g = self.gains
        ail, self._i_roll = aileron(demand.roll_rate_radps, air, self._i_roll, dt_s, g)
        err = demand.pitch_rad - air.theta_rad
        # Nose-down elevator is positive: a pitch deficit needs negative elevator.
        raw = -(g.elevator_kp_per_rad * err + self._i_pitch) \
            + g.elevator_kd_per_radps * (air.q_radps - demand.pitch_rate_radps)
        elev = _clip(raw, -1.0, 1.0)
        if elev == raw or err * (raw - elev) > 0:
            self._i_pitch += g.elevator_ki_per_rad_s * err * dt_s
        rud = _clip(-g.rudder_kr_per_radps * (air.r_radps - demand.yaw_rate_radps), -1.0, 1.0)
        return Surfaces(ail, elev, rud, _clip(demand.throttle, 0.0, 1.0))


@dataclass(frozen=True)
class TecsParams:
    """ArduPlane's TECS and limits, at their default values (``AP_TECS.cpp``'s parameter
    table; ``ArduPlane/Parameters.cpp``), but for the cruise throttle."""

    time_const_s: float = 5.0
    """TECS_TIME_CONST"""
    thr_damp: float = 0.5
    """TECS_THR_DAMP"""
    ptch_damp: float = 0.3
    """TECS_PTCH_DAMP"""
    integ_gain: float = 0.3
    """TECS_INTEG_GAIN (per second)"""
    clmb_max_mps: float = 5.0
    """TECS_CLMB_MAX"""
    sink_min_mps: float = 2.0
    """TECS_SINK_MIN"""
    sink_max_mps: float = 5.0
    """TECS_SINK_MAX"""
    pitch_max_rad: float = math.radians(20.0)
    """PTCH_LIM_MAX_DEG"""
    pitch_min_rad: float = math.radians(-25.0)
    """PTCH_LIM_MIN_DEG"""
    trim_throttle: float = SurfaceGains().throttle_trim
    """TRIM_THROTTLE: an airframe's own (the default 45 % is a guess a user replaces with
    the cruise throttle of the plane; here the x8's)"""


class TecsOutput(NamedTuple):
    """TECS's pitch and throttle demands."""

    pitch_rad: float
    throttle: float


class Tecs:
    """The simple total-energy controller of the module doc, toward a height and speed."""

    def __init__(self, params: TecsParams | None = None) -> None:
        self.p = params if params is not None else TecsParams()
        self._i_thr: float | None = None
        self._i_pitch: float | None = None
        self._last_speed: float | None = None
        self._vdot = 0.0

    def reset(self) -> None:
        """Start over (the integrators re-initialise at the next update)."""
        self._i_thr = self._i_pitch = self._last_speed = None

    def update(self, h_dem_m: float, v_dem_mps: float, air: AirState, dt_s: float
               ) -> TecsOutput:
        """Pitch and throttle demands for one loop step of ``dt_s``."""
        p = self.p
        g, v, tc = G_MPS2, max(air.airspeed_mps, 1.0), p.time_const_s
        if self._last_speed is not None:  # airspeed rate, lightly filtered
            self._vdot += (((v - self._last_speed) / dt_s) - self._vdot) * min(1.0, dt_s / 0.2)
        self._last_speed = v
        if self._i_thr is None or self._i_pitch is None:
            # taken over in flight: start from the throttle and angle of attack flown now
            self._i_thr = 0.0
            self._i_pitch = air.theta_rad - math.asin(_clip(air.climb_mps / v, -1.0, 1.0))
        h_err = h_dem_m - air.alt_m
        # the rates the errors are closed at: height within the climb and sink limits
        hdot_dem = _clip(h_err / tc, -p.sink_max_mps, p.clmb_max_mps)
        vdot_dem = (v_dem_mps - v) / tc
        spe_err, ske_err = g * h_err, 0.5 * (v_dem_mps ** 2 - v ** 2)
        spedot_err = g * (hdot_dem - air.climb_mps)
        skedot_err = v * (vdot_dem - self._vdot)
        # throttle: total energy
        ste_range = g * (p.clmb_max_mps + p.sink_min_mps)
        k_thr = 1.0 / (tc * ste_range)
        ste_err = spe_err + ske_err
        raw_thr = p.trim_throttle + self._i_thr \
            + k_thr * (ste_err + p.thr_damp * tc * (spedot_err + skedot_err))
        thr = _clip(raw_thr, 0.0, 1.0)
        if thr == raw_thr or ste_err * (raw_thr - thr) < 0:
            self._i_thr += p.integ_gain * k_thr * ste_err * dt_s
        # pitch: energy balance, as a flight-path angle plus the angle of attack (integrator)
        k_pitch = 1.0 / (g * v)
        seb_err = spe_err - ske_err
        seb_rate = seb_err / tc + p.ptch_damp * (spedot_err - skedot_err)
        raw_pitch = k_pitch * seb_rate + self._i_pitch
        pitch = _clip(raw_pitch, p.pitch_min_rad, p.pitch_max_rad)
        if pitch == raw_pitch or seb_err * (raw_pitch - pitch) < 0:
            self._i_pitch += p.integ_gain * k_pitch * seb_err / tc * dt_s
        return TecsOutput(pitch, thr)
