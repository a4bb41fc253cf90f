"""Autopilot adapters (follower firmware) and personalities (SITL) against the documented
behaviour of ArduPlane and PX4; each test names the source it checks against."""

from __future__ import annotations

import math

import numpy as np
import pytest

from follower_firmware.autopilot import AdapterConfig, make_adapter
from follower_firmware.autopilot.arduplane import GUIDED, ArduPlaneAdapter
from follower_firmware.autopilot.estimate import TelemetryEstimate
from follower_firmware.autopilot.px4 import OFFBOARD_CODE, Px4Adapter
from follower_firmware.framing import FrameStream
from follower_firmware.link import MavCodec, mavlink
from follower_firmware.messages import thrust_of
from follower_firmware.params import FirmwareParams
from swarm_sitl.autopilots import AirframeLimits, make_personality, px4
from swarm_sitl.autopilots import arduplane as ap
from swarm_sitl.autopilots.base import LOOP_HZ
from swarm_sitl.model.dynamics import ModelParams, step

SYSID = 3
PARAMS = FirmwareParams()
STATE = np.array([10.0, -20.0, 0.3, math.radians(5), 15.0, math.radians(4)])


def arrived(msg: mavlink.MAVLink_message, compid: int, sysid: int = SYSID
            ) -> mavlink.MAVLink_message:
    """``msg`` as it arrives from (sysid, compid): encoded, decoded, with its header."""
    (got,) = MavCodec(0, 0).parse(MavCodec(sysid, compid).encode(msg))
    return got


def heartbeat(custom_mode: int) -> mavlink.MAVLink_message:
    """The autopilot's HEARTBEAT reporting ``custom_mode``, as received."""
    return arrived(mavlink.MAVLink_heartbeat_message(
        type=mavlink.MAV_TYPE_FIXED_WING, autopilot=mavlink.MAV_AUTOPILOT_GENERIC,
        base_mode=mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, custom_mode=custom_mode,
        system_status=mavlink.MAV_STATE_ACTIVE, mavlink_version=3), 1)


def of_type(msgs: list[mavlink.MAVLink_message], kind: str) -> list[mavlink.MAVLink_message]:
    return [m for m in msgs if m.get_type() == kind]


def run(adapter, t0: float, t1: float, command=(0.5, 0.2), state=STATE, dt=0.1):
    """(time, message) of everything the adapter sends from t0 to t1 on a dt grid."""
    out = []
    for k in range(int(round((t1 - t0) / dt))):
        now = t0 + k * dt
        out += [(now, m) for m in adapter.step(now, command, state)]
    return out


# ---------------------------------------------------------------------------- adapters
def test_arduplane_adapter_asks_for_guided_first_and_streams_only_in_guided() -> None:
    """ArduPlane/GCS_Mavlink.cpp, GCS_MAVLINK_Plane::handle_set_attitude_target drops the
    message outside GUIDED, so the adapter switches first (DO_SET_MODE, custom mode 15,
    repeated each second until confirmed) and sends attitude targets only once it is in."""
    adapter = make_adapter("arduplane", SYSID, PARAMS)
    before = run(adapter, 0.0, 2.5)
    requests = [(t, m) for t, m in before if m.get_type() == "COMMAND_LONG"]
    assert [t for t, _ in requests] == pytest.approx([0.0, 1.0, 2.0])
    for _, m in requests:
        assert (m.command, m.target_system, m.target_component) == \
            (mavlink.MAV_CMD_DO_SET_MODE, SYSID, 1)
        assert (int(m.param1), int(m.param2)) == (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                                  GUIDED)
    assert not of_type([m for _, m in before], "SET_ATTITUDE_TARGET")
    adapter.receive(heartbeat(GUIDED), 2.5)
    after = [m for _, m in run(adapter, 2.5, 3.0)]
    assert of_type(after, "SET_ATTITUDE_TARGET") and not of_type(after, "COMMAND_LONG")
    adapter.receive(heartbeat(ap.CRUISE), 3.0)  # a pilot switched away: ask again
    assert of_type([m for _, m in run(adapter, 3.0, 3.1)], "COMMAND_LONG")


