"""Inner loops to control surfaces: the firmware's command flown on a real airframe.

The firmware's command ``(a_v_mps2, alpha_phi_radps2)`` (``follower_firmware.setpoint``) is
what the kinematic model integrates. On an airframe the same command drives a reference
model, the kinematic model's speed and roll-rate states (:class:`Reference`: speed and roll
rate integrate the command by the model's own
:func:`follower_firmware.kinematics.advance_rates` (its scalar twin,
:func:`~follower_firmware.kinematics.advance_rates_scalar`), saturating at the swarm's
:class:`~follower_firmware.kinematics.FlightLimits`, and roll rate stops at the bank limit),
and four loops make the airframe follow it, each a pure function of its inputs and
its integrator:

* roll rate -> aileron: feed-forward of the reference rate (scaled by 1/airspeed, as roll
  damping grows with airspeed) plus PI on the roll-rate error;
* commanded acceleration and airspeed -> throttle: trim plus feed-forward of the commanded
  acceleration plus PI on the airspeed error;
* altitude hold -> elevator: altitude error and climb rate to a pitch target (PI-D), pitch
  error (PI) and pitch rate to elevator;
* turn coordination -> rudder: the body yaw rate held at the coordinated turn's (the
  kinematic model's heading rate), with optional sideslip feedback (off by default).

Surface commands are normalised to [-1, 1] (throttle [0, 1]); positive aileron rolls right,
positive elevator pitches nose down, positive rudder yaws nose right.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import NamedTuple

from follower_firmware.kinematics import FlightLimits, advance_rates_scalar
from follower_firmware.swarm import G_MPS2


@dataclass(frozen=True)
class SurfaceGains:
    """Gains and limits of the surface loops (defaults tuned on the ``x8`` airframe)."""

    roll_ff_per_radps: float = 0.67
    """aileron per rad/s of reference roll rate at ``ff_speed_mps``"""
    roll_kp_per_radps: float = 0.3
    roll_ki_per_rad: float = 2.0
    ff_speed_mps: float = 15.0
    """airspeed at which the feed-forward gains hold as given"""
    throttle_trim: float = 0.2
    """throttle of level flight at ``ff_speed_mps``"""
    throttle_ff_per_mps2: float = 0.22
    throttle_kp_per_mps: float = 0.2
    throttle_ki_per_m: float = 0.04
    pitch_kp_per_m: float = 0.08
    """pitch target (rad) per metre of altitude error"""
    pitch_kd_per_mps: float = 0.06
    """pitch target (rad) per m/s of climb rate (damping)"""
    pitch_ki_per_m_s: float = 0.004
    pitch_max_rad: float = 0.3
    elevator_kp_per_rad: float = 3.0
    elevator_ki_per_rad_s: float = 2.0
    """integral of pitch error: the elevator trim changes with airspeed and bank"""
    elevator_kd_per_radps: float = 0.4
    rudder_k_per_rad: float = 0.0
    """rudder per rad of sideslip; 0: a sideslip loop turns the nose into every gust, a
    heading change the kinematic model (which only drifts) does not make, and the
    formation's links broke under the env's drift noise flown as gusts (the JSBSim gust runs)"""
    rudder_kr_per_radps: float = 2.0
    """rudder per rad/s of yaw rate off the coordinated turn's"""
    bank_protect_hz: float = 2.0
    """beyond the bank limit: roll-rate target per rad of excess bank, back toward it"""

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"surface gain {f.name} must be finite and >= 0, got {value}")
        for name in ("ff_speed_mps", "pitch_max_rad", "bank_protect_hz"):
            if getattr(self, name) <= 0:
                raise ValueError(f"surface gain {name} must be > 0, got {getattr(self, name)}")
        if self.throttle_trim > 1:
            raise ValueError(f"surface gain throttle_trim must be in [0, 1], got "
                             f"{self.throttle_trim}")


class AirState(NamedTuple):
    """What the loops measure (an autopilot's state estimate; the FDM's truth in SITL)."""

    phi_rad: float
    theta_rad: float
    phidot_radps: float
    q_radps: float
    r_radps: float
    beta_rad: float
    airspeed_mps: float
    alt_m: float
    climb_mps: float


class Surfaces(NamedTuple):
    """Normalised commands: aileron, elevator, rudder in [-1, 1], throttle in [0, 1]."""

    aileron: float
    elevator: float
    rudder: float
    throttle: float


class Reference(NamedTuple):
    """The kinematic model's speed and roll-rate states, driven by the firmware's command.

    Its speed is what a UAV on an airframe reports as its ``v`` and steers its setpoints'
    speed targets from (``swarm_sitl.backends.jsbsim_fdm.JsbsimBackend.reported``): the
    speed the throttle loop holds the airspeed to, as the kinematic model's state speed is;
    the measured airspeed, which swings with the gusts, goes to the ground station only.
    """

    speed_mps: float
    w_radps: float


class Integrators(NamedTuple):
    """The loops' integrator states."""

    roll: float = 0.0
    speed: float = 0.0
    alt: float = 0.0
    pitch: float = 0.0


def _clip(value: float, lo: float, hi: float) -> float:
    return min(max(value, lo), hi)


