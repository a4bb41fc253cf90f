"""The adapters against the personalities on JSBSim, where height exists: the rules the
adapters used to send lose height, the ones they send now hold it; the companion forwards
the height the autopilot reports, not a constant, and places itself in the swarm's frame
from GPS and the shared home."""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import pytest

from follower_firmware.autopilot.estimate import TelemetryEstimate
from follower_firmware.link import MavCodec
from follower_firmware.params import EARTH_RADIUS_M, FirmwareParams, Home
from follower_firmware.telemetry import AirData, fast_telemetry
from swarm_sitl.autopilots import make_personality
from swarm_sitl.autopilots.trial import bank_command, fly_trial
from swarm_sitl.model.config import Scenario, scenario_to_dict
from swarm_sitl.model.scenario import episode_to_dict, firmware_params, sitl_episode
from swarm_sitl.processes.airframe import Airframe
from swarm_sitl.processes.autopilot_link import AutopilotLink
from swarm_sitl.processes.run_config import RunConfig, new_token

pytest.importorskip("jsbsim")

TURNS = [(0.0, 0.0), (5.0, 35.0), (25.0, -35.0), (45.0, 0.0)]
"""level, 20 s at 35 deg right, 20 s at 35 deg left, level: harder than any keep flight"""
KEEP_LIKE = [(0.0, 0.0), (4.0, 10.0), (10.0, -8.0), (16.0, 15.0), (24.0, -12.0),
             (32.0, 5.0), (40.0, 0.0)]
"""the banks a keep flight's formation manoeuvres use (within about ±15 deg)"""


@pytest.fixture(scope="module")
def command():
    return bank_command(TURNS, FirmwareParams())