def guided_arduplane() -> ArduPlaneAdapter:
    adapter = make_adapter("arduplane", SYSID, PARAMS)
    assert isinstance(adapter, ArduPlaneAdapter)
    adapter.receive(heartbeat(GUIDED), 0.0)
    return adapter


def test_arduplane_attitude_target_forces_roll_only() -> None:
    """GCS_MAVLINK_Plane::handle_set_attitude_target inverts type_mask; ``used & 0b10000111``
    picks the forced angles (roll with the attitude or roll-rate bit, pitch with the
    attitude or pitch-rate bit) and ``used & 0x40`` the throttle. The adapter's mask must
    leave only roll: pitch and throttle stay with TECS (ModeGuided::update)."""
    cfg = AdapterConfig()
    (msg,) = of_type(guided_arduplane().step(0.0, (0.6, 0.3), STATE), "SET_ATTITUDE_TARGET")
    assert msg.type_mask == 198
    used = msg.type_mask ^ 0xFF
    angles = used & 0b10000111
    assert angles & 0b10000001  # roll forced
    assert not angles & 0b10000010 and angles != 0b10000000  # pitch not
    assert not used & 0x40  # throttle not
    assert (msg.target_system, msg.target_component) == (SYSID, 1)
    roll, _ = ap.euler_roll_pitch(msg.q)
    half = cfg.period_s / 2  # the reference half a period ahead, plus its rate's lead
    phi_m = STATE[3] + STATE[5] * half + 0.5 * 0.3 * half ** 2
    w_m = STATE[5] + 0.3 * half
    assert roll == pytest.approx(phi_m + cfg.roll_tc_s * (w_m + 0.3 * cfg.rate_tc_s), abs=1e-6)
    (steep,) = of_type(guided_arduplane().step(0.0, (0.0, 0.5), np.array(
        [0, 0, 0, PARAMS.phi_max_rad, 15.0, PARAMS.w_max_radps])), "SET_ATTITUDE_TARGET")
    assert ap.euler_roll_pitch(steep.q)[0] == pytest.approx(PARAMS.phi_max_rad, abs=1e-6)
    pers = arduplane()  # and the personality reads it so: roll forced, nothing else
    pers.receive(set_mode(GUIDED), 0.0, STATE)
    pers.receive(companion(msg), 0.0, STATE)
    assert pers.roll_held(0.0) and not pers.pitch_held(0.0) and not pers.throttle_held(0.0)


def test_arduplane_resends_well_inside_the_3_s_hold() -> None:
    """ArduPlane/mode_guided.cpp, ModeGuided::update holds a forced roll and throttle for
    3000 ms after the last message: the adapter re-sends every 0.1 s, at any host rate."""
    for host_dt in (0.05, 0.1):
        adapter = guided_arduplane()
        times = [t for t, m in run(adapter, 0.0, 20.0, dt=host_dt)
                 if m.get_type() == "SET_ATTITUDE_TARGET"]
        gaps = np.diff(times)
        assert len(times) == pytest.approx(200, abs=1)
        assert gaps.max() <= 0.1 + 1e-9 and gaps.max() < 3.0


