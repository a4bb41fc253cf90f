"""``swarm sitl``: fly the six UAV processes, the radio and the leader process once."""

from __future__ import annotations

import argparse
import json
import math
import os
import shlex
import socket
import sys
from pathlib import Path

from follower_firmware.autopilot import AUTOPILOTS
from follower_firmware.dec_actor import is_dec_policy, load_dec_policy
from follower_firmware.keys import KeyFileError
from follower_firmware.link import open_link
from follower_firmware.swarm import NUM_UAVS
from leader_brain.bridge import mission_from_scenario
from leader_brain.commands import (
    add_backend_arg,
    add_force_arg,
    add_scenario_args,
    check_backend,
    check_seed,
    check_speedup,
    policy_for_scenario,
    scenario_from_args,
)
from leader_brain.errors import UserError
from leader_brain.runtime.controllers import CONTROLLERS
from leader_brain.runtime.dec_baseline import DecSlotBaseline
from leader_brain.runtime.policy import PolicyFileError, check_limits
from leader_brain.runtime.policy_check import load_checked_policy
from leader_brain.sitl.flight import DEFAULT_GCS, EXTERNAL_WAIT_S, LEADERS, FlightSpec, fly
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.config_domains import show
from swarm_sitl.processes.gcs_router import tcp_port, udp_port
from swarm_sitl.processes.run_config import CLOCKS, END_ON, HOST