def advance_reference(ref: Reference, command: tuple[float, float], phi_rad: float,
                      dt_s: float, lim: FlightLimits) -> Reference:
    """One step of the reference: speed and roll rate integrate ``(a_v, alpha_phi)``.

    As in the kinematic model both saturate, and a roll rate pushing further into the bank
    limit is zeroed: here the airframe's measured roll ``phi_rad`` is at or past the limit
    (the model's integrated roll is clipped to it, so there the test is its roll before
    the clip).
    """
    speed, w = advance_rates_scalar(ref.speed_mps, ref.w_radps, command[0], command[1],
                                    dt_s, lim)
    if abs(phi_rad) >= lim.phi_max_rad and w * phi_rad > 0:
        return Reference(float(speed), 0.0)
    return Reference(float(speed), float(w))


def roll_rate_target(ref: Reference, phi_rad: float, lim: FlightLimits,
                     g: SurfaceGains) -> float:
    """The reference rate, or beyond the bank limit a rate back toward it."""
    excess = abs(phi_rad) - lim.phi_max_rad
    if excess > 0:
        return -math.copysign(g.bank_protect_hz * excess, phi_rad)
    return ref.w_radps


def aileron(rate_radps: float, air: AirState, integ: float, dt_s: float,
            g: SurfaceGains) -> tuple[float, float]:
    """Roll rate -> aileron: (command, new integrator)."""
    err = rate_radps - air.phidot_radps
    scale = g.ff_speed_mps / max(air.airspeed_mps, 1.0)
    raw = scale * (g.roll_ff_per_radps * rate_radps + g.roll_kp_per_radps * err) + integ
    out = _clip(raw, -1.0, 1.0)
    # Integrate only while unsaturated (or unwinding), so a saturated loop recovers at once.
    if out == raw or err * raw < 0:
        integ += g.roll_ki_per_rad * err * dt_s
    return out, integ


def throttle(speed_ref_mps: float, a_v_mps2: float, air: AirState, integ: float,
             dt_s: float, g: SurfaceGains) -> tuple[float, float]:
    """Commanded acceleration and airspeed -> throttle: (command, new integrator)."""
    err = speed_ref_mps - air.airspeed_mps
    raw = (g.throttle_trim + g.throttle_ff_per_mps2 * a_v_mps2 + g.throttle_kp_per_mps * err
           + integ)
    out = _clip(raw, 0.0, 1.0)
    if out == raw or err * (raw - out) < 0:
        integ += g.throttle_ki_per_m * err * dt_s
    return out, integ


def elevator(alt_ref_m: float, air: AirState, integ_alt: float, integ_pitch: float,
             dt_s: float, g: SurfaceGains) -> tuple[float, float, float]:
    """Altitude hold -> elevator: (command, new altitude and pitch integrators)."""
    err = alt_ref_m - air.alt_m
    raw_pitch = g.pitch_kp_per_m * err - g.pitch_kd_per_mps * air.climb_mps + integ_alt
    pitch = _clip(raw_pitch, -g.pitch_max_rad, g.pitch_max_rad)
    if pitch == raw_pitch:
        integ_alt += g.pitch_ki_per_m_s * err * dt_s
    pitch_err = pitch - air.theta_rad
    # Nose-down elevator is positive: a pitch deficit needs negative elevator.
    raw = -(g.elevator_kp_per_rad * pitch_err + integ_pitch) + g.elevator_kd_per_radps \
        * air.q_radps
    out = _clip(raw, -1.0, 1.0)
    if out == raw or pitch_err * (raw - out) > 0:
        integ_pitch += g.elevator_ki_per_rad_s * pitch_err * dt_s
    return out, integ_alt, integ_pitch


def rudder(r_offset_radps: float, air: AirState, g: SurfaceGains) -> float:
    """Turn coordination -> rudder: body yaw rate to the coordinated turn's, g sin(phi) / V
    (plus ``r_offset_radps``, 0 in flight), and sideslip toward zero."""
    coordinated_r = G_MPS2 / max(air.airspeed_mps, 1.0) * math.sin(air.phi_rad)
    out = g.rudder_k_per_rad * air.beta_rad - g.rudder_kr_per_radps * (
        air.r_radps - coordinated_r - r_offset_radps)
    return _clip(out, -1.0, 1.0)


class SurfaceLoops:
    """The four loops and the reference model, stepped at the airframe's rate."""

    def __init__(self, gains: SurfaceGains, limits: FlightLimits, ref: Reference,
                 alt_ref_m: float) -> None:
        self.gains = gains
        self.limits = limits
        self.ref = ref
        self.alt_ref_m = alt_ref_m
        self.r_offset_radps = 0.0
        """yaw rate beyond the coordinated turn's: 0 in flight; a step tests the loop"""
        self.integ = Integrators()

    def step(self, command: tuple[float, float], air: AirState, dt_s: float) -> Surfaces:
        """Advance the reference under ``command`` and return the surface commands."""
        self.ref = advance_reference(self.ref, command, air.phi_rad, dt_s, self.limits)
        return self.surfaces(command, air, dt_s)

    def surfaces(self, command: tuple[float, float], air: AirState, dt_s: float) -> Surfaces:
        """The surface commands that make the airframe follow the reference as it is now;
        the loops' integrators advance by ``dt_s``."""
        g = self.gains
        rate = roll_rate_target(self.ref, air.phi_rad, self.limits, g)
        ail, i_roll = aileron(rate, air, self.integ.roll, dt_s, g)
        thr, i_speed = throttle(self.ref.speed_mps, command[0], air, self.integ.speed, dt_s, g)
        elev, i_alt, i_pitch = elevator(self.alt_ref_m, air, self.integ.alt, self.integ.pitch,
                                        dt_s, g)
        self.integ = Integrators(i_roll, i_speed, i_alt, i_pitch)
        return Surfaces(ail, elev, rudder(self.r_offset_radps, air, g), thr)