def test_arduplane_speed_goes_by_guided_change_speed() -> None:
    """GCS_MAVLINK_Plane::handle_command_int_guided_slew_commands: MAV_CMD_GUIDED_CHANGE_SPEED
    in COMMAND_INT, param1 SPEED_TYPE_AIRSPEED, param2 within ARSPD_FBW_MIN..MAX, param3 the
    acceleration. TECS closes an airspeed error over TECS_TIME_CONST, so the target leads the
    airspeed by a_v * TECS_TIME_CONST. Sent on a change of 0.2 m/s or every 2 s."""
    adapter = guided_arduplane()
    sent = [(t, m) for t, m in run(adapter, 0.0, 5.0, command=(0.0, 0.0))
            if m.get_type() == "COMMAND_INT"]
    assert [t for t, _ in sent] == pytest.approx([0.0, 2.0, 4.0])
    assert all(m.param2 == pytest.approx(STATE[4]) for _, m in sent)
    t, m = sent[0]
    assert (m.command, m.target_system, m.target_component) == \
        (mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, SYSID, 1)
    assert int(m.param1) == mavlink.SPEED_TYPE_AIRSPEED
    assert m.param3 == pytest.approx(PARAMS.a_v_max_mps2)
    # an acceleration: the target leads the airspeed reference by a_v * speed_tc_s
    (lead,) = of_type(guided_arduplane().step(0.0, (0.2, 0.0), STATE), "COMMAND_INT")
    assert lead.param2 == pytest.approx(STATE[4] + 0.2 * AdapterConfig().speed_tc_s)
    adapter = guided_arduplane()
    accel = run(adapter, 0.0, 5.0, command=(1.0, 0.0))  # the reference runs ahead ...
    assert len(of_type([m for _, m in accel], "COMMAND_INT")) > 3
    faster = STATE.copy()
    faster[4] = 16.0  # ... by 2 m/s at most (its leash on 15 m/s), one more step, the lead
    (change,) = of_type(adapter.step(5.0, (0.1, 0.0), faster), "COMMAND_INT")
    assert change.param2 == pytest.approx(15.0 + 2.0 + 1.0 * 0.1
                                          + 0.1 * AdapterConfig().speed_tc_s)
    fast = STATE.copy()
    fast[4] = 40.0
    (capped,) = of_type(adapter.step(9.0, (1.0, 0.0), fast), "COMMAND_INT")
    assert capped.param2 == pytest.approx(AdapterConfig().v_max_mps)