DEFAULT_TCP_BASE = 5760
"""ArduPilot SITL's SERIAL0 of instance 0 (instance i: 5760 + 10 i)"""
DEFAULT_UDP_BASE = 14560
"""vehicle sysid N on UDP 14560 + N (14561 ... 14566)"""


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``sitl`` subcommand."""
    p = subparsers.add_parser(
        "sitl", help="software-in-the-loop flight: 6 MAVLink UAV processes + radio + leader",
        description="Fly the swarm in SITL. Each UAV is its own process behind the follower "
        "firmware; a radio process delivers air packets by true range; the leader process "
        "flies the policy (default: the shipped one, else the slot controller). Writes a "
        ".tlog and a JSON summary into the log directory.")
    p.add_argument("--clock", default=None, choices=CLOCKS,
                   help="lockstep: deterministic, as fast as possible; realtime: wall clock "
                   "times --speedup (default: lockstep; behind --autopilot arduplane|px4 "
                   "realtime, which flies swarm follower processes, while lockstep flies "
                   "the same firmware inside the SITL's vehicle processes)")
    p.add_argument("--speedup", type=float, default=1.0,
                   help="realtime clock: simulation seconds per wall second (default: 1)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="simulation seconds to fly at most (default: max_steps * dt)")
    pilot = p.add_mutually_exclusive_group()
    pilot.add_argument("--policy", default=None, metavar="PATH",
                       help="exported policy folder "
                       "(default: the task's shipped policy, else the slot controller)")
    pilot.add_argument("--controller", default=None, choices=CONTROLLERS,
                       help="scripted controller instead of a policy")
    p.add_argument("--seed", type=int, default=0, help="episode seed (default: 0)")
    p.add_argument("--gcs", default=DEFAULT_GCS, metavar="URL",
                   help="the aggregate ground station: all six vehicles send to it from one "
                   "address, and what it sends back is routed by target system (default: "
                   f"{DEFAULT_GCS})")
    p.add_argument("--gcs-tcp", type=int, default=DEFAULT_TCP_BASE, metavar="PORT",
                   help="vehicle sysid N's own TCP endpoint is PORT + 10 (N - 1), as ArduPilot's "
                   f"multi-vehicle SITL (default: {DEFAULT_TCP_BASE}; 0: none)")
    p.add_argument("--gcs-udp", type=int, default=DEFAULT_UDP_BASE, metavar="PORT",
                   help="vehicle sysid N's own UDP endpoint is PORT + N, a udpin server that "
                   f"streams to whoever sent to it last (default: {DEFAULT_UDP_BASE}; 0: none)")
    p.add_argument("--key-file", type=Path, default=None, metavar="FILE",
                   help="the swarm's signing key, created on first use (default: "
                   "$SWARM_KEY_FILE or ~/.config/swarm-sitl/swarm.key)")
    p.add_argument("--unsigned", action="store_true",
                   help="fly without MAVLink 2 signing (to measure its cost; anyone on the "
                   "machine can then steer the swarm)")
    p.add_argument("--summary", type=Path, default=None, metavar="FILE",
                   help="summary JSON path (default: LOG_DIR/summary.json)")
    p.add_argument("--log-dir", type=Path, default=None, metavar="DIR",
                   help="run directory (default: runs/sitl-DATE-TIME)")
    p.add_argument("--end-on", default="none", choices=END_ON,
                   help="comm_failure: end the flight when the swarm splits, as the env does "
                   "(parity runs); none: a split is an event, the swarm flies on and may "
                   "heal (default: none)")
    p.add_argument("--kill", dest="kills", action="append", default=[], metavar="SYSID@T",
                   help="fault drill: SIGKILL vehicle SYSID at T s of flight time "
                   "(repeatable)")
    add_backend_arg(p)
    p.add_argument("--autopilot", default="native", choices=AUTOPILOTS,
                   help="native: the firmware drives the simulated vehicle; arduplane / px4: "
                   "each vehicle sits behind that autopilot's personality in its own process "
                   "and the firmware talks MAVLink to it over a pty as a companion computer "
                   "(component 191); lockstep only (default: native)")
    p.add_argument("--autopilot-tc-scale", type=float, default=1.0, metavar="X",
                   help="the autopilot personalities' attitude loops X times slower than "
                   "their defaults, which the adapters assume (0.5: twice as fast); "
                   "default 1")
    p.add_argument("--leader", choices=LEADERS, default=None,
                   help="process: the SITL leader process; fly: `swarm fly` on the leader's "
                   "companion link with its start-up checks, the deployed path; external: the "
                   "run prints the `swarm fly` command and waits for you to start it (with "
                   "--dry-run, say) (default: fly behind an arduplane / px4 autopilot, process "
                   "otherwise)")
    add_scenario_args(p)
    add_force_arg(p)
    p.set_defaults(func=run)


def _check_log_dir(log_dir: Path) -> None:
    """UserError unless ``log_dir`` is, or can be created as, a writable directory."""
    if log_dir.exists() and not log_dir.is_dir():
        raise UserError(f"--log-dir {log_dir}: exists and is not a directory")
    existing = next(p for p in (log_dir, *log_dir.absolute().parents) if p.exists())
    if not existing.is_dir():
        raise UserError(f"--log-dir {log_dir}: {existing} is a file, not a directory")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise UserError(f"--log-dir {log_dir}: {existing} is not writable")


def _check_endpoints(tcp_base: int, udp_base: int) -> None:
    """UserError unless every per-vehicle endpoint port is in range and free now."""
    for flag, base, last in (("--gcs-tcp", tcp_base, tcp_port(tcp_base, NUM_UAVS)),
                             ("--gcs-udp", udp_base, udp_port(udp_base, NUM_UAVS))):
        if base and not (1024 <= base and last <= 65535):
            raise UserError(f"{flag} {base}: the six ports must lie in 1024..65535 "
                            f"(the last would be {last}); 0 turns them off")
    kinds = [(socket.SOCK_STREAM, tcp_port(tcp_base, n), "--gcs-tcp", tcp_base)
             for n in range(1, NUM_UAVS + 1) if tcp_base]
    kinds += [(socket.SOCK_DGRAM, udp_port(udp_base, n), "--gcs-udp", udp_base)
              for n in range(1, NUM_UAVS + 1) if udp_base]
    for kind, port, flag, base in kinds:
        with socket.socket(socket.AF_INET, kind) as sock:
            try:
                sock.bind((HOST, port))
            except OSError as exc:
                raise UserError(f"{flag} {base}: port {port} is taken ({exc.strerror}; "
                                f"another swarm sitl or ArduPilot SITL?): give {flag} "
                                "another PORT, or 0") from exc


def parse_kill(text: str) -> tuple[int, float]:
    """``4@15`` -> (4, 15.0); UserError naming what was written otherwise."""
    sysid, sep, t_s = text.partition("@")
    try:
        out = (int(sysid), float(t_s))
    except ValueError:
        out = (0, math.nan)
    if not sep or not (1 <= out[0] <= 6 and math.isfinite(out[1]) and out[1] >= 0):
        raise UserError(f"--kill {text[:80]}: expected SYSID@SECONDS with SYSID 1..6 and "
                        "SECONDS >= 0, e.g. --kill 4@15")
    return out


def _check_summary(path: Path) -> None:
    """UserError unless the summary can be written there: checked before the flight, not
    found out after it."""
    if not path.parent.is_dir():
        raise UserError(f"--summary {show(str(path))}: no such directory "
                        f"{show(str(path.parent))}")
    if path.is_dir():
        raise UserError(f"--summary {show(str(path))}: is a directory (give a file name)")
    existed = path.exists()
    try:  # opened as the radio will open it (the permission bits say nothing to root)
        os.close(os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644))
    except OSError as exc:
        raise UserError(f"--summary {show(str(path))}: cannot be written "
                        f"({exc.strerror or exc})") from exc
    if not existed:
        path.unlink()


def spec_from_args(args: argparse.Namespace) -> FlightSpec:
    """Validate the arguments into a FlightSpec (UserError on bad input)."""
    check_seed(args.seed)
    check_speedup(args.speedup)
    try:
        if args.log_dir is not None:
            _check_log_dir(args.log_dir)
        if args.summary is not None:
            _check_summary(args.summary)
    except OSError as exc:  # a name too long, a loop of links: the path itself is bad
        raise UserError(f"{show(str(exc.filename or ''))}: {exc.strerror or exc}") from exc
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
    if not args.gcs.startswith("udpout:"):
        raise UserError(f"--gcs {args.gcs}: expected udpout:HOST:PORT (the six "
                        "vehicles' aggregate is sent there)")
    try:
        open_link(args.gcs).close()
    except OSError as exc:  # LinkError for a malformed URL, gaierror for an unknown host
        raise UserError(f"--gcs {args.gcs}: {exc}") from exc
    check_backend(args.backend)
    if args.clock is None:
        args.clock = "lockstep" if args.autopilot == "native" else "realtime"
    if args.autopilot != "native" and args.clock == "realtime":
        _check_companions(args)
    tc_scale = args.autopilot_tc_scale
    if not (math.isfinite(tc_scale) and 0.1 <= tc_scale <= 10):
        raise UserError(f"--autopilot-tc-scale must be a number in [0.1, 10], got {tc_scale}")
    if tc_scale != 1.0 and args.autopilot == "native":
        raise UserError("--autopilot-tc-scale needs --autopilot arduplane or px4")
    scenario = scenario_from_args(args.task, args.overrides)
    policy = None
    if args.policy is not None:
        policy = str(policy_for_scenario(args.policy, scenario, args.force))
        try:  # the leader process loads it again; a damaged file should fail here, not there
            if is_dec_policy(policy):
                _check_dec(args, scenario, policy)
            else:
                load_checked_policy(policy, mission_from_scenario(scenario))
        except PolicyFileError as exc:
            raise UserError(f"--policy {args.policy}: {exc}") from exc
    _check_endpoints(args.gcs_tcp, args.gcs_udp)  # last: the ports must be free at launch
    return FlightSpec(
        scenario=scenario, seed=args.seed,
        clock=args.clock, speedup=args.speedup, duration_s=args.duration, policy=policy,
        controller=args.controller, gcs_url=args.gcs, log_dir=args.log_dir,
        pilot_name=None if args.policy in (None, "default") else f"policy {args.policy}",
        summary_path=args.summary, backend=args.backend, signed=not args.unsigned,
        key_file=args.key_file, autopilot=args.autopilot, autopilot_tc_scale=tc_scale,
        gcs_tcp_base=args.gcs_tcp, gcs_udp_base=args.gcs_udp,
        leader=args.leader or ("process" if args.autopilot == "native" else "fly"),
        end_on=args.end_on, kill_at=tuple(parse_kill(k) for k in args.kills),
    )


def _check_companions(args: argparse.Namespace) -> None:
    """Behind an autopilot in realtime the UAVs are ``swarm follower`` processes and the
    leader ``swarm fly``, on the wall clock, signed (one line otherwise)."""
    if args.speedup != 1.0:
        raise UserError(f"--speedup {args.speedup:g}: swarm follower processes (--autopilot "
                        f"{args.autopilot} in realtime) run on the wall clock; use --speedup 1 "
                        "or --clock lockstep")
    if args.unsigned:
        raise UserError(f"--unsigned: swarm follower processes (--autopilot {args.autopilot} "
                        "in realtime) fly signed; drop it or use --clock lockstep")
    if args.leader == "process":
        raise UserError(f"--leader process: behind swarm follower processes (--autopilot "
                        f"{args.autopilot} in realtime) the leader is swarm fly; use --leader "
                        "fly or external, or --clock lockstep")
    if args.kills:
        raise UserError(f"--kill: fault drills fly with --clock lockstep behind --autopilot "
                        f"{args.autopilot}")


def _check_dec(args: argparse.Namespace, scenario: Scenario, policy: str) -> None:
    """A dec policy flies each actor on its own host: the native vehicles, the ideal radio
    the env trains it on, limits the firmware accepts and, for a residual, a task whose slot
    commands each UAV can compute (one line each otherwise)."""
    if args.autopilot != "native":
        raise UserError(f"--policy {args.policy}: a decentralized policy runs each follower's "
                        f"actor in its vehicle process: --autopilot native only, got "
                        f"{args.autopilot!r}")
    if args.leader not in (None, "process"):
        raise UserError(f"--policy {args.policy}: a decentralized policy's leader actor runs "
                        f"in the leader process: --leader process only, got {args.leader!r}")
    radio = scenario.comm.radio
    if radio.lossy or radio.delayed:
        raise UserError(f"--policy {args.policy}: a decentralized policy flies the ideal "
                        "radio only (comm.loss_prob and comm.latency_s 0), as it was trained")
    dec = load_dec_policy(policy)
    check_limits(dec.meta, scenario.model.limits)
    if dec.residual:
        try:
            DecSlotBaseline(mission_from_scenario(scenario))
        except ValueError as exc:
            raise UserError(f"--policy {args.policy}: {exc}") from exc


def _announce(words: list[str]) -> None:
    """Tell the user the external leader's command (--leader external)."""
    print(f"swarm sitl: waiting for the leader; within {EXTERNAL_WAIT_S:.0f} s, in another "
          f"terminal, run (add --dry-run to print its setpoints instead of sending them):\n"
          f"  {shlex.join(words)}", flush=True)


