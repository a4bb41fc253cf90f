"""The ``jsbsim`` backend: one JSBSim ``FGFDMExec`` flying the ``x8`` airframe.

Airborne start, no trimmer: the FDM is initialised at the episode's position, heading, bank
and airspeed, ``alt_rel_m`` above home, with the x8's cruise angle of attack as pitch
(level flight), and the firmware's surface loops (``follower_firmware.surfaces``) fly it from
the first step; the throttle is ramped from 0 to full authority over ``spinup_s`` so an
untrimmed start does not kick. The scenario's mean wind enters the JSBSim atmosphere at the
start; from then on, each decision step's wind is the env's ``(eta_x, eta_y)``: the steady
wind plus the Dryden turbulence field (:mod:`swarm_sitl.model.turbulence`, drawn from the
env's stream as the kinematic backend draws it), written into the atmosphere's wind
(``atmosphere/wind-north-fps``, ``wind-east-fps``) and held for the step. JSBSim's own
random turbulence (``atmosphere/turb-type``) stays off, so both backends fly the same air.
The heading and roll noise ``(eta_psi, eta_phi)`` are not applied; the airframe's heading
and bank follow from its aerodynamics.

The planar state handed to the firmware and the judge is read from JSBSim: x, y from the
FDM's geodetic position through the same flat-earth ``Home`` mapping the telemetry uses,
heading (counter-clockwise from east), bank, true airspeed and roll-angle rate. What the
firmware reports to the leader (:attr:`JsbsimBackend.reported`) is that state with the
surface loops' reference speed in place of the airspeed. After each step the state is
checked; NaN, an attitude, airspeed or altitude out of :class:`FdmLimits`, raises
:class:`~swarm_sitl.backends.BackendError` with the reason.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jsbsim
import numpy as np

from follower_firmware.params import FirmwareParams, Home
from follower_firmware.surfaces import AirState, Reference, SurfaceGains, SurfaceLoops, Surfaces
from follower_firmware.swarm import wrap_angle
from follower_firmware.telemetry import AirData
from swarm_sitl.backends import BackendError
from swarm_sitl.backends.kinematic import SwarmNoise
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.dynamics import ModelParams
from swarm_sitl.model.scenario import SitlEpisode

AIRCRAFT_ROOT = Path(__file__).resolve().parent
"""JSBSim root: holds ``aircraft/<name>/<name>.xml``"""
FT_M = 0.3048


@dataclass(frozen=True)
class FdmConfig:
    """How the backend runs JSBSim, and when it gives up."""

    aircraft: str = "x8"
    rate_hz: float = 120.0
    cruise_alpha_rad: float = 0.058
    """the x8's angle of attack in level flight at 15 m/s (tools/x8_envelope.py)"""
    spinup_s: float = 2.0
    alt_rel_m: float = FirmwareParams().alt_rel_m
    max_bank_rad: float = math.radians(80.0)
    max_pitch_rad: float = math.radians(60.0)
    min_airspeed_mps: float = 6.0
    max_airspeed_mps: float = 40.0
    max_alt_error_m: float = 60.0

    def __post_init__(self) -> None:
        for name in ("rate_hz", "spinup_s", "alt_rel_m", "max_bank_rad", "max_pitch_rad",
                     "min_airspeed_mps", "max_alt_error_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"fdm {name} must be finite and > 0, got {value}")
        if self.max_airspeed_mps <= self.min_airspeed_mps:
            raise ValueError("fdm max_airspeed_mps must exceed min_airspeed_mps")


def new_fdm(aircraft: str, rate_hz: float) -> jsbsim.FGFDMExec:
    """A quiet FGFDMExec with ``aircraft`` loaded from the project's aircraft folder."""
    # JSBSim prints its banner to stdout unless this is 0 when the first FDM is built, which
    # would break `swarm eval --json` and any other machine-read output.
    os.environ["JSBSIM_DEBUG"] = "0"
    fdm = jsbsim.FGFDMExec(str(AIRCRAFT_ROOT), None)
    fdm.set_debug_level(0)
    if not fdm.load_model(aircraft):
        raise BackendError(f"JSBSim could not load aircraft {aircraft!r} from {AIRCRAFT_ROOT}")
    fdm.set_dt(1.0 / rate_hz)
    return fdm


def place(fdm: jsbsim.FGFDMExec, home: Home, state: np.ndarray, alt_m: float,
          alpha_rad: float, wind_xy_mps: tuple[float, float]) -> None:
    """Initial conditions from a planar state ``(x, y, psi, phi, v, w)``, then ``run_ic``.

    ``v`` is the airspeed along the heading in level flight, so the ground velocity is set
    as that plus the wind (``run_ic`` resets the atmosphere's wind to the IC's).
    """
    psi, v = float(state[2]), float(state[4])
    wind_e, wind_n = wind_xy_mps
    lat, lon = home.to_geodetic(float(state[0]), float(state[1]))
    fdm["ic/lat-geod-deg"] = lat
    fdm["ic/long-gc-deg"] = lon
    fdm["ic/h-sl-ft"] = alt_m / FT_M
    fdm["ic/psi-true-rad"] = (math.pi / 2 - psi) % (2 * math.pi)
    fdm["ic/phi-rad"] = float(state[3])
    fdm["ic/theta-rad"] = alpha_rad
    fdm["ic/vw-mag-fps"] = math.hypot(wind_e, wind_n) / FT_M
    fdm["ic/vw-dir-deg"] = math.degrees(math.atan2(wind_e, wind_n))  # where it blows to
    fdm["ic/vn-fps"] = (v * math.sin(psi) + wind_n) / FT_M
    fdm["ic/ve-fps"] = (v * math.cos(psi) + wind_e) / FT_M
    fdm["ic/vd-fps"] = 0.0
    fdm.run_ic()


def set_wind(fdm: jsbsim.FGFDMExec, wind_xy_mps: tuple[float, float]) -> None:
    """The atmosphere's wind (x east, y north), from now on."""
    fdm["atmosphere/wind-east-fps"] = wind_xy_mps[0] / FT_M
    fdm["atmosphere/wind-north-fps"] = wind_xy_mps[1] / FT_M


AIR_PROPERTIES = ("attitude/phi-rad", "attitude/theta-rad", "velocities/phidot-rad_sec",
                  "velocities/q-rad_sec", "velocities/r-rad_sec", "aero/beta-rad",
                  "velocities/vt-fps", "position/h-sl-ft", "velocities/h-dot-fps")
"""the properties behind :class:`AirState`'s fields, in its order (the last three in feet)"""
SURFACE_PROPERTIES = ("fcs/aileron-cmd-norm", "fcs/elevator-cmd-norm", "fcs/rudder-cmd-norm",
                      "fcs/motor-cmd-norm")
"""what the loops set at every FDM step: aileron, elevator, rudder, throttle"""


class FdmIO:
    """The properties the loops read and write at every FDM step, looked up once.

    ``fdm["name"]`` walks JSBSim's property tree by name on every call, 13 times per FDM
    step at 120 Hz (``swarm bench fdm`` times the step both ways). The nodes read and write
    the same doubles: ``tests/test_jsbsim_step.py`` flies both ways and compares bit for bit.
    """

    def __init__(self, fdm: jsbsim.FGFDMExec) -> None:
        manager = fdm.get_property_manager()

        def node(name: str) -> jsbsim.FGPropertyNode:
            found = manager.get_node(name, False)
            if found is None:
                raise BackendError(f"JSBSim has no property {name!r}")
            return found

        self._get = tuple(node(n).get_double_value for n in AIR_PROPERTIES)
        self._set = tuple(node(n).set_double_value for n in SURFACE_PROPERTIES)

    def air(self) -> AirState:
        """What the surface loops measure, now."""
        g = self._get  # spelled out: a generator here costs as much as the reads
        return AirState(g[0](), g[1](), g[2](), g[3](), g[4](), g[5](), g[6]() * FT_M,
                        g[7]() * FT_M, g[8]() * FT_M)

    def set_surfaces(self, aileron: float, elevator: float, rudder: float,
                     throttle: float) -> None:
        """The surface commands for the next ``run()``, normalised as the loops give them."""
        put = self._set
        put[0](aileron)
        put[1](elevator)
        put[2](rudder)
        put[3](throttle)


def air_state(fdm: jsbsim.FGFDMExec) -> AirState:
    """What the surface loops measure, read from the FDM (a one-off read: a backend that
    reads every step keeps an :class:`FdmIO`)."""
    return FdmIO(fdm).air()


def planar_state(fdm: jsbsim.FGFDMExec, home: Home) -> np.ndarray:
    """The FDM as the swarm's planar state ``(x, y, psi, phi, v, w)``."""
    x, y = home.to_local(fdm["position/lat-geod-deg"], fdm["position/long-gc-deg"])
    return np.array([x, y, wrap_angle(math.pi / 2 - fdm["attitude/psi-rad"]),
                     fdm["attitude/phi-rad"], fdm["velocities/vt-fps"] * FT_M,
                     fdm["velocities/phidot-rad_sec"]])


def divergence(air: AirState, state: np.ndarray, alt_ref_m: float,
               cfg: FdmConfig) -> str | None:
    """Why the FDM can no longer be trusted, or None."""
    if not (np.isfinite(state).all() and all(math.isfinite(v) for v in air)):
        return "NaN in the FDM state"
    if abs(air.phi_rad) > cfg.max_bank_rad:
        return (f"bank {math.degrees(air.phi_rad):.0f} deg beyond "
                f"±{math.degrees(cfg.max_bank_rad):.0f}")
    if abs(air.theta_rad) > cfg.max_pitch_rad:
        return (f"pitch {math.degrees(air.theta_rad):.0f} deg beyond "
                f"±{math.degrees(cfg.max_pitch_rad):.0f}")
    if not cfg.min_airspeed_mps <= air.airspeed_mps <= cfg.max_airspeed_mps:
        return (f"airspeed {air.airspeed_mps:.1f} m/s outside [{cfg.min_airspeed_mps:g}, "
                f"{cfg.max_airspeed_mps:g}]")
    if abs(air.alt_m - alt_ref_m) > cfg.max_alt_error_m:
        return f"altitude {air.alt_m - alt_ref_m:+.0f} m off the hold altitude"
    return None


class JsbsimBackend:
    """One UAV as a JSBSim FDM behind the firmware's surface loops, from ``start``
    ``(x, y, psi, phi, v, w)`` in a steady wind."""

    def __init__(self, sc: Scenario, start: np.ndarray, wind_xy_mps: tuple[float, float],
                 cfg: FdmConfig | None = None, gains: SurfaceGains | None = None,
                 home: Home | None = None, gusts: SwarmNoise | None = None) -> None:
        self.cfg = cfg = cfg if cfg is not None else FdmConfig()
        self.home = home = home if home is not None else Home()
        gains = gains if gains is not None else SurfaceGains()
        self.params = ModelParams.from_config(sc.model)
        p = self.params
        self.fdm = new_fdm(cfg.aircraft, cfg.rate_hz)
        self.dt_s = 1.0 / cfg.rate_hz
        self.alt_ref_m = home.alt_m + cfg.alt_rel_m
        place(self.fdm, home, start, self.alt_ref_m, cfg.cruise_alpha_rad, wind_xy_mps)
        self.loops = SurfaceLoops(gains, p.limits, Reference(float(start[4]), float(start[5])),
                                  self.alt_ref_m)
        self.io = FdmIO(self.fdm)
        self.time_s = 0.0
        self.gusts = gusts
        self._truth = planar_state(self.fdm, home)

    @property
    def truth(self) -> np.ndarray:
        """The planar state ``(6,)`` read from the FDM after the last step."""
        return self._truth

    @property
    def reported(self) -> np.ndarray:
        """The planar state ``(6,)`` as the firmware reports it (up the radio, and the
        leader's to its leader process): :attr:`truth` with, as its speed, the reference
        speed the surface loops hold the airframe to (``loops.ref.speed_mps``, the commanded
        a_v integrated), not the measured airspeed, which carries every gust's swing. In the
        kinematic model the state's speed is that reference, so the leader's view means the
        same on both backends. The measured airspeed stays in :attr:`truth`, which the
        ground station's telemetry (VFR_HUD, ATTITUDE...) and the world's rules get."""
        out = self._truth.copy()
        out[4] = self.loops.ref.speed_mps
        return out

    @property
    def air_data(self) -> AirData:
        """Altitude, pitch, climb, ground velocity and throttle as JSBSim computes them."""
        f = self.fdm
        return AirData(
            alt_msl_m=f["position/h-sl-ft"] * FT_M, pitch_rad=f["attitude/theta-rad"],
            pitchspeed_radps=f["velocities/thetadot-rad_sec"],
            yawspeed_radps=f["velocities/psidot-rad_sec"],
            climb_mps=f["velocities/h-dot-fps"] * FT_M,
            groundspeed_mps=f["velocities/vg-fps"] * FT_M,
            v_north_mps=f["velocities/v-north-fps"] * FT_M,
            v_east_mps=f["velocities/v-east-fps"] * FT_M, throttle=f["fcs/motor-cmd-norm"])

    def draw(self) -> None:
        """This decision step's wind: the env's ``(eta_x, eta_y)``, steady plus turbulence."""
        if self.gusts is not None:
            eta = self.gusts.draw(np.dtype(np.float64))
            set_wind(self.fdm, (float(eta[0, 0, 0]), float(eta[0, 0, 1])))

    def advance(self, command: tuple[float, float], params: ModelParams) -> None:
        """Fly ``params.dt_s`` of FDM time under ``command``; BackendError on divergence."""
        self.advance_with(lambda air, dt_s: self.loops.step(command, air, dt_s), params.dt_s)

    @property
    def air_state(self) -> AirState:
        """What an autopilot's loops measure, now."""
        return self.io.air()

    def advance_with(self, surfaces_of: Callable[[AirState, float], Surfaces],
                     dt_s: float) -> None:
        """Fly ``dt_s`` of FDM time on the surfaces ``surfaces_of(air, step_s)`` sets at
        each FDM step (an autopilot's own loops in place of the firmware's);
        BackendError on divergence."""
        io, run = self.io, self.fdm.run
        for _ in range(max(1, round(dt_s * self.cfg.rate_hz))):
            s = surfaces_of(io.air(), self.dt_s)
            authority = min(1.0, self.time_s / self.cfg.spinup_s)
            io.set_surfaces(s.aileron, s.elevator, s.rudder, min(s.throttle, authority))
            run()
            self.time_s += self.dt_s
        self._truth = planar_state(self.fdm, self.home)
        why = divergence(io.air(), self._truth, self.alt_ref_m, self.cfg)
        if why is not None:
            raise BackendError(f"JSBSim FDM diverged at t={self.time_s:.2f} s: {why}")


def create(sc: Scenario, episode: SitlEpisode, node: int) -> JsbsimBackend:
    """The jsbsim backend of UAV ``node``: its start state in the episode's mean wind, and
    the wind drawn as the env draws it."""
    noise = episode.setup.noise
    wind = (float(noise.mean_x_mps[0]), float(noise.mean_y_mps[0]))
    return JsbsimBackend(sc, episode.setup.state[0, node], wind,
                         gusts=SwarmNoise(episode, node))