def test_px4_adapter_streams_rates_at_10_hz_from_before_the_mode_switch() -> None:
    """docs/en/flight_modes/offboard.md: the setpoint stream must run (> 2 Hz) before the
    switch and PX4 enables offboard only after more than a second of it; the adapter streams
    from its first step at 10 Hz and asks for offboard (main mode 6) after 1.2 s."""
    adapter = make_adapter("px4", SYSID, PARAMS)
    assert isinstance(adapter, Px4Adapter)
    sent = run(adapter, 0.0, 3.0)
    stream = [t for t, m in sent if m.get_type() == "SET_ATTITUDE_TARGET"]
    switch = [(t, m) for t, m in sent if m.get_type() == "COMMAND_LONG"]
    assert stream[0] == 0.0 and np.diff(stream).max() <= 0.1 + 1e-9  # >= 10 Hz
    assert [t for t, _ in switch] == pytest.approx([1.2, 2.2])
    assert switch[0][0] - stream[0] > 1.0
    m = switch[0][1]
    assert (m.command, int(m.param1), int(m.param2)) == \
        (mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
    adapter.receive(heartbeat(OFFBOARD_CODE), 3.0)
    assert not of_type([m for _, m in run(adapter, 3.0, 6.0)], "COMMAND_LONG")
    adapter.receive(heartbeat(px4.POSCTL), 6.0)  # the loss action: PX4 does not come back
    assert of_type([m for _, m in run(adapter, 6.0, 6.1)], "COMMAND_LONG")


@pytest.mark.parametrize("bank_deg", [5.0, 35.0, -35.0])
def test_px4_setpoint_is_the_coordinated_turns_body_rates(bank_deg: float) -> None:
    """PX4 fixed-wing offboard with ATTITUDE_IGNORE (FixedwingRateControl takes the body
    rates as they come, FixedwingAttitudeControl is bypassed): the setpoint must carry the
    level coordinated turn's body rates, r = g sin(phi) / v and q = g sin(phi) tan(phi) / v
    (the yaw rate of the Euler heading rate g tan(phi) / v resolved into the body axes, as
    tests/test_surfaces.py flies it), and the roll rate whose tracking gives the command."""
    cfg = AdapterConfig()
    state = STATE.copy()
    state[3] = math.radians(bank_deg)
    (msg,) = of_type(make_adapter("px4", SYSID, PARAMS).step(0.0, (-0.9, -0.4), state),
                     "SET_ATTITUDE_TARGET")
    assert msg.type_mask == mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
    n = round(cfg.period_s * cfg.rate_loop_hz)
    gain_s = cfg.period_s / (1 - (1 - 1 / (cfg.rate_loop_hz * cfg.rate_tc_s)) ** n)
    assert msg.body_roll_rate == pytest.approx(state[5] - 0.4 * gain_s, abs=1e-6)
    phi, v = state[3], state[4]
    assert msg.body_yaw_rate == pytest.approx(9.81 * math.sin(phi) / v, rel=1e-5)
    assert msg.body_pitch_rate == pytest.approx(9.81 * math.sin(phi) * math.tan(phi) / v,
                                                rel=1e-5)
    assert msg.body_pitch_rate >= 0  # nose up in a turn either way
    if abs(bank_deg) == 35.0:  # the figures of the mistake the old rule made
        assert 9.81 * math.tan(phi) / v / msg.body_yaw_rate == pytest.approx(1.22, abs=0.01)
        assert msg.body_pitch_rate == pytest.approx(0.26, abs=0.01)
    assert msg.thrust == pytest.approx(thrust_of(-0.9, PARAMS))
    (sat,) = of_type(make_adapter("px4", SYSID, PARAMS).step(0.0, (0.0, 5.0), STATE),
                     "SET_ATTITUDE_TARGET")
    assert sat.body_roll_rate == pytest.approx(PARAMS.w_max_radps, abs=1e-6)


@pytest.mark.parametrize("alpha", [-0.2, 0.1, 0.2])  # inside the loop's alpha_max
@pytest.mark.parametrize("host_dt", [0.1, 0.2])
def test_px4_rate_held_one_period_gives_the_commanded_roll_acceleration(
        alpha: float, host_dt: float) -> None:
    """The planar personality's rate loop (first order, discrete at LOOP_HZ) flown for the
    hold on the adapter's roll rate changes the roll rate by alpha * hold: the adapter makes
    up for the loop closing only part of the error between two setpoints, for the discrete
    loop it really is (a continuous-loop gain overshot by 8 % at 40 Hz) and for the interval
    the setpoints really go out at (a host stepping at 5 Hz holds each for 0.2 s)."""
    adapter = make_adapter("px4", SYSID, PARAMS)
    state = STATE.copy()
    for k in range(3):  # the stream the hold is measured from, the bank on its reference
        adapter.step(k * host_dt, (0.0, 0.0), state)
        state[3] += state[5] * host_dt
    (msg,) = of_type(adapter.step(3 * host_dt, (0.0, alpha), state), "SET_ATTITUDE_TARGET")
    pers = px4_in_offboard(rate=msg.body_roll_rate)
    for k in range(round(host_dt * LOOP_HZ)):
        state[5] += pers.control(1.2 + k / LOOP_HZ, state)[1] / LOOP_HZ
    assert state[5] - STATE[5] == pytest.approx(alpha * host_dt, rel=1e-6)


def test_native_adapter_sends_nothing_and_drives_directly() -> None:
    adapter = make_adapter("native", SYSID, PARAMS)
    assert adapter.drives_directly
    assert [m.get_type() for _, m in run(adapter, 0.0, 3.0)] == ["HEARTBEAT"] * 3
    with pytest.raises(ValueError, match="autopilot must be one of"):
        make_adapter("inav", SYSID, PARAMS)


def test_frames_split_across_serial_reads_come_out_whole() -> None:
    codec = MavCodec(SYSID, 191)
    frames = [codec.encode(mavlink.MAVLink_system_time_message(0, k)) for k in range(5)]
    data = b"\x00junk" + b"".join(frames[:3]) + b"\x01" + b"".join(frames[3:])
    stream = FrameStream()
    got = []
    for i in range(0, len(data), 7):
        got += stream.feed(data[i:i + 7])
    assert got == frames and stream.skipped == 2


def test_the_companion_estimate_is_the_autopilots_telemetry(keep) -> None:
    """The state the firmware flies on: ATTITUDE, LOCAL_POSITION_NED and VFR_HUD, inverted."""
    pers = make_personality("px4", SYSID, keep, (0.0, 0.0))
    est = TelemetryEstimate(np.zeros(6))
    for msg in pers.telemetry(1.0, STATE, 0.5):
        est.update(arrived(msg, 1))
    assert est.complete
    np.testing.assert_allclose(est.state, STATE, atol=1e-5)


# ---------------------------------------------------------------------------- personalities
def fly(pers, state, t0, t1, on_step=None):
    """Integrate the kinematic model under the personality's loop from t0 to t1."""
    params = ModelParams.from_config(_keep().model)
    fine = params._replace(dt_s=1 / LOOP_HZ, substeps=1)
    s = np.array(state, dtype=float).reshape(1, 1, 6)
    n = int(round((t1 - t0) * LOOP_HZ))
    for k in range(n):
        now = t0 + k / LOOP_HZ
        cmd = pers.control(now, s[0, 0])
        if on_step is not None:
            on_step(now, s[0, 0], cmd)
        s = step(s, np.array(cmd).reshape(1, 1, 2), np.zeros((1, 1, 4)), fine)
    return s[0, 0]


def _keep():
    from swarm_sitl.model.config import load_scenario
    return load_scenario("keep")


def companion(msg):
    return arrived(msg, 191)


def attitude_target(roll_rad: float, thrust: float, type_mask: int = 7, q=None):
    half = roll_rad / 2
    return companion(mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms=0, target_system=SYSID, target_component=1, type_mask=type_mask,
        q=q or [math.cos(half), math.sin(half), 0.0, 0.0], body_roll_rate=0.1,
        body_pitch_rate=0.0,
        body_yaw_rate=0.0, thrust=thrust))


