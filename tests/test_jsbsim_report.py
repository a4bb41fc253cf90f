"""What a UAV on JSBSim reports as its speed: its firmware's reference speed (the commanded
a_v integrated, the speed the surface loops hold it to), not the measured airspeed, which
swings with every gust. The in-process evaluation shows the leader the same; the ground
station's telemetry (VFR_HUD) still shows the measured airspeed."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from follower_firmware.link import MavCodec, mavlink
from follower_firmware.messages import VEHICLE_COMPID, setpoint_message, state_from_message
from follower_firmware.node import FirmwareNode, NodeOutput
from follower_firmware.params import Home
from swarm_sitl.backends import make_backend
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.scenario import firmware_params, sitl_episode
from swarm_sitl.processes.vehicle import Vehicle

pytest.importorskip("jsbsim")

GUSTY = ["disturbance.turbulence='moderate'", "disturbance.wind_x_mps=-4.0"]
NOT_SPEED = [0, 1, 2, 3, 5]


def _gusty_backend(node: int) -> Any:
    """A JSBSim backend flown 5 s in moderate turbulence under a small speed command."""
    sc = load_scenario("keep", GUSTY)
    backend = make_backend("jsbsim", sc, sitl_episode(sc, 3), node)
    for k in range(10):
        backend.draw()
        backend.advance((0.3 if k % 2 else -0.2, 0.0), backend.params)
    return sc, backend


def test_the_backend_reports_the_loops_reference_speed_not_the_airspeed() -> None:
    _, backend = _gusty_backend(2)
    reported, truth = backend.reported, backend.truth
    assert reported[4] == backend.loops.ref.speed_mps
    assert truth[4] == backend.fdm["velocities/vt-fps"] * 0.3048  # the measured airspeed
    assert abs(truth[4] - reported[4]) > 0.05  # the gust is in the airspeed, not the report
    np.testing.assert_array_equal(reported[NOT_SPEED], truth[NOT_SPEED])
    assert backend.reported is not backend.truth and backend.truth[4] == truth[4]


def test_the_kinematic_backend_reports_its_state() -> None:
    sc = load_scenario("keep", GUSTY)
    backend = make_backend("kinematic", sc, sitl_episode(sc, 3), 2)
    backend.draw()
    backend.advance((0.5, 0.1), backend.params)
    np.testing.assert_array_equal(backend.reported, backend.truth)


@pytest.mark.parametrize("node", [0, 4])
def test_the_vehicle_reports_the_reference_and_shows_the_ground_station_the_airspeed(
        node: int) -> None:
    """The vehicle process's own update (the leader's vehicle hands its leader process its
    state; a follower sends it up the radio): ODOMETRY carries the reference speed, VFR_HUD
    the measured airspeed."""
    sc, backend = _gusty_backend(node)
    fw = FirmwareNode(node + 1, firmware_params(sc), Home())
    gcs: list[bytes] = []
    air: list[bytes] = []

    def handle(out: NodeOutput, now_s: float) -> list[bytes]:
        gcs.extend(out.gcs)
        air.extend(p.payload for p in out.air)
        return []

    host = SimpleNamespace(model=backend, sensor=None, fw=fw, handle=handle,
                           _note_mode=lambda now_s: None)
    # a setpoint whose speed target is 0.4 m/s above the reference, due in 0.5 s
    v_end = backend.loops.ref.speed_mps + 0.4
    fw.apply_setpoint(setpoint_message(node + 1, 2.0, 0.0, 0.0, fw.params, 4900, v_end), 4.9)
    Vehicle.update(host, 5.0)  # type: ignore[arg-type]
    # the firmware steers to it from its reference speed, not from the measured airspeed
    left = 4.9 + fw.params.uplink_period_s - 5.0
    assert fw._command[0] == pytest.approx(0.4 / left, abs=1e-4)
    codec = MavCodec(255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    hud = [m for m in codec.parse(b"".join(gcs)) if m.get_type() == "VFR_HUD"]
    assert len(hud) == 1
    assert hud[0].airspeed == pytest.approx(backend.truth[4], abs=1e-5)
    frames = fw.take_uplink() if node == 0 else air
    odometry = [m for m in codec.parse(b"".join(frames), relay=True)
                if m.get_type() == "ODOMETRY"]
    assert len(odometry) == 1
    _, state, _ = state_from_message(odometry[0])
    assert state[4] == pytest.approx(backend.loops.ref.speed_mps, abs=1e-5)
    assert abs(state[4] - backend.truth[4]) > 0.05
    if node == 0:  # the leader's own state to its leader process (realtime: ODOMETRY)
        host.codec = MavCodec(1, VEHICLE_COMPID)
        own = [m for m in codec.parse(Vehicle.own_state_frame(host, 5.0))  # type: ignore[arg-type]
               if m.get_type() == "ODOMETRY"]
        assert len(own) == 1
        assert state_from_message(own[0])[1][4] == pytest.approx(backend.loops.ref.speed_mps,
                                                                 abs=1e-5)


def test_the_in_process_evaluation_shows_the_leader_the_reference_speeds() -> None:
    from leader_brain.learning.core import FormationCore
    from leader_brain.learning.jsbsim_core import JsbsimCore
    from leader_brain.runtime.view import track_drift

    sc = load_scenario("keep", GUSTY)
    core = JsbsimCore(sc, 2, workers=1)
    try:
        core.reset(seed=5)
        kin = FormationCore(sc, 2)
        kin.reset(seed=5)
        # at the start the reference is the episode's start speed (the FDM's airspeed
        # differs from it in the last bits)
        start = kin.state[..., 4].copy()
        np.testing.assert_array_equal(core.speed_ref, start)
        np.testing.assert_array_equal(core.view().own[:, 4], start[:, 0])
        action = np.zeros((2, 6, 2))
        action[..., 0] = -0.4
        for _ in range(5):
            core.step(action)
        before, drift = core.view().own.copy(), core.drift.copy()
        core.step(action)
        seen = core.view()
        # the leader's drift estimate comes from its own track as it sees it, as the leader
        # process's does (from its vehicle's reports)
        np.testing.assert_array_equal(core.drift, track_drift(drift, before, seen.own,
                                                              core.params.dt_s))
        # the leader's own speed and the followers' reports: the reference speeds
        np.testing.assert_array_equal(seen.own[:, 4], core.speed_ref[:, 0])
        np.testing.assert_array_equal(core.delivered[..., 4], core.speed_ref[:, 1:])
        # which the commands set (each UAV's start speed, -0.4 m/s² for 3 s), not the gusts
        np.testing.assert_allclose(core.speed_ref, start - 0.4 * 3.0, atol=1e-9)
        assert np.abs(core.state[..., 4] - core.speed_ref).max() > 0.1
        np.testing.assert_array_equal(core.delivered[..., NOT_SPEED],
                                      core.state[:, 1:][..., NOT_SPEED])
    finally:
        core.close()


def test_the_in_process_evaluation_and_a_lockstep_sitl_flight_fly_the_same_tracks(
        tmp_path: Path) -> None:
    """Both report the reference speed, steer from it and take the leader's drift from it:
    in gusts they fly the same flight (to float32 on the wire and the FDMs' start)."""
    from env_rollout import slot_rollout

    from leader_brain.learning.jsbsim_core import JsbsimCore
    from leader_brain.sitl.flight import FlightSpec, fly

    sc = load_scenario("keep", ["disturbance.turbulence='moderate'"])
    core = JsbsimCore(sc, 1, workers=1)
    try:
        core.reset(seed=1)
        tracks, outcome = slot_rollout(core, sc.max_steps)
    finally:
        core.close()
    flight = fly(FlightSpec(scenario=sc, seed=1, controller="slot",
                            gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path, backend="jsbsim"))
    assert flight.result.ok, flight.result.message
    assert flight.summary is not None
    assert flight.summary["outcome"] == outcome == "success"
    sitl = np.load(flight.tracks_path)
    assert sitl.shape == (len(tracks), 6, 6)
    np.testing.assert_allclose(sitl[..., :2], tracks[..., :2], atol=1e-3)
