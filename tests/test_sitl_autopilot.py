"""The deployed path in SITL: each airframe behind an autopilot personality in its own
process, the follower firmware as its companion over a pseudo-terminal, on simulation time."""

from __future__ import annotations

import math
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from follower_firmware.keys import load_or_create_key
from follower_firmware.link import MavCodec, mavlink
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.autopilots import arduplane as ap
from swarm_sitl.autopilots import px4
from swarm_sitl.model.config import Scenario, scenario_to_dict
from swarm_sitl.model.scenario import episode_to_dict, firmware_params, sitl_episode
from swarm_sitl.processes.airframe import Airframe
from swarm_sitl.processes.autopilot_link import AutopilotLink
from swarm_sitl.processes.run_config import RunConfig, RunConfigError, new_token

NODE = 2


def run_config(sc: Scenario, log_dir: Path, autopilot: str, key_file: Path | None,
               clock: str = "lockstep") -> RunConfig:
    return RunConfig(
        scenario=scenario_to_dict(sc), seed=0, episode=episode_to_dict(sitl_episode(sc, 0)),
        clock=clock, speedup=1.0, duration_s=10.0, radio_port=1, vehicle_ports=(2,) * 6,
        companion_port=3, leader_port=4, gcs_url="udpout:127.0.0.1:9", log_dir=str(log_dir),
        summary_path=str(log_dir / "summary.json"), autopilot=autopilot,
        key_file=None if key_file is None else str(key_file), token=new_token())


@pytest.fixture
def pair(request, keep, tmp_path, swarm_key_file):
    """An airframe (ArduPlane, or the indirect parameter) serving in a thread and the
    companion's link to it, signed."""
    key = load_or_create_key(swarm_key_file)
    cfg = run_config(keep, tmp_path, getattr(request, "param", "arduplane"), swarm_key_file)
    airframe = Airframe(cfg, NODE)
    seen: list[tuple[int, int, bool, str]] = []
    handle = airframe.handle

    def recording(msg):
        seen.append((msg.get_srcSystem(), msg.get_srcComponent(), bool(msg.get_signed()),
                     msg.get_type()))
        return handle(msg)

    airframe.handle = recording  # type: ignore[method-assign]
    server = threading.Thread(target=airframe.serve, daemon=True)
    server.start()
    link = AutopilotLink(cfg, NODE, firmware_params(keep), key)
    yield airframe, link, seen
    link.close()
    server.join(5.0)
    assert not server.is_alive()  # the companion closing its port ends the airframe


def test_companion_flies_arduplane_over_a_pty_as_component_191_signed(pair, keep) -> None:
    """The firmware's frames reach the autopilot from (sysid, 191), SETUP_SIGNING first and
    every frame signed; GUIDED is entered and the roll command flown; the autopilot's state
    comes back as the companion's estimate."""
    airframe, link, seen = pair
    params = link.params
    for _ in range(6):  # 3 s of 0.5 s decision steps, rolling right
        link.advance((0.0, 0.3), params)
    pers = airframe.personality
    assert pers.mode == ap.GUIDED and pers.mode_changes[0][0] == pytest.approx(0.0)
    # the key's own frame cannot be checked yet (the autopilot has no key); all later are
    assert seen[0][:2] == (NODE + 1, 191) and seen[0][3] == "SETUP_SIGNING"
    assert {(s, c, signed) for s, c, signed, _ in seen[1:]} == {(NODE + 1, 191, True)}
    assert {"SET_ATTITUDE_TARGET", "COMMAND_INT", "COMMAND_LONG", "HEARTBEAT"} <= \
        {k for *_, k in seen}
    assert airframe.codec.signing and airframe.codec.stats.bad_packets == 0
    assert link.codec.stats.bad_packets == 0 and link.now_s == pytest.approx(3.0)
    # the warm-up (1 s) held the physics; since then it rolled right under GUIDED
    assert link.truth[3] > math.radians(10)
    assert link.truth == pytest.approx(airframe.model.truth, abs=1e-4)
    # once keyed, the autopilot takes no unsigned frame: a stranger's wings-level is refused
    forged = MavCodec(NODE + 1, 191).encode(mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms=0, target_system=NODE + 1, target_component=1, type_mask=7,
        q=[1.0, 0.0, 0.0, 0.0], body_roll_rate=0.0, body_pitch_rate=0.0, body_yaw_rate=0.0,
        thrust=0.0))
    link.port.send(forged)
    link._exchange([], 0.1)
    # (taken, its mask 7 would force wings level, pitch and throttle)
    assert airframe.codec.stats.unsigned == 1 and pers.forced_roll_rad > math.radians(10)
    assert not pers.pitch_held(link.now_s) and not pers.throttle_held(link.now_s)


def test_stream_loss_over_the_pty_holds_3_s_then_loiters(pair) -> None:
    """ModeGuided::update (ArduPlane/mode_guided.cpp) on simulation time through the pty:
    the firmware stops sending at t = 4 s while the clock runs on; the roll is held until
    3 s after the last SET_ATTITUDE_TARGET, then GUIDED loiters."""
    airframe, link, seen = pair
    for _ in range(8):
        link.advance((0.0, 0.0), link.params)
    last = max(i for i, s in enumerate(seen) if s[3] == "SET_ATTITUDE_TARGET")
    pers = airframe.personality
    last_s = pers.forced_roll_s
    assert last_s == pytest.approx(3.9)
    held = []
    for _ in range(50):  # 5 s of exchanges carrying nothing but the clock
        link._exchange([], 0.1)
        held.append((link.now_s, pers.roll_held(link.now_s)))
    assert not any(s[3] == "SET_ATTITUDE_TARGET" for s in seen[last + 1:])
    lapse = min(t for t, h in held if not h)
    assert lapse == pytest.approx(last_s + ap.GUIDED_HOLD_S)
    assert pers.mode == ap.GUIDED