def set_mode(main: int, sub: int = 0):
    return companion(mavlink.MAVLink_command_long_message(
        target_system=SYSID, target_component=1, command=mavlink.MAV_CMD_DO_SET_MODE,
        confirmation=0, param1=float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED),
        param2=float(main), param3=float(sub), param4=0.0, param5=0.0, param6=0.0,
        param7=0.0))


def change_speed(speed: float, speed_type: int = mavlink.SPEED_TYPE_AIRSPEED):
    return companion(mavlink.MAVLink_command_int_message(
        target_system=SYSID, target_component=1, frame=0,
        command=mavlink.MAV_CMD_GUIDED_CHANGE_SPEED, current=0, autocontinue=0,
        param1=float(speed_type), param2=speed, param3=1.0, param4=0.0, x=0, y=0, z=0.0))


def results(answers) -> list[int]:
    return [a.result for a in answers]


def arduplane() -> ap.ArduPlanePersonality:
    pers = make_personality("arduplane", SYSID, _keep(), (0.0, 0.0))
    assert isinstance(pers, ap.ArduPlanePersonality)
    return pers


def test_arduplane_takes_attitude_targets_in_guided_only() -> None:
    """GCS_MAVLINK_Plane::handle_set_attitude_target: `if (plane.control_mode !=
    &plane.mode_guided) break;` (and DO_SET_MODE 15 enters GUIDED)."""
    pers = arduplane()
    assert pers.mode == ap.CRUISE
    pers.receive(attitude_target(0.3, 0.8), 1.0, STATE)
    assert pers.ignored == 1 and pers.nav_roll(1.0, STATE) == 0.0
    assert results(pers.receive(set_mode(GUIDED), 1.0, STATE)) == [mavlink.MAV_RESULT_ACCEPTED]
    assert pers.mode == GUIDED and pers.guided_wp == (STATE[0], STATE[1])
    pers.receive(attitude_target(0.3, 0.8), 1.5, STATE)
    assert pers.nav_roll(1.5, STATE) == pytest.approx(0.3, abs=1e-6)
    assert pers.forced_throttle_pct == pytest.approx(80.0, abs=1e-4)  # thrust * 100
    assert pers.control(1.5, STATE)[0] == pytest.approx((0.8 - 0.5) * 2 * 1.5, abs=1e-5)
    assert results(pers.receive(set_mode(99), 2.0, STATE)) == [mavlink.MAV_RESULT_DENIED]