def test_arduplane_mask_7_loses_height_on_jsbsim(command) -> None:
    """The old ArduPlane rule (type_mask 7, GCS_MAVLINK_Plane::handle_set_attitude_target
    reads it as "all angles" and forces pitch 0 and the throttle; ModeGuided::update flies
    them in place of TECS) sinks the x8, which needs about 3 deg of pitch to hold height."""
    trace = fly_trial("arduplane", "old", command, 40.0)
    assert trace.diverged is None
    assert trace.worst_loss_m > 20.0
    assert trace.height_m[-1] < trace.height_m[len(trace.height_m) // 2] < -5.0  # steadily


@pytest.mark.parametrize("schedule", [KEEP_LIKE, TURNS], ids=["keep-like", "35deg-turns"])
def test_arduplane_mask_198_holds_height_on_jsbsim(schedule) -> None:
    """The roll-only mask (198) forces roll alone; TECS holds the height GUIDED was entered
    at, within a few metres through turns up to 35 deg, and the banks are flown."""
    trace = fly_trial("arduplane", "new", bank_command(schedule, FirmwareParams()), 60.0)
    assert trace.diverged is None
    assert trace.worst_error_m < 3.0
    peak = max(abs(b) for _, b in schedule)
    assert np.abs(trace.bank_deg).max() == pytest.approx(peak, abs=3.0)


def test_px4_old_rates_lose_height_in_a_35_deg_turn(command) -> None:
    """The old PX4 rates (body yaw rate g tan(phi) / v, pitch rate 0): in rate offboard
    nothing raises the nose through the turn, and the x8 falls out of it."""
    trace = fly_trial("px4", "old", command, 30.0)
    assert trace.worst_loss_m > 20.0  # (the FDM gives up 60 m below)


@pytest.mark.parametrize("schedule", [KEEP_LIKE, TURNS], ids=["keep-like", "35deg-turns"])
def test_px4_new_rates_hold_height_in_a_35_deg_turn(schedule) -> None:
    """The coordinated turn's body rates (q = g sin(phi) tan(phi) / v, r = g sin(phi) / v)
    plus the companion's own height loop hold the height within a few metres."""
    trace = fly_trial("px4", "new", bank_command(schedule, FirmwareParams()), 60.0)
    assert trace.diverged is None
    assert trace.worst_error_m < 3.0
    peak = max(abs(b) for _, b in schedule)
    assert np.abs(trace.bank_deg).max() == pytest.approx(peak, abs=3.0)


@pytest.mark.parametrize("scale", [0.5, 2.0])
@pytest.mark.parametrize("autopilot", ["arduplane", "px4"])
def test_the_adapters_fly_personalities_faster_and_slower_than_they_assume(
        autopilot: str, scale: float) -> None:
    """Attitude loops twice as fast or half as fast as the adapters assume (RLL2SRV_TCONST;
    PX4's rate-controller gains) still fly the banks and hold the height."""
    trace = fly_trial(autopilot, "new", bank_command(KEEP_LIKE, FirmwareParams()), 45.0,
                      tc_scale=scale)
    assert trace.diverged is None
    assert trace.worst_error_m < 4.0
    assert np.abs(trace.bank_deg).max() == pytest.approx(15.0, abs=4.0)


def jsbsim_config(sc: Scenario, log_dir: Path, autopilot: str) -> RunConfig:
    return RunConfig(
        scenario=scenario_to_dict(sc), seed=0, episode=episode_to_dict(sitl_episode(sc, 0)),
        clock="lockstep", speedup=1.0, duration_s=10.0, radio_port=1, vehicle_ports=(2,) * 6,
        companion_port=3, leader_port=4, gcs_url="udpout:127.0.0.1:9", log_dir=str(log_dir),
        summary_path=str(log_dir / "summary.json"), autopilot=autopilot, backend="jsbsim",
        key_file=None, token=new_token())


@pytest.mark.parametrize("autopilot", ["arduplane", "px4"])
def test_the_ground_station_sees_the_height_the_autopilot_reports(keep, tmp_path,
                                                                  autopilot) -> None:
    """Behind a personality on JSBSim the companion's GLOBAL_POSITION_INT, ATTITUDE and
    VFR_HUD carry the FDM's height, climb and pitch as the autopilot reported them over the
    pty (it used to say 100.0 m relative altitude, level, for the whole flight): the
    vehicle process builds them from the link's ``air_data``."""
    cfg = jsbsim_config(keep, tmp_path, autopilot)
    airframe = Airframe(cfg, 2)
    server = threading.Thread(target=airframe.serve, daemon=True)
    server.start()
    params = firmware_params(keep)
    link = AutopilotLink(cfg, 2, params, None)
    rel_alts, pitches = [], []
    try:
        for k in range(16):  # 8 s, climbing turns of the firmware's command
            link.advance((0.3 if k < 8 else -0.3, 0.2 if k % 4 < 2 else -0.2), link.params)
            air = link.air_data
            assert air is not None
            fdm = airframe.model.air_data
            assert air.alt_msl_m == pytest.approx(fdm.alt_msl_m, abs=0.01)
            assert air.climb_mps == pytest.approx(fdm.climb_mps, abs=0.01)
            assert air.pitch_rad == pytest.approx(fdm.pitch_rad, abs=1e-4)
            msgs = fast_telemetry(link.now_s, link.truth, (0.0, 0.0), params, Home(), air)
            gpi = next(m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT")
            att = next(m for m in msgs if m.get_type() == "ATTITUDE")
            rel_alts.append(gpi.relative_alt / 1000)
            pitches.append(att.pitch)
    finally:
        link.close()
        server.join(5.0)
    assert len(set(rel_alts)) > 5 and not all(a == 100.0 for a in rel_alts)
    assert max(abs(p) for p in pitches) > math.radians(1)


def test_gps_position_maps_to_the_swarms_frame_from_the_shared_home(keep) -> None:
    """A real autopilot's LOCAL_POSITION_NED is from its own EKF origin; with the swarm's
    home the companion places itself by GLOBAL_POSITION_INT (flat earth round the home), so
    an autopilot whose origin is 250 m away still puts the vehicle where it is."""
    state = np.array([120.0, -340.0, 0.7, math.radians(12), 15.5, 0.05])
    pers = make_personality("arduplane", 3, keep, (0.0, 0.0))
    pers.origin_offset_m = (250.0, -80.0)
    air = AirData(Home().alt_m + 97.5, 0.06, 0.01, 0.2, -0.8, 16.0, 4.0, 15.0, 0.3)
    local, gps = TelemetryEstimate(np.zeros(6)), TelemetryEstimate(np.zeros(6), Home())
    for msg in pers.telemetry(5.0, state, 0.3, air):
        (got,) = MavCodec(0, 0).parse(MavCodec(3, 1).encode(msg))
        local.update(got)
        gps.update(got)
    assert gps.complete and local.complete
    np.testing.assert_allclose(gps.state[:2], state[:2], atol=0.02)  # 1e-7 deg: about 1 cm
    np.testing.assert_allclose(gps.state[2:], state[2:], atol=1e-5)
    assert local.state[0] == pytest.approx(state[0] - 250.0, abs=1e-3)  # the EKF's frame
    assert gps.air_data is not None
    assert gps.air_data.alt_msl_m == pytest.approx(air.alt_msl_m, abs=1e-3)
    assert gps.air_data.climb_mps == pytest.approx(air.climb_mps, abs=0.01)
    assert (gps.air_data.v_north_mps, gps.air_data.v_east_mps) == pytest.approx((4.0, 15.0))
    far = Home(lat_deg=Home().lat_deg + 0.01)  # another home: 1.1 km further south
    other = TelemetryEstimate(np.zeros(6), far)
    for msg in pers.telemetry(5.0, state, 0.3, air):
        (got,) = MavCodec(0, 0).parse(MavCodec(3, 1).encode(msg))
        other.update(got)
    assert other.state[1] == pytest.approx(state[1] - math.radians(0.01) * EARTH_RADIUS_M, rel=1e-3)
