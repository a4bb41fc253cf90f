"""The firmware's parameter set, its home position, and the PARAM protocol's name table.

:class:`FirmwareParams` is frozen and checked at construction; ``PARAM_SET`` from a ground
station builds a new one with :meth:`FirmwareParams.with_param` (checked the same way), so a
rejected value never takes effect. Each field has a MAVLink parameter id (at most 16
characters) in :data:`PARAM_IDS`; all are sent as ``MAV_PARAM_TYPE_REAL32``.

Every writable parameter changes what its name says at once. Three are facts about the
swarm that the firmware reports but cannot change, so a write is refused with the reason
(:data:`READ_ONLY`): ``D_COM_M`` (the radio's range is a property of the radio: the SITL's
radio medium enforces the scenario's ``comm.d_com_m``), ``PHI_MAX_RAD`` (the airframe's
bank limit, the scenario's ``model.phi_max_deg``; here it bounds ``LOIT_BANK_RAD``) and
``ALT_REL_M`` (the flight altitude, set at start: the planar model has no climb, and the
JSBSim backend's altitude hold is its own configuration).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from follower_firmware.kinematics import FlightLimits

SR_FIELDS = ("sr0_ext_stat_hz", "sr0_position_hz", "sr0_extra1_hz", "sr0_extra2_hz",
             "sr0_extra3_hz")
"""the stream-rate parameters' fields (ArduPilot's SR0_* of the streams the firmware sends)"""
NBR_TIMEOUT_STEPS = 1.5
"""decision steps after which a silent neighbour is forgotten (:meth:`FirmwareParams.for_swarm`)"""
EARTH_RADIUS_M = 6378137.0
"""WGS-84 equatorial radius, used by the flat-earth mapping in :class:`Home`"""


@dataclass(frozen=True)
class Home:
    """Geodetic origin of the local frame (x east, y north, metres).

    Flat-earth mapping: ``lat = lat0 + degrees(y / R)``,
    ``lon = lon0 + degrees(x / (R cos(lat0)))`` with R = :data:`EARTH_RADIUS_M`; altitude is
    ``alt_m`` (AMSL of the local frame's ground) plus the flight altitude ``ALT_REL_M``.
    The default is ArduPilot's SITL site (CMAC, Canberra).
    """

    lat_deg: float = -35.363261
    lon_deg: float = 149.165230
    alt_m: float = 584.0

    def __post_init__(self) -> None:
        if not -85.0 <= self.lat_deg <= 85.0:
            raise ValueError(f"home lat_deg must be within ±85 (flat-earth), got {self.lat_deg}")
        if not -180.0 <= self.lon_deg <= 180.0:
            raise ValueError(f"home lon_deg must be within ±180, got {self.lon_deg}")
        if not math.isfinite(self.alt_m):
            raise ValueError(f"home alt_m must be finite, got {self.alt_m}")

    def to_geodetic(self, x_m: float, y_m: float) -> tuple[float, float]:
        """(lat_deg, lon_deg) of local (x east, y north)."""
        lat = self.lat_deg + math.degrees(y_m / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(x_m / (EARTH_RADIUS_M * math.cos(
            math.radians(self.lat_deg))))
        return lat, lon

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(x_m east, y_m north) of a geodetic position; inverse of :meth:`to_geodetic`."""
        y = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        x = math.radians(lon_deg - self.lon_deg) * EARTH_RADIUS_M * math.cos(
            math.radians(self.lat_deg))
        return x, y


@dataclass(frozen=True)
class FirmwareParams:
    """Every tunable of the firmware; times are simulation seconds."""

    fs_short_s: float = 1.5
    """no valid setpoint this long after the last one: FBWB (wings level, cruise speed); a
    follower that has never had one enters no failsafe (``follower_firmware.failsafe``)"""
    fs_long_s: float = 5.0
    """no valid setpoint this long after the last one: CIRCLE (constant bank)"""
    d_com_m: float = 30.0
    """radio range the swarm is configured for (read-only: the radio medium enforces it)"""
    telem_hz: float = 4.0
    """GLOBAL_POSITION_INT, ATTITUDE, VFR_HUD, LOCAL_POSITION_NED rate; 0 disables them; at
    most 1 / steer_floor_s"""
    status_hz: float = 1.0
    """SYS_STATUS and GPS_RAW_INT rate; 0 disables them (HEARTBEAT stays at 1 Hz)"""
    uplink_period_s: float = 0.5
    """own-state uplink period: the decision step"""
    nbr_timeout_s: float = 1.5
    """neighbours and routes not heard for this long are forgotten"""
    # The swarm's flight limits the firmware clips setpoints to, each its own MAVLink
    # parameter (a ground station reads and sets them one by one); the values are a
    # FlightLimits' (:meth:`for_swarm`), the defaults the default one's.
    a_v_max_mps2: float = FlightLimits.a_v_max_mps2
    alpha_phi_max_radps2: float = FlightLimits.alpha_phi_max_radps2
    w_max_radps: float = FlightLimits.w_max_radps
    phi_max_rad: float = FlightLimits.phi_max_rad
    v_cruise_mps: float = 15.0
    loiter_bank_rad: float = math.radians(20.0)
    k_rate_hz: float = 4.0
    """inner loop: roll-rate error to roll acceleration gain (1/s)"""
    k_bank_hz: float = 1.0
    """failsafe: bank error to roll-rate target gain (1/s)"""
    k_speed_hz: float = 0.5
    """failsafe: speed error to acceleration gain (1/s)"""
    sp_reject_factor: float = 10.0
    """setpoint values beyond this many times their limit are rejected, not clipped"""
    steer_floor_s: float = 0.1
    """setpoint steering never aims to reach its targets sooner than this: the inner loop's
    step (SITL: the physics substep), so its last step does not overshoot"""
    alt_rel_m: float = 100.0
    """flight altitude above home (read-only: the model is planar)"""
    # ArduPilot's stream-rate parameters for the ground-station link (SR0_*, Hz), each the
    # rate of the messages of its stream group (follower_firmware.gcs.SR_STREAMS); -1 (not
    # an ArduPilot value) leaves the group at TELEM_HZ / STATUS_HZ, 0 stops it.
    sr0_ext_stat_hz: float = -1.0
    sr0_position_hz: float = -1.0
    sr0_extra1_hz: float = -1.0
    sr0_extra2_hz: float = -1.0
    sr0_extra3_hz: float = -1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not math.isfinite(value):
                raise ValueError(f"param {f.name} must be finite, got {value}")
        positive = ("fs_short_s", "uplink_period_s", "nbr_timeout_s", "a_v_max_mps2",
                    "alpha_phi_max_radps2", "w_max_radps", "phi_max_rad", "v_cruise_mps",
                    "k_rate_hz", "k_bank_hz", "k_speed_hz", "d_com_m", "steer_floor_s")
        for name in positive:
            if getattr(self, name) <= 0:
                raise ValueError(f"param {name} must be > 0, got {getattr(self, name)}")
        if self.fs_long_s <= self.fs_short_s:
            raise ValueError(f"param fs_long_s ({self.fs_long_s}) must exceed fs_short_s "
                             f"({self.fs_short_s}): loiter follows wings-level")
        if self.telem_hz < 0 or self.status_hz < 0:
            raise ValueError("params telem_hz and status_hz must be >= 0 (0 disables)")
        # Telemetry is built on the firmware's update, which runs every steer_floor_s (the
        # physics substep): a faster rate could be set but never sent.
        most_hz = 1.0 / self.steer_floor_s
        for name in ("telem_hz", "status_hz", *SR_FIELDS):
            if getattr(self, name) > most_hz * (1 + 1e-9):
                raise ValueError(f"param {name} must be at most {most_hz:g} Hz (the firmware "
                                 f"runs every {self.steer_floor_s:g} s), got "
                                 f"{getattr(self, name):g}")
        for name in SR_FIELDS:
            if getattr(self, name) < 0 and getattr(self, name) != -1:
                raise ValueError(f"param {name} must be -1 (TELEM_HZ / STATUS_HZ) or 0 to "
                                 f"{most_hz:g} Hz, got {getattr(self, name):g}")
        if not 0 <= self.loiter_bank_rad < self.phi_max_rad:
            raise ValueError(f"param loiter_bank_rad must be in [0, phi_max_rad="
                             f"{self.phi_max_rad:.3f}), got {self.loiter_bank_rad}")
        if self.sp_reject_factor < 1:
            raise ValueError(f"param sp_reject_factor must be >= 1, got {self.sp_reject_factor}")

    @classmethod
    def for_swarm(cls, *, limits: FlightLimits, d_com_m: float, dt_s: float,
                  v_cruise_mps: float, substep_s: float) -> FirmwareParams:
        """The parameters a swarm's limits, range and decision step imply.

        Every node transmits at least once per decision step (its uplink), so a neighbour
        silent for :data:`NBR_TIMEOUT_STEPS` steps has left range: forgetting it then, rather
        than after the default 1.5 s, re-routes a follower that left its parent's range one
        step later instead of three (which would trip its setpoint failsafe). The env's
        protocol tables re-route in the same step; this lag is the one protocol difference.
        Setpoint steering's floor is the physics substep ``substep_s``, as the env's.
        """
        return cls(d_com_m=d_com_m, uplink_period_s=dt_s, a_v_max_mps2=limits.a_v_max_mps2,
                   alpha_phi_max_radps2=limits.alpha_phi_max_radps2,
                   w_max_radps=limits.w_max_radps, phi_max_rad=limits.phi_max_rad,
                   v_cruise_mps=v_cruise_mps,
                   nbr_timeout_s=NBR_TIMEOUT_STEPS * dt_s, steer_floor_s=substep_s)

    def with_param(self, param_id: str, value: float) -> FirmwareParams:
        """A copy with the parameter named ``param_id`` set; ValueError if unknown or invalid."""
        name = FIELD_OF.get(param_id)
        if name is None:
            raise ValueError(f"unknown parameter {param_id!r}")
        if param_id in READ_ONLY:
            raise ValueError(f"{param_id} is read-only: {READ_ONLY[param_id]}")
        return dataclasses.replace(self, **{name: float(value)})

    def value_of(self, param_id: str) -> float:
        """Current value of the parameter ``param_id``; KeyError if unknown."""
        return float(getattr(self, FIELD_OF[param_id]))


PARAM_IDS: dict[str, str] = {
    "fs_short_s": "FS_SHORT_S",
    "fs_long_s": "FS_LONG_S",
    "d_com_m": "D_COM_M",
    "telem_hz": "TELEM_HZ",
    "status_hz": "STATUS_HZ",
    "uplink_period_s": "UPLINK_PERIOD_S",
    "nbr_timeout_s": "NBR_TIMEOUT_S",
    "a_v_max_mps2": "AV_MAX_MPS2",
    "alpha_phi_max_radps2": "ALPHA_MAX_RADS2",
    "w_max_radps": "W_MAX_RADPS",
    "phi_max_rad": "PHI_MAX_RAD",
    "v_cruise_mps": "V_CRUISE_MPS",
    "loiter_bank_rad": "LOIT_BANK_RAD",
    "k_rate_hz": "K_RATE_HZ",
    "k_bank_hz": "K_BANK_HZ",
    "k_speed_hz": "K_SPEED_HZ",
    "sp_reject_factor": "SP_REJECT_K",
    "steer_floor_s": "STEER_FLOOR_S",
    "alt_rel_m": "ALT_REL_M",
    "sr0_ext_stat_hz": "SR0_EXT_STAT",
    "sr0_position_hz": "SR0_POSITION",
    "sr0_extra1_hz": "SR0_EXTRA1",
    "sr0_extra2_hz": "SR0_EXTRA2",
    "sr0_extra3_hz": "SR0_EXTRA3",
}
"""dataclass field -> MAVLink param id, in PARAM_VALUE index order"""
FIELD_OF: dict[str, str] = {pid: name for name, pid in PARAM_IDS.items()}
PARAM_ORDER: tuple[str, ...] = tuple(PARAM_IDS.values())
READ_ONLY: dict[str, str] = {
    "D_COM_M": "the radio's range is the scenario's comm.d_com_m, which the radio enforces",
    "PHI_MAX_RAD": "the airframe's bank limit is the scenario's model.phi_max_deg",
    "ALT_REL_M": "the flight altitude is set at start (the planar model does not climb)",
}
"""parameters a ground station can read but not write, with the reason a write is refused"""