def run(args: argparse.Namespace) -> int:
    """Fly once; print the summary and where the outputs are.

    Exit 0 for a flight without faults, whatever its outcome; 1 when a process was lost or
    the radio failed; 130 (SIGINT) or 143 (SIGTERM) when stopped. Faults end with a
    one-line reason; the summary and the tlog are written in every case.
    """
    spec = spec_from_args(args)
    try:
        flight = fly(spec, announce=_announce)
    except KeyFileError as exc:
        raise UserError(str(exc)) from exc
    except OSError as exc:  # the run directory could not even be prepared (a full disk)
        raise UserError(f"--log-dir {spec.log_dir or 'runs/'}: {exc.strerror or exc} "
                        f"({exc.filename})") from exc
    if flight.disk_error is not None:
        # the file could not be written: the whole summary goes to the user instead
        print(json.dumps(flight.summary, indent=2, sort_keys=True))
        print(f"swarm sitl: {flight.disk_error}", file=sys.stderr)
        return 1
    if flight.summary is not None and flight.summary.get("steps") is not None:
        print(json.dumps({k: flight.summary[k] for k in flight.summary
                          if k not in ("vehicles", "radio", "leader", "lost")}, indent=2))
    print(f"pilot:   {flight.pilot}")
    print(f"summary: {flight.summary_path}")
    print(f"tlog:    {flight.tlog_path}")
    print(f"logs:    {flight.log_dir}")
    for name, how in flight.result.helpers_lost.items():
        print(f"swarm sitl: the {name} died during the flight ({how}): no ground station "
              "saw the rest of it", file=sys.stderr)
    if not flight.result.ok and flight.result.failed is not None:
        print(f"swarm sitl: {flight.result.message}", file=sys.stderr)
    elif flight.reason is not None:
        print(f"swarm sitl: {flight.reason}", file=sys.stderr)
    return flight.exit_code