def test_arduplane_clamps_roll_to_lim_roll_cd(keep) -> None:
    """ModeGuided::update: nav_roll_cd = constrain_int32(forced_rpy_cd.x, -roll_limit_cd,
    roll_limit_cd)."""
    pers = arduplane()
    pers.receive(set_mode(GUIDED), 0.0, STATE)
    pers.receive(attitude_target(math.radians(60), 0.5), 0.0, STATE)
    assert pers.nav_roll(0.0, STATE) == pytest.approx(keep.model.limits.phi_max_rad)
    pers.receive(attitude_target(math.radians(-60), 0.5), 0.1, STATE)
    assert pers.nav_roll(0.1, STATE) == pytest.approx(-keep.model.limits.phi_max_rad)


def test_arduplane_holds_3_s_after_the_stream_stops_then_loiters(keep) -> None:
    """ArduPlane/mode_guided.cpp, ModeGuided::update: `millis() - last_forced_rpy_ms.x <
    3000` keeps the forced roll (and throttle); then calc_nav_roll loiters round
    guided_WP_loc (set by ModeGuided::_enter) at WP_LOITER_RAD."""
    pers = arduplane()
    start = np.array([0.0, 0.0, 0.0, 0.0, 15.0, 0.0])
    pers.receive(set_mode(GUIDED), 0.0, start)
    roll = math.radians(10)
    for k in range(50):  # the companion streams at 10 Hz for 5 s, then dies
        pers.receive(attitude_target(roll, 0.5), k * 0.1, start)
    last = 4.9
    seen: list[tuple[float, bool, float]] = []
    state = fly(pers, start, 0.0, 60.0,
                lambda t, s, c: seen.append((t, pers.roll_held(t), pers.nav_roll(t, s))))
    held = [t for t, h, _ in seen if h]
    assert max(held) == pytest.approx(last + 3.0 - 1 / LOOP_HZ, abs=1e-6)
    assert all(r == pytest.approx(roll, abs=1e-6) for t, h, r in seen if h and t > last)
    assert pers.mode == GUIDED  # the hold lapses into GUIDED's own loiter, not a mode change
    late = [(t, r) for t, h, r in seen if t > 40]
    assert max(r for _, r in late) > math.radians(5)  # circling
    dist = math.hypot(state[0] - pers.guided_wp[0], state[1] - pers.guided_wp[1])
    assert dist == pytest.approx(ap.WP_LOITER_RAD_M, abs=15.0)
    assert state[4] == pytest.approx(keep.formation.speed_mps, abs=0.3)


def test_arduplane_guided_change_speed_rules(keep) -> None:
    """handle_command_int_guided_slew_commands: FAILED outside GUIDED, DENIED for another
    speed type or outside ARSPD_FBW_MIN..MAX; the accepted airspeed is what GUIDED flies
    once the throttle hold lapses."""
    pers = arduplane()
    assert results(pers.receive(change_speed(17.0), 0.0, STATE)) == [mavlink.MAV_RESULT_FAILED]
    pers.receive(set_mode(GUIDED), 0.0, STATE)
    assert results(pers.receive(change_speed(17.0, 1), 0.0, STATE)) == \
        [mavlink.MAV_RESULT_DENIED]
    assert results(pers.receive(change_speed(keep.model.v_max_mps + 1), 0.0, STATE)) == \
        [mavlink.MAV_RESULT_DENIED]
    assert results(pers.receive(change_speed(17.0), 0.0, STATE)) == \
        [mavlink.MAV_RESULT_ACCEPTED]
    final = fly(pers, np.array([0, 0, 0, 0, 15.0, 0]), 0.0, 30.0)
    assert final[4] == pytest.approx(17.0, abs=0.2)


