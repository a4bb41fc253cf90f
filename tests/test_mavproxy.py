"""MAVProxy itself (the dev dependency) against the firmware: what a user's ground station shows.

MAVProxy runs as its own process, driven through its console on stdin, its output read back;
the vehicle side is a short realtime SITL flight, or one firmware node whose clock runs fast
enough to pass through the failsafe modes within seconds.
"""

from __future__ import annotations

import os
import queue
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from follower_firmware.keys import new_key
from follower_firmware.link import Link, LinkTimeout, open_link
from follower_firmware.messages import encode_setpoint
from follower_firmware.node import FirmwareNode
from follower_firmware.params import PARAM_ORDER, READ_ONLY, FirmwareParams, Home
from leader_brain.sitl.flight import Flight, FlightSpec, fly
from swarm_sitl.model.config import load_scenario
from swarm_sitl.processes.launcher import free_udp_ports

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
STATE = np.array([200.0, -380.0, np.pi / 2, 0.0, 15.0, 0.0])
LINK = re.compile(r"link 1 OK \((\d+) packets, .*, (\d+) lost, ([\d.]+)% loss")
WAYPOINTS = "QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.16523\t584\t1\n" \
            "1\t0\t3\t16\t0\t0\t0\t0\t-35.36\t149.166\t100\t1\n"


class MavProxy:
    """A MAVProxy process listening on ``udpin:127.0.0.1:PORT``, its console on a pipe."""

    def __init__(self, port: int, home: Path) -> None:
        if not MAVPROXY.exists():
            pytest.fail(f"{MAVPROXY} is missing: install the dev extra (pip install -e '.[dev]')")
        env = dict(os.environ, HOME=str(home))  # no user's ~/.mavinit.scr or ~/.mavproxy
        self.proc = subprocess.Popen(
            [sys.executable, str(MAVPROXY), f"--master=udpin:127.0.0.1:{port}",
             f"--state-basedir={home}"], cwd=home, env=env, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        self.lines: list[tuple[float, str]] = []
        self._new: queue.Queue[tuple[float, str]] = queue.Queue()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self._new.put((time.monotonic(), line.rstrip()))

    def send(self, command: str) -> None:
        """Type one console command."""
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float) -> tuple[float, re.Match[str]]:
        """(monotonic time, match) of the next output line matching ``pattern``."""
        deadline = time.monotonic() + timeout_s
        regex = re.compile(pattern)
        while time.monotonic() < deadline:
            try:
                stamp, line = self._new.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                break
            self.lines.append((stamp, line))
            found = regex.search(line)
            if found:
                return stamp, found
        tail = "\n".join(line for _, line in self.lines[-30:])
        raise AssertionError(f"MAVProxy never printed /{pattern}/ in {timeout_s} s; "
                             f"last lines:\n{tail}")

    def drain(self, wait_s: float) -> list[str]:
        """Everything printed within the next ``wait_s`` seconds."""
        end = time.monotonic() + wait_s
        while True:
            try:
                self.lines.append(self._new.get(timeout=max(0.0, end - time.monotonic())))
            except queue.Empty:
                return [line for _, line in self.lines]

    def close(self) -> None:
        """Stop MAVProxy (it ignores end of input on a pipe)."""
        self.proc.terminate()
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)


