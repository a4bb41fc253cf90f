"""Start and supervise the processes of one SITL run; clean all of them up, always.

Processes: the radio medium (also the lockstep clock), six vehicles and the leader process
(its command line is given by the caller, since this layer may not import ``leader_brain``).
Each child runs in the launcher's process group with ``PR_SET_PDEATHSIG`` = SIGTERM, so
even if the launcher itself is killed outright, the kernel stops the children; normally
the launcher stops them itself: SIGTERM, then SIGKILL after a grace period, then reaps.

The run is over when the radio exits. A radio exit code 0 is success; any other child
that exits first, or the radio failing, ends the run with a message that names the process,
its pid, its exit status (or signal) and the last lines of its log, and a non-zero result.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from swarm_sitl.run_config import HOST, RunConfig

POLL_S = 0.02
GRACE_S = 2.0
"""seconds between SIGTERM and SIGKILL when stopping children"""
SETTLE_S = 3.0
"""seconds the others may take to exit on their own after the radio finished"""
LOG_TAIL_LINES = 8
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
    libc_name = ctypes.util.find_library("c")
    if libc_name is None:
        return
    libc = ctypes.CDLL(libc_name, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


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
    message: str
    failed: str | None = None
    """name of the process that died, if one did"""
    pids: dict[str, int] = field(default_factory=dict)


class Launcher:
    """Starts the radio, the six vehicles and the leader; supervises them to the end."""

    def __init__(self, cfg: RunConfig, config_path: Path, leader_argv: Sequence[str]) -> None:
        self.cfg = cfg
        log_dir = Path(cfg.log_dir)
        py = sys.executable
        conf = str(config_path)
        self.radio = Child("radio", [py, "-m", "swarm_sitl.radio", "--config", conf],
                           log_dir / "radio.log")
        self.children = [self.radio]
        if cfg.autopilot != "native":  # each airframe behind its autopilot, its own process
            for node in range(len(cfg.vehicle_ports)):
                self.children.append(Child(
                    f"autopilot {node + 1}",
                    [py, "-m", "swarm_sitl.airframe", "--config", conf, "--node", str(node)],
                    log_dir / f"autopilot{node + 1}.log"))
        for node in range(len(cfg.vehicle_ports)):
            self.children.append(Child(
                f"vehicle {node + 1}",
                [py, "-m", "swarm_sitl.vehicle", "--config", conf, "--node", str(node)],
                log_dir / f"vehicle{node + 1}.log"))
        self.children.append(Child("leader", list(leader_argv), log_dir / "leader.log"))

    def run(self, on_tick: Callable[[Launcher], None] | None = None) -> LaunchResult:
        """Start everything, wait for the radio to finish, stop the rest. Ctrl-C stops all.

        ``on_tick(launcher)`` is called every poll interval (for a live view).
        """
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        try:
            for child in self.children:
                child.start(env)
            result = self._supervise(on_tick)
        finally:
            self.stop_all()
        return result

    def _supervise(self, on_tick: Callable[[Launcher], None] | None) -> LaunchResult:
        pids = {c.name: c.pid for c in self.children}
        while True:
            code = self.radio.poll()
            if code is not None:
                if code == 0:
                    self._settle()
                    return LaunchResult(True, "run finished", pids=pids)
                return self._death(self.radio, code, pids)
            for child in self.children[1:]:
                code = child.poll()
                if code is not None and not self._radio_finishing():
                    return self._death(child, code, pids)
            if on_tick is not None:
                on_tick(self)
            time.sleep(POLL_S)

    def _radio_finishing(self) -> bool:
        """A child ended: is the radio finishing the run, too?

        Vehicles exit after the radio's FINISH, and the leader's link to its vehicle is
        refused once that vehicle has gone; neither is a failure when the radio then exits 0
        with the summary written. A death mid-flight leaves the radio running (or failing).
        """
        deadline = time.monotonic() + SETTLE_S
        while self.radio.poll() is None and time.monotonic() < deadline:
            time.sleep(POLL_S)
        return self.radio.poll() == 0

    def _settle(self) -> None:
        """After the radio's FINISH the vehicles exit by themselves; give them a moment."""
        deadline = time.monotonic() + SETTLE_S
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
        """SIGTERM every child still running, SIGKILL the stubborn, reap all."""
        running = [c.proc for c in self.children if c.proc is not None and c.poll() is None]
        for proc in running:
            proc.terminate()
        deadline = time.monotonic() + GRACE_S
        for proc in running:
            try:
                proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for child in self.children:
            child.close()