def px4_in_offboard(t_stream: float = 0.0, rate: float = 0.1) -> px4.Px4Personality:
    pers = make_personality("px4", SYSID, _keep(), (0.0, 0.0))
    assert isinstance(pers, px4.Px4Personality)
    for k in range(12):
        pers.receive(rates_target(rate, 0.5), t_stream + 0.1 * k, STATE)
    assert results(pers.receive(set_mode(6), t_stream + 1.15, STATE)) == \
        [mavlink.MAV_RESULT_ACCEPTED]
    return pers


def rates_target(rate: float, thrust: float):
    return companion(mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms=0, target_system=SYSID, target_component=1,
        type_mask=mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE, q=[1.0, 0, 0, 0],
        body_roll_rate=rate, body_pitch_rate=0.0, body_yaw_rate=0.0, thrust=thrust))


def test_px4_refuses_offboard_without_a_second_of_stream() -> None:
    """docs/en/flight_modes/offboard.md: offboard is enabled only after the > 2 Hz signal has
    been received for more than a second; DO_SET_MODE 6 is TEMPORARILY_REJECTED before."""
    pers = make_personality("px4", SYSID, _keep(), (0.0, 0.0))
    rejected = [mavlink.MAV_RESULT_TEMPORARILY_REJECTED]
    assert results(pers.receive(set_mode(6), 0.0, STATE)) == rejected
    for k in range(6):
        pers.receive(rates_target(0.1, 0.5), 0.1 * k, STATE)
    assert results(pers.receive(set_mode(6), 0.55, STATE)) == rejected
    slow = make_personality("px4", SYSID, _keep(), (0.0, 0.0))
    for k in range(6):  # 1.67 Hz for 3 s: under 2 Hz the stream never counts as one
        slow.receive(rates_target(0.1, 0.5), 0.6 * k, STATE)
    assert results(slow.receive(set_mode(6), 3.05, STATE)) == rejected
    assert slow.mode == px4.POSCTL
    assert px4_in_offboard().mode == px4.OFFBOARD


def test_px4_flies_body_rates_and_thrust_in_offboard() -> None:
    """FixedwingAttitudeControl in offboard with ATTITUDE_IGNORE: the rate setpoint goes to
    the rate loop, thrust to the throttle."""
    pers = px4_in_offboard(rate=0.2)
    a_v, alpha = pers.control(1.2, STATE)
    assert a_v == pytest.approx(0.0, abs=1e-6)
    assert alpha == pytest.approx(min((0.2 - STATE[5]) / pers.rate_tc_s, 0.5), abs=1e-6)


