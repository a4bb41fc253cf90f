"""``swarm sitl``: fly the six UAV processes, the radio and the leader process once."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from follower_firmware.autopilot import AUTOPILOTS
from follower_firmware.keys import KeyFileError
from follower_firmware.link import open_link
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
from leader_brain.runtime.policy import PolicyFileError, load_policy
from leader_brain.sitl.flight import DEFAULT_GCS, LEADERS, FlightSpec, fly
from swarm_sitl.processes.run_config import CLOCKS


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``sitl`` subcommand."""
    p = subparsers.add_parser(
        "sitl", help="software-in-the-loop flight: 6 MAVLink UAV processes + radio + leader",
        description="Fly the swarm in SITL. Each UAV is its own process behind the follower "
        "firmware; a radio process delivers air packets by true range; the leader process "
        "flies the policy (default: the shipped one, else the slot controller). Writes a "
        ".tlog and a JSON summary into the log directory.")
    p.add_argument("--clock", default="lockstep", choices=CLOCKS,
                   help="lockstep: deterministic, as fast as possible; realtime: wall clock "
                   "times --speedup (default: lockstep)")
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
                   help=f"where every vehicle's telemetry goes (default: {DEFAULT_GCS})")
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
                   "companion link with its start-up checks, the deployed path (default: fly "
                   "behind an arduplane / px4 autopilot, process otherwise)")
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


def spec_from_args(args: argparse.Namespace) -> FlightSpec:
    """Validate the arguments into a FlightSpec (UserError on bad input)."""
    check_seed(args.seed)
    check_speedup(args.speedup)
    if args.log_dir is not None:
        _check_log_dir(args.log_dir)
    if args.summary is not None and not args.summary.parent.is_dir():
        raise UserError(f"--summary {args.summary}: no such directory {args.summary.parent}")
    if args.summary is not None and args.summary.is_dir():
        raise UserError(f"--summary {args.summary}: is a directory (give a file name)")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise UserError(f"--duration must be a positive number of seconds, got {args.duration}")
    if not args.gcs.startswith("udpout:"):
        raise UserError(f"--gcs {args.gcs}: expected udpout:HOST:PORT (each of the six "
                        "vehicles sends to it from its own port)")
    try:
        open_link(args.gcs).close()
    except OSError as exc:  # LinkError for a malformed URL, gaierror for an unknown host
        raise UserError(f"--gcs {args.gcs}: {exc}") from exc
    check_backend(args.backend)
    if args.autopilot != "native" and args.clock != "lockstep":
        raise UserError(f"--autopilot {args.autopilot} needs --clock lockstep (the autopilot "
                        "link is exchanged on simulation time)")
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
            load_policy(policy)
        except PolicyFileError as exc:
            raise UserError(f"--policy {args.policy}: {exc}") from exc
    return FlightSpec(
        scenario=scenario, seed=args.seed,
        clock=args.clock, speedup=args.speedup, duration_s=args.duration, policy=policy,
        controller=args.controller, gcs_url=args.gcs, log_dir=args.log_dir,
        pilot_name=None if args.policy in (None, "default") else f"policy {args.policy}",
        summary_path=args.summary, backend=args.backend, signed=not args.unsigned,
        key_file=args.key_file, autopilot=args.autopilot, autopilot_tc_scale=tc_scale,
        leader=args.leader or ("process" if args.autopilot == "native" else "fly"),
    )


def run(args: argparse.Namespace) -> int:
    """Fly once; print the summary and where the outputs are.

    Exit 0 for a flight without faults, whatever its outcome; 1 when a process was lost or
    the radio failed; 130 (SIGINT) or 143 (SIGTERM) when stopped. Faults end with a
    one-line reason; the summary and the tlog are written in every case.
    """
    try:
        flight = fly(spec_from_args(args))
    except KeyFileError as exc:
        raise UserError(str(exc)) from exc
    if flight.summary is not None and flight.summary.get("steps") is not None:
        print(json.dumps({k: flight.summary[k] for k in flight.summary
                          if k not in ("vehicles", "radio", "leader", "lost")}, indent=2))
    print(f"pilot:   {flight.pilot}")
    print(f"summary: {flight.summary_path}")
    print(f"tlog:    {flight.tlog_path}")
    print(f"logs:    {flight.log_dir}")
    if not flight.result.ok and flight.result.failed is not None:
        print(f"swarm sitl: {flight.result.message}", file=sys.stderr)
    elif flight.reason is not None:
        print(f"swarm sitl: {flight.reason}", file=sys.stderr)
    return flight.exit_code
