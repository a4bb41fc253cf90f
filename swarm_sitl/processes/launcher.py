"""Start and supervise the processes of one SITL run; clean all of them up, always.

Processes: the radio medium (also the lockstep clock), six vehicles and the leader process
(its command line is given by the caller, since this layer may not import ``leader_brain``).
Each child runs in the launcher's process group with ``PR_SET_PDEATHSIG`` = SIGTERM, so
even if the launcher itself is killed outright, the kernel stops the children; normally
the launcher stops them itself: SIGTERM, then SIGKILL after a grace period, then reaps.

The run is over when the radio exits (it has written the summary by then). Faults:

* a vehicle or the leader process that dies mid-run (any exit but 0, which a vehicle gives
  only after the radio's FINISH) is reported LOST to the radio at once, and the run goes
  on: the radio drops it, judges the others, and ends the run itself when the leader is
  gone (``swarm_sitl.processes.radio``); its summary says what was lost. Hung processes are the
  radio's and the leader's vehicle's to see, on simulation time.
* the radio dying ends the run with a message that names it, its pid, its exit status (or
  signal) and the last lines of its log, and a non-zero result.
* SIGINT (Ctrl-C) or SIGTERM to the launcher: the radio gets SIGTERM, stops the run where
  it is and writes the summary; then every child is stopped (SIGTERM, so each flushes its
  tlog; SIGCONT too, so a stopped one can) and reaped.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from follower_firmware.process import PORT_TAKEN_EXIT
from swarm_sitl.processes import wire
from swarm_sitl.processes.air_node import tty_link_path
from swarm_sitl.processes.run_config import HOST, RunConfig

POLL_S = 0.02
GRACE_S = 2.0
"""seconds between SIGTERM and SIGKILL when stopping children"""
SETTLE_S = 3.0
"""seconds the others may take to exit on their own after the radio finished"""
REPORT_PERIOD_S = 0.5
"""wall seconds between repeats of the LOST reports to the radio"""
INTERRUPT_WAIT_S = 8.0
"""seconds the radio may take to stop the run and write the summary after SIGTERM"""
LOG_TAIL_LINES = 8
STOPPED_LIMIT_S = 2.0
"""wall seconds the radio may sit stopped (SIGSTOP, a debugger) before the run ends"""
STOP_SIGNALS = {signal.SIGINT, signal.SIGTERM}
PORT_WAIT_S = 60.0
"""companion runs: wall seconds for an airframe to open its autopilot's port"""
_PR_SET_PDEATHSIG = 1


def free_udp_ports(count: int) -> list[int]:
    """``count`` distinct UDP ports on HOST that were free a moment ago."""
    socks, ports = [], []
    try:
        for _ in range(count):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind((HOST, 0))
            socks.append(s)
            ports.append(s.getsockname()[1])
    finally:
        for s in socks:
            s.close()
    return ports


def _die_with_parent() -> None:
    """In the child before exec: get SIGTERM when the launcher dies (Linux), ignore Ctrl-C.

    Ctrl-C reaches the whole foreground process group; the launcher alone handles it and
    stops the children in order, so they do not each die with a traceback.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # the launcher's own handler is not theirs
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)  # held only while it starts us
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return
    libc = ctypes.CDLL(libc_name, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def _stopped_since(pid: int, since: float | None) -> float | None:
    """When a process was first seen stopped (state T or t in /proc), or None if it runs."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None  # gone (its exit is polled), or no /proc
    state = stat[stat.rfind(")") + 2:][:1]
    if state not in ("T", "t"):
        return None
    return time.monotonic() if since is None else since


def describe_exit(code: int) -> str:
    """'exit code 3' or 'killed by SIGKILL'."""
    if code < 0:
        try:
            return f"killed by {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


@dataclass
class Child:
    """One supervised process."""

    name: str
    argv: list[str]
    log_path: Path
    proc: subprocess.Popen[bytes] | None = None
    log_file: BinaryIO | None = None

    def start(self, env: dict[str, str]) -> None:
        """Start it with stdout and stderr going to its log file."""
        self.log_file = open(self.log_path, "wb")  # noqa: SIM115 - closed in close()
        self.proc = subprocess.Popen(self.argv, stdout=self.log_file, stderr=subprocess.STDOUT,
                                     stdin=subprocess.DEVNULL, env=env,
                                     preexec_fn=_die_with_parent)

    @property
    def pid(self) -> int:
        """Process id."""
        assert self.proc is not None
        return self.proc.pid

    def poll(self) -> int | None:
        """Exit status, or None while running."""
        return None if self.proc is None else self.proc.poll()

    def log_tail(self, lines: int = LOG_TAIL_LINES) -> str:
        """The last lines of its output."""
        try:
            text = self.log_path.read_text(errors="replace")
        except FileNotFoundError:
            return ""
        return "\n".join(text.strip().splitlines()[-lines:])

    def close(self) -> None:
        """Close the log file."""
        if self.log_file is not None:
            self.log_file.close()
            self.log_file = None