@pytest.mark.parametrize(("action", "mode"), [(0, px4.POSCTL), (5, px4.HOLD)])
def test_px4_leaves_offboard_com_of_loss_t_after_the_stream_stops(keep, action, mode) -> None:
    """src/modules/commander: no setpoint for COM_OF_LOSS_T (1 s) loses the offboard signal
    and COM_OBL_RC_ACT picks the mode (0 Position: wings level at trim airspeed; 5 Hold:
    loiter); a resumed stream does not bring offboard back by itself."""
    pers = px4.Px4Personality(SYSID, AirframeLimits.from_scenario(keep), (0.0, 0.0),
                              com_obl_rc_act=action)
    start = np.array([0.0, 0.0, 0.0, math.radians(20), 17.0, 0.0])
    for k in range(50):  # 5 s of stream, last setpoint at 4.9 s
        pers.receive(rates_target(0.0, 0.5), 0.1 * k, start)
        if k == 12:
            pers.receive(set_mode(6), 1.25, start)
    assert pers.mode == px4.OFFBOARD
    final = fly(pers, start, 4.9, 60.0)
    (lost,) = pers.losses
    assert 4.9 + px4.COM_OF_LOSS_T_S < lost <= 4.9 + px4.COM_OF_LOSS_T_S + 1 / LOOP_HZ + 1e-9
    assert pers.mode == mode and pers.mode_changes[-1] == (lost, mode)
    assert final[4] == pytest.approx(keep.formation.speed_mps, abs=0.3)
    if mode == px4.POSCTL:
        assert final[3] == pytest.approx(0.0, abs=1e-3)  # wings level
    else:
        assert abs(final[3]) > math.radians(5)  # circling
    pers.receive(rates_target(0.0, 0.5), 60.0, final)
    fly(pers, final, 60.0, 61.0)
    assert pers.mode == mode
    with pytest.raises(ValueError, match="COM_OBL_RC_ACT"):
        px4.Px4Personality(SYSID, AirframeLimits.from_scenario(keep), (0.0, 0.0), 3)


@pytest.mark.parametrize("name", ["arduplane", "px4"])
def test_personalities_take_any_values_without_raising(name) -> None:
    """Non-finite setpoints are ignored, commands with them denied; huge ones are clamped by
    the limits: the airframe never gets a non-finite command."""
    pers = make_personality(name, SYSID, _keep(), (0.0, 0.0))
    nan, inf = float("nan"), float("inf")
    for k in range(15):
        pers.receive(rates_target(0.0, 0.5), 0.1 * k, STATE)
    pers.receive(set_mode(GUIDED if name == "arduplane" else 6), 1.45, STATE)
    before = pers.control(1.5, STATE)
    for bad in (nan, inf, -inf):
        for msg in (attitude_target(0.0, 0.5, q=[bad, bad, 0.0, 0.0]),
                    attitude_target(0.1, bad), rates_target(bad, 0.5)):
            pers.receive(msg, 1.5, STATE)
        assert results(pers.receive(set_mode(bad), 1.5, STATE)) == [mavlink.MAV_RESULT_DENIED]
        assert results(pers.receive(change_speed(bad), 1.5, STATE)) == \
            [mavlink.MAV_RESULT_DENIED]
    assert pers.control(1.5, STATE) == before
    pers.receive(rates_target(1e30, 1e30), 1.6, STATE)
    pers.receive(attitude_target(0.0, -1e30, q=[1e30, 1e30, 0.0, 0.0]), 1.6, STATE)
    assert all(math.isfinite(c) for c in pers.control(1.6, STATE))


@pytest.mark.parametrize("name", ["arduplane", "px4"])
def test_adapters_hold_the_bank_the_commands_gave(name: str) -> None:
    """The firmware's roll acceleration 0 means "hold this bank" (the kinematic model, and
    the leader's prediction, keep it). An airframe rolling off by itself is asked back:
    each adapter flies its roll reference, not "the bank and rate it has now"."""
    adapter = make_adapter(name, SYSID, PARAMS)
    adapter.receive(heartbeat(GUIDED if name == "arduplane" else OFFBOARD_CODE), 0.0)
    level = np.array([0.0, 0.0, 0.0, math.radians(20), 15.0, 0.0])
    for k in range(10):  # a second on the reference: 20 deg, no roll rate
        adapter.step(0.1 * k, (0.0, 0.0), level)
    drifting = level.copy()
    drifting[3], drifting[5] = math.radians(24), math.radians(8)  # rolling on by itself
    (msg,) = of_type(adapter.step(1.0, (0.0, 0.0), drifting), "SET_ATTITUDE_TARGET")
    if name == "arduplane":
        assert ap.euler_roll_pitch(msg.q)[0] < drifting[3]  # back toward 20 deg
    else:
        assert msg.body_roll_rate < 0.0  # roll back, against the drift
