"""Telemetry an ArduPlane ground station expects beyond position and attitude.

* LOCAL_POSITION_NED (at ``TELEM_HZ``, ArduPilot's position stream): the vehicle relative to
  home, x north, y east, z down (m), and its velocity (m/s). Dronekit's
  ``location.local_frame`` and MAVSDK's ``position_velocity_ned`` come from it.
* SYSTEM_TIME (at ``STATUS_HZ``): ``time_boot_ms`` is simulation time; ``time_unix_usec`` is
  0, "not known" (the firmware runs on simulation time, and in lockstep that is no clock).
* The battery in SYS_STATUS, simulated: a 3S pack of :data:`CAPACITY_MAH` drawn at
  :data:`CRUISE_A` since boot (simulation time), its voltage falling linearly from
  :data:`FULL_V` to :data:`EMPTY_V` with the charge used, its current the throttle's
  (:data:`IDLE_A` plus :data:`FULL_THROTTLE_A` at full throttle). A station then shows volts
  and a percentage, not the MAVLink "unknown" (UINT16_MAX) that dronekit reads as 65.535 V.
* EKF_STATUS_REPORT (ArduPilot's dialect, at ``STATUS_HZ``, in ArduPilot's EXTRA3 stream):
  the estimate's flags as a healthy EKF reports them in flight (attitude, velocities, relative
  and absolute position and their predictions; not constant-position mode), with small
  variances. The state is the simulation's truth, so the flags are true. Dronekit's
  ``ekf_ok`` and ``is_armable`` and MAVProxy's EKF indicator read them.
* WIND (ArduPilot's dialect, at ``STATUS_HZ``, in ArduPlane's EXTRA3 stream) when the host
  tells the firmware the wind (the SITL: the world's steady wind; an autopilot would send its
  estimate): the direction it comes from, as ArduPilot's ``GCS_MAVLINK::send_wind``
  (libraries/GCS_MAVLink/GCS_Common.cpp) computes it from a NED wind vector, and its speed.
  Dronekit's ``vehicle.wind`` reads it.
"""

from __future__ import annotations

import math

from follower_firmware.link import mavlink
from follower_firmware.params import Home

FULL_V = 12.6
EMPTY_V = 10.5
CAPACITY_MAH = 5000.0
CRUISE_A = 8.0
"""the mean current the charge used is drawn at"""
IDLE_A = 1.0
FULL_THROTTLE_A = 25.0


def _ms(now_s: float) -> int:
    return int(now_s * 1000) & 0xFFFFFFFF


def local_position_ned(now_s: float, x_m: float, y_m: float, rel_alt_m: float,
                       v_north_mps: float, v_east_mps: float, climb_mps: float
                       ) -> mavlink.MAVLink_message:
    """LOCAL_POSITION_NED of a vehicle at world (x east, y north), ``rel_alt_m`` above home."""
    return mavlink.MAVLink_local_position_ned_message(
        time_boot_ms=_ms(now_s), x=y_m, y=x_m, z=-rel_alt_m, vx=v_north_mps, vy=v_east_mps,
        vz=-climb_mps)


EKF_HEALTHY_FLAGS = (mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_HORIZ | mavlink.EKF_VELOCITY_VERT
                     | mavlink.EKF_POS_HORIZ_REL | mavlink.EKF_POS_HORIZ_ABS
                     | mavlink.EKF_POS_VERT_ABS | mavlink.EKF_PRED_POS_HORIZ_REL
                     | mavlink.EKF_PRED_POS_HORIZ_ABS)
EKF_VARIANCE = 0.1
"""each innovation test ratio reported: well inside ArduPilot's pass mark of 1"""


def ekf_status_report() -> mavlink.MAVLink_message:
    """EKF_STATUS_REPORT of an estimate that is the simulation's truth."""
    return mavlink.MAVLink_ekf_status_report_message(
        flags=EKF_HEALTHY_FLAGS, velocity_variance=EKF_VARIANCE,
        pos_horiz_variance=EKF_VARIANCE, pos_vert_variance=EKF_VARIANCE,
        compass_variance=EKF_VARIANCE, terrain_alt_variance=0.0, airspeed_variance=EKF_VARIANCE)


def system_time(now_s: float) -> mavlink.MAVLink_message:
    """SYSTEM_TIME: boot time from simulation time, Unix time not known (0)."""
    return mavlink.MAVLink_system_time_message(time_unix_usec=0, time_boot_ms=_ms(now_s))


def battery(now_s: float, throttle: float) -> tuple[int, int, int]:
    """(voltage mV, current cA, remaining %) of the simulated pack ``now_s`` after boot."""
    used = min(1.0, max(0.0, now_s) * CRUISE_A / 3.6 / CAPACITY_MAH)
    volts = FULL_V - (FULL_V - EMPTY_V) * used
    amps = IDLE_A + FULL_THROTTLE_A * min(1.0, max(0.0, throttle))
    return round(volts * 1000), round(amps * 100), int(math.floor(100 * (1 - used)))


def home_relative(home: Home, alt_msl_m: float) -> float:
    """Height above home of an altitude above mean sea level."""
    return alt_msl_m - home.alt_m


def wind(wind_xy_mps: tuple[float, float]) -> mavlink.MAVLink_message:
    """WIND of a steady wind blowing towards (x east, y north) at that speed (m/s)."""
    east, north = wind_xy_mps
    # the direction it comes from, degrees from north, in (-180, 180]
    return mavlink.MAVLink_wind_message(direction=math.degrees(math.atan2(-east, -north)),
                                        speed=math.hypot(east, north), speed_z=0.0)