@pytest.mark.slow
def test_mavproxy_on_a_realtime_flight_no_loss_guided_fast_params_mission_refused(
        tmp_path: Path) -> None:
    port = free_udp_ports(1)[0]
    key_path = tmp_path / "swarm.key"
    new_key(key_path)
    (tmp_path / "wp.txt").write_text(WAYPOINTS)
    out: list[Flight] = []
    spec = FlightSpec(scenario=load_scenario("keep"), seed=2, controller="slot",
                      clock="realtime", speedup=1.0, duration_s=24.0,
                      gcs_url=f"udpout:127.0.0.1:{port}", log_dir=tmp_path / "run",
                      key_file=key_path)
    mp = MavProxy(port, tmp_path)
    flight = threading.Thread(target=lambda: out.append(fly(spec)), daemon=True)
    flight.start()
    try:
        mp.expect(r"Detected vehicle \d+:1", 30.0)
        mp.expect(r"Mode GUIDED", 5.0)
        for _ in range(6):
            _, got = mp.expect(r"Received (\d+) parameters", 10.0)
            assert int(got.group(1)) == len(PARAM_ORDER)
        mp.send(f"signing key {key_path.read_text().strip()}")  # MAVProxy's writes are signed
        mp.expect(r"Setup signing key", 5.0)
        mp.send(f"wp load {tmp_path / 'wp.txt'}")
        mp.expect(r"Got MISSION_ACK: TYPE_MISSION: UNSUPPORTED", 5.0)
        mp.send("param set D_COM_M 50")  # read-only: refused, and said why once
        mp.expect(r"AP: PARAM_SET D_COM_M rejected: D_COM_M is read-only", 5.0)
        mp.drain(3.5)  # MAVProxy retries a set that did not take for 3 s
        mp.send("link")
        _, link = mp.expect(LINK.pattern, 5.0)
        lines = mp.drain(0.2)
    finally:
        mp.close()
    flight.join(60)
    assert out and out[0].result.ok, out and out[0].result.message
    start = mp.lines[0][0] if mp.lines else 0.0
    print("\n".join(f"{stamp - start:6.3f} s  {line}" for stamp, line in mp.lines))
    detected = {int(m.group(1)) for line in lines
                if (m := re.search(r"Detected vehicle (\d+):1", line))}
    assert detected == {1, 2, 3, 4, 5, 6}
    # Each vehicle's parameters within 0.5 s (wall clock) of MAVProxy's detecting it. Which
    # vehicle a "Received" line is for, MAVProxy says in the file it then saves them to:
    # mav_N_1.parm, or mav.parm for system 1.
    found = {int(m.group(1)): stamp for stamp, line in mp.lines
             if (m := re.search(r"Detected vehicle (\d+):1", line))}
    complete = {int(m.group(1) or 1): stamp for stamp, line in mp.lines
                # MAVProxy's prompt may follow on the same line ("...mav.parmGUIDED>")
                if (m := re.search(r"Saved \d+ parameters to .*mav(?:_(\d+)_1)?\.parm", line))}
    delays_s = {sysid: complete[sysid] - found[sysid] for sysid in sorted(found)}
    print("parameters after detection (s):",
          " ".join(f"{sysid}: {d:.3f}" for sysid, d in delays_s.items()))
    assert max(delays_s.values()) <= 0.5, delays_s
    packets, lost, loss_pct = int(link.group(1)), int(link.group(2)), float(link.group(3))
    assert packets > 500 and lost == 0 and loss_pct == 0.0
    assert not [line for line in lines if "FTP" in line and "timed out" in line]
    # MAVProxy may print its mode prompt ("GUIDED> ") in front of a line
    reasons = [re.sub(r"^\w+> ", "", line) for line in lines if "D_COM_M rejected" in line]
    assert reasons == [f"AP: PARAM_SET D_COM_M rejected: D_COM_M is read-only: "
                       f"{READ_ONLY['D_COM_M']}"]
    assert sum("refused mission upload" in line for line in lines) == 1
    assert not [line for line in lines if "CIRCLE" in line or "STABILIZE" in line]
    # the flight's own log, in the order sent: no vehicle shows a sequence gap in it either
    loss = subprocess.run([sys.executable, str(MAVPROXY.with_name("mavloss.py")),
                           str(out[0].tlog_path)], capture_output=True, text=True, check=True,
                          timeout=60).stdout
    assert re.search(r"Total: \d+ packets, 0 lost 0.0%", loss), loss


def _exchange(node: FirmwareNode, link: Link, frames: list[bytes], now_s: float) -> None:
    """Send the node's frames to MAVProxy, and hand it what MAVProxy sent within 25 ms."""
    for frame in frames:
        try:
            link.send(frame)
        except ConnectionRefusedError:
            return  # MAVProxy's socket is not bound yet: its heartbeat wait hears the next
    try:
        node.receive_gcs(link.recv(0.025), now_s)
    except (LinkTimeout, ConnectionRefusedError):
        return  # nothing from MAVProxy in this slice
    for frame in node.flush(now_s).gcs:
        link.send(frame)


def _modes_shown(lines: list[str]) -> list[str]:
    """The modes MAVProxy named, in order: its "Mode X" lines and its "X>" console prompt."""
    shown: list[str] = []
    for line in lines:
        for name in re.findall(r"\b([A-Z]+)> |^Mode ([A-Z]+)$", line):
            mode = name[0] or name[1]
            if mode != "MAV" and (not shown or shown[-1] != mode):
                shown.append(mode)
    return shown


@pytest.mark.slow
def test_mavproxy_names_the_failsafe_modes_of_a_silent_leader(tmp_path: Path) -> None:
    """No setpoints: GUIDED, FBWB after FS_SHORT_S, CIRCLE after FS_LONG_S, as MAVProxy says."""
    port = free_udp_ports(1)[0]
    node = FirmwareNode(2, FirmwareParams(), Home())
    mp = MavProxy(port, tmp_path)
    try:
        with open_link(f"udpout:127.0.0.1:{port}") as link:
            now_s, modes = 0.0, []
            t0 = time.monotonic()
            while len(modes) < 3 and time.monotonic() - t0 < 30.0:
                now_s += 0.1 if modes else 0.025  # 4x once MAVProxy has seen the vehicle
                if not modes:  # the leader holds it in GUIDED until MAVProxy is up
                    node.receive_companion(encode_setpoint(
                        2, 0.0, 0.0, 0.0, node.params, time_boot_ms=round(now_s * 1000)), now_s)
                _exchange(node, link, node.update(now_s, STATE).gcs, now_s)
                lines = mp.drain(0.0)
                modes = _modes_shown(lines)
    finally:
        mp.close()
    assert modes == ["GUIDED", "FBWB", "CIRCLE"], "\n".join(lines)