@pytest.mark.parametrize("pair", ["px4"], indirect=True)
def test_px4_stream_loss_over_the_pty_leaves_offboard_after_com_of_loss_t(pair) -> None:
    """PX4 commander offboard loss on simulation time through the pty: offboard entered
    1.2 s into the stream (DO_SET_MODE accepted), then with the stream stopped the signal is
    lost COM_OF_LOSS_T (1 s) after the last setpoint and COM_OBL_RC_ACT 0 (Position) flies."""
    airframe, link, seen = pair
    for _ in range(8):
        link.advance((0.0, 0.0), link.params)
    pers = airframe.personality
    assert pers.mode_changes == [(pytest.approx(1.2), px4.OFFBOARD)]
    last_s = pers.last_setpoint_s
    assert last_s == pytest.approx(3.9)
    for _ in range(30):
        link._exchange([], 0.1)
    assert pers.mode == px4.POSCTL
    (lost,) = pers.losses
    assert last_s + px4.COM_OF_LOSS_T_S < lost <= last_s + px4.COM_OF_LOSS_T_S + 0.025 + 1e-6
    assert link.adapter.autopilot_mode == px4.POSCTL  # the companion heard it


def test_swarm_sitl_flies_the_leader_through_swarm_fly_behind_an_autopilot() -> None:
    """The deployed path by default: `swarm fly` leads behind arduplane / px4, the leader
    process with the native firmware; --leader overrides either."""
    from leader_brain.cli import build_parser
    from leader_brain.commands.sitl import spec_from_args
    from leader_brain.errors import UserError

    def leader(*argv: str) -> str:
        return spec_from_args(build_parser().parse_args(["sitl", *argv])).leader

    assert leader("--autopilot", "px4") == leader("--autopilot", "arduplane") == "fly"
    assert leader() == "process"
    assert leader("--autopilot", "px4", "--clock", "lockstep", "--leader", "process") == \
        "process"
    assert leader("--leader", "fly") == "fly"
    # behind an autopilot in realtime (the default there) the UAVs are swarm follower
    # processes, whose leader is swarm fly
    with pytest.raises(UserError, match="--leader process: behind swarm follower"):
        leader("--autopilot", "px4", "--leader", "process")


def test_autopilot_needs_the_lockstep_clock(keep, tmp_path) -> None:
    with pytest.raises(RunConfigError, match="needs --clock lockstep"):
        run_config(keep, tmp_path, "px4", None, clock="realtime")
    with pytest.raises(RunConfigError, match="--autopilot must be one of"):
        run_config(keep, tmp_path, "inav", None)
    # in realtime the swarm follower processes fly (tests/test_sitl_companions.py), on the
    # wall clock: a speed-up is refused in one line
    proc = subprocess.run([sys.executable, "-m", "leader_brain.cli", "sitl", "--autopilot",
                           "px4", "--clock", "realtime", "--speedup", "3"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "or --clock lockstep" in lines[0]


def test_autopilot_tc_scale_is_checked(keep, tmp_path) -> None:
    """--autopilot-tc-scale: a positive factor for a run behind an autopilot, refused in
    one line otherwise."""
    from leader_brain.cli import build_parser
    from leader_brain.commands.sitl import spec_from_args
    from leader_brain.errors import UserError

    def spec(*argv: str):
        return spec_from_args(build_parser().parse_args(["sitl", *argv]))

    assert spec("--autopilot", "px4", "--autopilot-tc-scale", "2").autopilot_tc_scale == 2.0
    for bad in ("0", "-1", "nan", "50"):
        with pytest.raises(UserError, match="--autopilot-tc-scale must be a number"):
            spec("--autopilot", "px4", "--autopilot-tc-scale", bad)
    with pytest.raises(UserError, match="needs --autopilot arduplane or px4"):
        spec("--autopilot-tc-scale", "2")
    with pytest.raises(RunConfigError, match="--autopilot-tc-scale must be a positive"):
        RunConfig(**{**run_config(keep, tmp_path, "px4", None).__dict__,
                     "autopilot_tc_scale": 0.0})


@pytest.mark.slow
@pytest.mark.parametrize(("autopilot", "mode", "switch_s"),
                         [("arduplane", ap.GUIDED, 0.0), ("px4", px4.OFFBOARD, 1.2)])
def test_sitl_flight_behind_each_autopilot_reaches_the_target(keep, tmp_path, autopilot, mode,
                                                               switch_s) -> None:
    """swarm sitl --autopilot: the shipped policy, flown by ``swarm fly`` as on the aircraft,
    takes seed 0 to the target with no collision, every airframe switched to the adapter's
    mode and read no bad frame."""
    flight = fly(FlightSpec(scenario=keep, seed=0, gcs_url="udpout:127.0.0.1:9",
                            log_dir=tmp_path, autopilot=autopilot, leader="fly"))
    assert flight.result.ok, flight.result.message
    s = flight.summary
    assert s is not None
    assert (s["outcome"], s["collisions"], s["comm_failures"]) == ("success", 0, 0)
    assert s["failsafe_events"] == 0 and s["bad_packets"] == 0
    assert "swarm fly: " in (tmp_path / "leader.log").read_text()
    for i in range(1, 7):
        log = (tmp_path / f"autopilot{i}.log").read_text()
        assert f"mode changes [{switch_s:.2f}s->{mode}]" in log, log
        assert "bad frames 0, skipped 0" in log