@dataclass
class LaunchResult:
    """How a run ended."""

    ok: bool
    """the radio ended the run and wrote the summary (which says how the flight went)"""
    message: str
    failed: str | None = None
    """name of the process whose death ended the run (the radio), if one did"""
    pids: dict[str, int] = field(default_factory=dict)
    interrupted: str | None = None
    """the signal that stopped the run (SIGINT, SIGTERM), if one did"""
    port_taken: bool = False
    """a child could not bind a port chosen for it: nothing flew, retry on fresh ports"""
    helpers_lost: dict[str, str] = field(default_factory=dict)
    """helpers (the ground-station router) that died while the run went on, and how: the
    flight is not ended by it, the ground station's view is"""


class Stop(Exception):
    """SIGTERM reached the launcher: stop the run as Ctrl-C does."""


def _raise_stop(signum: int, frame: object) -> None:
    raise Stop(signal.Signals(signum).name)


class Launcher:
    """Starts the radio, the six vehicles and the leader; supervises them to the end."""

    def __init__(self, cfg: RunConfig, config_path: Path,
                 leader_argv: Sequence[str] | None,
                 companion_argvs: Sequence[Sequence[str]] = ()) -> None:
        self.cfg = cfg
        log_dir = Path(cfg.log_dir)
        py = sys.executable
        conf = str(config_path)
        radio_module = "air_radio" if cfg.companions else "radio"
        self.radio = Child("radio", [py, "-m", f"swarm_sitl.processes.{radio_module}",
                                     "--config", conf], log_dir / "radio.log")
        self.children = [self.radio]
        self.airframes = [] if cfg.autopilot == "native" or cfg.companions else [Child(
            f"autopilot {node + 1}",
            [py, "-m", "swarm_sitl.processes.airframe", "--config", conf, "--node", str(node)],
            log_dir / f"autopilot{node + 1}.log") for node in range(len(cfg.vehicle_ports))]
        """with --autopilot: each airframe behind its autopilot, its own process, started
        first (kept out of ``children``, whose order gives the radio's node indices)"""
        self.helpers = [Child(
            "gcs router", [py, "-m", "swarm_sitl.processes.gcs_router", "--config", conf],
            log_dir / "gcs_router.log")] if cfg.router_port else []
        """the ground-station router (``swarm_sitl.processes.gcs_router``), started first and
        stopped with the rest; its death loses the station's view, not the flight"""
        # A companion run's vehicles are its airframes (``air_node``): the firmware is the
        # ``swarm follower`` processes, started once each airframe's port exists.
        vehicle_module, vehicle_log = ("air_node", "autopilot") if cfg.companions \
            else ("vehicle", "vehicle")
        for node in range(len(cfg.vehicle_ports)):
            self.children.append(Child(
                f"vehicle {node + 1}",
                [py, "-m", f"swarm_sitl.processes.{vehicle_module}", "--config", conf,
                 "--node", str(node)],
                log_dir / f"{vehicle_log}{node + 1}.log"))
        self.companions = [Child(f"follower {node + 1}", list(argv),
                                 log_dir / f"follower{node + 1}.log")
                           for node, argv in enumerate(companion_argvs)]
        """companion runs: ``swarm follower`` per UAV, on its airframe's port"""
        if leader_argv is not None:  # None: a leader the user starts (swarm sitl --leader external)
            self.children.append(Child("leader", list(leader_argv), log_dir / "leader.log"))
        self.reported: dict[str, bytes] = {}
        """children reported LOST to the radio, and the report"""
        self.refused_reports = 0
        """report rounds the radio's port refused"""
        self.summary_text: str | None = None
        """the summary the radio sent because it could not write it (a full disk)"""
        self.helpers_lost: dict[str, str] = {}
        """helpers that died during the run, and how (:attr:`LaunchResult.helpers_lost`)"""

    def run(self, on_tick: Callable[[Launcher], None] | None = None) -> LaunchResult:
        """Start everything, wait for the radio to finish, stop the rest. Ctrl-C stops all.

        ``on_tick(launcher)`` is called every poll interval (for a live view).
        """
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        main_thread = threading.current_thread() is threading.main_thread()
        old_term = signal.signal(signal.SIGTERM, _raise_stop) if main_thread else None
        chan = wire.Channel(self.cfg.token_bytes, (HOST, self.cfg.launcher_port), 1 << 16,
                            peer=(HOST, self.cfg.radio_port))
        # Held while the children start (each unblocks them for itself): a stop that comes
        # meanwhile is delivered below, where it is handled, never inside Popen.
        held = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS) if main_thread else None
        try:
            try:
                for child in [*self.helpers, *self.airframes, *self.children]:
                    child.start(env)
                if held is not None:
                    signal.pthread_sigmask(signal.SIG_SETMASK, held)
                    held = None
                failed = self._start_companions(env)
                result = failed if failed is not None else self._supervise(on_tick, chan)
            except (KeyboardInterrupt, Stop) as exc:
                signame = str(exc) if isinstance(exc, Stop) else "SIGINT"
                result = self._interrupt(signame)
        finally:
            if held is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, held)
            if main_thread:
                signal.signal(signal.SIGTERM, old_term)
            chan.close()
            self.stop_all()
        return result

    def _start_companions(self, env: dict[str, str]) -> LaunchResult | None:
        """Start each ``swarm follower`` once its airframe's port exists (its argv names
        it); the result if a port never appeared, else None."""
        for node, child in enumerate(self.companions):
            path = tty_link_path(self.cfg.log_dir, node + 1)
            deadline = time.monotonic() + PORT_WAIT_S
            while not path.exists():
                airframe = self.children[1 + node]
                code = airframe.poll()
                if code is not None or time.monotonic() > deadline:
                    how = "never opened" if code is None else f"exited ({describe_exit(code)})"
                    return LaunchResult(False, f"{airframe.name}: its autopilot's port {how} "
                                        f"within {PORT_WAIT_S:.0f} s; see {airframe.log_path}",
                                        failed=airframe.name,
                                        port_taken=code == PORT_TAKEN_EXIT)
                time.sleep(POLL_S)
            child.start(env)
        return None

    def _supervise(self, on_tick: Callable[[Launcher], None] | None,
                   chan: wire.Channel) -> LaunchResult:
        pids = {c.name: c.pid for c in [*self.helpers, *self.airframes, *self.children,
                                        *self.companions]}
        next_report = 0.0
        stopped_since: float | None = None
        while True:
            self._poll_helpers()
            code = self.radio.poll()
            if code is not None:
                self.summary_text = next((m.text for m, _ in chan.drain()
                                          if m.kind == wire.SUMMARY), None)
                if code == 0:
                    self._settle()
                    return LaunchResult(True, "run finished", pids=pids,
                                        helpers_lost=self.helpers_lost)
                result = self._death(self.radio, code, pids)
                result.helpers_lost = self.helpers_lost
                return result
            taken = [c for c in [*self.airframes, *self.children] if c.poll() == PORT_TAKEN_EXIT]
            if taken:
                return LaunchResult(False, f"{taken[0].name}: a port chosen for it was taken",
                                    failed=taken[0].name, pids=pids, port_taken=True)
            stopped_since = _stopped_since(self.radio.pid, stopped_since)
            if stopped_since is not None and time.monotonic() - stopped_since > STOPPED_LIMIT_S:
                return self._radio_stopped(pids)
            for node, child in enumerate(self.children[1:]):
                code = child.poll()
                if code is None or child.name in self.reported or self._finishing():
                    continue
                # A death just as the radio finishes reaches it too late to count: the
                # radio takes reports only while the flight runs.
                self.reported[child.name] = wire.lost_msg(  # node index; leader is last
                    wire.LAUNCHER, node, f"{describe_exit(code)}, pid {child.pid}")
                next_report = 0.0
            for node, child in [*enumerate(self.airframes), *enumerate(self.companions)]:
                code = child.poll()
                if code is None or code == 0 or child.name in self.reported \
                        or self._finishing():
                    continue  # an airframe exits 0 once its companion closed the port
                self.reported[child.name] = wire.lost_msg(  # its vehicle cannot fly on
                    wire.LAUNCHER, node, f"its {child.name} {describe_exit(code)}")
                next_report = 0.0
            if self.reported and time.monotonic() >= next_report:
                # Repeated (the radio takes each once): a report sent before the radio has
                # bound its socket, when a child dies at start-up, is otherwise lost.
                next_report = time.monotonic() + REPORT_PERIOD_S
                try:
                    for report in self.reported.values():
                        chan.send(report)
                except ConnectionRefusedError:
                    # not up yet (retried next period), or closed at its end (its exit is
                    # polled next)
                    self.refused_reports += 1
            if on_tick is not None:
                on_tick(self)
            time.sleep(POLL_S)

    def _poll_helpers(self) -> None:
        """Note a helper's death once, in its log and :attr:`helpers_lost`: the flight goes
        on without it, but a user must not find the station's view gone without a word."""
        for child in self.helpers:
            code = child.poll()
            if code is None or child.name in self.helpers_lost:
                continue
            how = describe_exit(code)
            if code == PORT_TAKEN_EXIT:
                how += " (a port it serves was taken: see its log)"
            self.helpers_lost[child.name] = f"{how}, pid {child.pid}; log {child.log_path}"

    def _finishing(self) -> bool:
        """Has the radio finished the run? Vehicles exit 0 only after its FINISH.

        After that, a vehicle's exit is the run's end, and so is the leader process's (its
        link to its vehicle is refused once that vehicle has gone), not a fault.
        """
        return any(c.poll() == 0 for c in self.children if c.name.startswith("vehicle"))

    def _interrupt(self, signame: str) -> LaunchResult:
        """Have the radio stop the run and write the summary, then let the vehicles go."""
        pids = {c.name: c.pid for c in self.children if c.proc is not None}
        radio = self.radio.proc
        if radio is not None and radio.poll() is None:
            radio.terminate()
            try:
                radio.wait(INTERRUPT_WAIT_S)
                self._settle()
            except subprocess.TimeoutExpired:
                pass  # stop_all() kills it; the caller writes a summary of its own
        return LaunchResult(False, f"interrupted by {signame}", pids=pids,
                            interrupted=signame)

    def _radio_stopped(self, pids: dict[str, int]) -> LaunchResult:
        """The radio sat stopped: wake it to stop the run and write its summary."""
        radio = self.radio.proc
        assert radio is not None
        radio.terminate()
        radio.send_signal(signal.SIGCONT)
        try:
            radio.wait(INTERRUPT_WAIT_S)
            self._settle()
        except subprocess.TimeoutExpired:
            pass  # stop_all() kills it; the caller writes a summary of its own
        return LaunchResult(False, f"radio (pid {self.radio.pid}) was stopped for more than "
                            f"{STOPPED_LIMIT_S:g} s of wall time (hung)", failed="radio",
                            pids=pids)

    def _settle(self) -> None:
        """After the radio's FINISH the vehicles exit by themselves; give them a moment."""
        deadline = time.monotonic() + SETTLE_S
        for child in self.companions:  # first: their airframes wait for them to let go
            if child.poll() is None and child.proc is not None:
                child.proc.terminate()
        vehicles = [c for c in self.children if c.name.startswith("vehicle")]
        while time.monotonic() < deadline and any(c.poll() is None for c in vehicles):
            time.sleep(POLL_S)

    def _death(self, child: Child, code: int, pids: dict[str, int]) -> LaunchResult:
        time.sleep(0.1)  # let its last log lines land
        tail = child.log_tail()
        msg = f"{child.name} (pid {child.pid}) died: {describe_exit(code)}"
        if tail:
            msg += "\n  its last output:\n    " + tail.replace("\n", "\n    ")
        return LaunchResult(False, msg, failed=child.name, pids=pids)

    def stop_all(self) -> None:
        """SIGTERM every child still running, SIGKILL the stubborn, reap all.

        SIGCONT follows the SIGTERM, so a stopped (hung) child handles it and flushes too.
        """
        every = [*self.helpers, *self.airframes, *self.children, *self.companions]
        running = [c.proc for c in every if c.proc is not None and c.poll() is None]
        for proc in running:
            proc.terminate()
            proc.send_signal(signal.SIGCONT)
        deadline = time.monotonic() + GRACE_S
        for proc in running:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for child in every:
            child.close()
