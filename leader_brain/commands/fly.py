"""``swarm fly``: the leader on a real link (serial, UDP, TCP), signed, after start-up checks.

    swarm fly --write-plan plan.json [--task keep --seed 0 --set ...]   (on the ground)
    swarm fly --plan plan.json --link serial:/dev/ttyUSB0:57600 --policy keep.onnx [--dry-run]

The leader speaks as component 191 (MAV_COMP_ID_ONBOARD_COMPUTER) of system 1 and signs
every frame with the swarm key (``--key-file``, else $SWARM_KEY_FILE, else the default path).
Before flying it checks the policy against the plan (task, comm variant, layout, limits),
then listens: a silent link, expected sysids not heard, a sysid clash, or an unsigned or
wrongly signed swarm member each stop it with one line and exit code 2. ``--dry-run`` does
everything but send setpoints: it prints each decision's SET_ATTITUDE_TARGET frames instead.
An ``.onnx`` policy needs onnxruntime (the ``[deploy]`` extra); an npz folder only numpy.
A SITL run's ``leader.json`` is also a plan. A ``udpin:`` link replies only to the sender
of a frame correctly signed by the leader's vehicle (system 1, component 1), never to a
stranger's datagram or a replayed frame; ``--peer HOST:PORT`` fixes the peer instead (and
is required with ``--unsigned``). Details: docs/deployment.md.
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
from collections.abc import Iterable
from pathlib import Path
from types import FrameType

from follower_firmware.framing import FramedLink
from follower_firmware.keys import KeyFileError, default_key_path, key_id, signing_for
from follower_firmware.link import (
    COMPANION_LINK,
    Link,
    LinkTimeout,
    SerialLink,
    TcpLink,
    open_link,
)
from leader_brain.errors import UserError
from leader_brain.runtime.brain import Decision
from leader_brain.runtime.controllers import CONTROLLERS
from leader_brain.runtime.fly import (
    FlightPlan,
    StartupError,
    expected_sysids,
    startup_check,
)
from leader_brain.runtime.leader_process import ROLE, LeaderConfig, LeaderProcess
from leader_brain.runtime.policy import (
    ONNX_SUFFIX,
    PolicyFileError,
    check_fits,
    check_limits,
    read_meta,
    resolve_policy_dir,
)
from leader_brain.runtime.policy_check import load_checked_policy


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``fly`` subcommand."""
    p = sub.add_parser("fly", help="fly the swarm's leader on a real link (serial/UDP/TCP)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--plan", type=Path, help="flight plan JSON (mission, target, obstacle)")
    p.add_argument("--write-plan", type=Path, metavar="FILE",
                   help="write the plan of --task/--seed/--set to FILE and exit (needs the "
                   "scenario files: run it on the ground)")
    p.add_argument("--task", default="keep", help="--write-plan: scenario (default: keep)")
    p.add_argument("--seed", type=int, default=0, help="--write-plan: episode seed (default 0)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.FIELD=VALUE", help="--write-plan: scenario override")
    p.add_argument("--link", help="serial:DEV:BAUD, udpin:HOST:PORT, udpout:HOST:PORT or "
                   "tcp:HOST:PORT: the leader vehicle's companion link")
    p.add_argument("--bind-port", type=int, default=0,
                   help="local port of a udpout link (default: any)")
    p.add_argument("--peer", default=None, metavar="HOST:PORT",
                   help="a udpin link's only peer (default: the sender of the first frame "
                   "correctly signed by the leader's vehicle; needed when --unsigned)")
    pilot = p.add_mutually_exclusive_group()
    pilot.add_argument("--policy", help="policy folder (npz), .onnx file, or default")
    pilot.add_argument("--controller", choices=CONTROLLERS, help="a scripted controller")
    p.add_argument("--config-hash", default=None, metavar="HASH",
                   help="refuse a policy whose training config hash is not HASH (the one "
                   "swarm export printed)")
    p.add_argument("--key-file", type=Path, default=None,
                   help="swarm key (default: $SWARM_KEY_FILE or the default key path)")
    p.add_argument("--unsigned", action="store_true",
                   help="talk unsigned (only for SITL runs flown unsigned; never in flight)")
    p.add_argument("--expect", default="1-6",
                   help="sysids that must be heard before flying (default: 1-6)")
    p.add_argument("--silent-s", type=float, default=5.0,
                   help="fail when nothing arrives within this (default 5 s)")
    p.add_argument("--heard-s", type=float, default=10.0,
                   help="fail when an expected sysid is not heard within this after the "
                   "first word (default 10 s)")
    p.add_argument("--listen-s", type=float, default=2.0,
                   help="listen at least this long after the first word before flying, so a "
                   "sysid clash can show (default 2 s)")
    p.add_argument("--clock", choices=("realtime", "lockstep"), default="realtime",
                   help="realtime (real links) or lockstep (a SITL leader) (default: realtime)")
    p.add_argument("--speedup", type=float, default=1.0, help="realtime speed-up (SITL only)")
    p.add_argument("--dry-run", action="store_true",
                   help="send no setpoints: print what would be sent")
    p.add_argument("--decisions", type=int, default=None, metavar="N",
                   help="stop after N decisions (default: fly until stopped)")
    p.add_argument("--counters", type=Path, default=None,
                   help="write the leader's counters (JSON) here at exit")
    p.set_defaults(func=run)


def _write_plan(args: argparse.Namespace) -> int:
    # the scenario files live with the simulation package: only this ground step needs it
    from leader_brain.bridge import mission_from_scenario
    from leader_brain.commands import check_seed, scenario_from_args
    from swarm_sitl.model.scenario import sitl_episode
    check_seed(args.seed)
    sc = scenario_from_args(args.task, args.overrides)
    setup = sitl_episode(sc, args.seed).setup
    plan = FlightPlan(mission_from_scenario(sc), _f3(setup.target[0]), _f3(setup.obstacle[0]),
                      float(setup.ref_heading_rad[0]), sc.comm.variant)
    args.write_plan.write_text(plan.to_json() + "\n")
    print(f"wrote the plan of task {sc.task} seed {args.seed} to {args.write_plan}")
    return 0


def _f3(v: Iterable[float]) -> tuple[float, float, float]:
    a, b, c = (float(x) for x in v)
    return a, b, c


def _policy(args: argparse.Namespace, plan: FlightPlan) -> str | None:
    """The checked policy path, or None when a controller flies."""
    if args.policy is None:
        return None
    m = plan.mission
    try:
        path = (Path(args.policy) if args.policy.endswith(ONNX_SUFFIX)
                else resolve_policy_dir(args.policy, m.task))
        meta = read_meta(path)
        check_fits(meta, m.task, plan.comm_variant)
        check_limits(meta, m.limits)
        load_checked_policy(path, m, m.task)
        if args.config_hash is not None and meta.get("config_hash") != args.config_hash:
            raise PolicyFileError(f"its config hash is {meta.get('config_hash')!r}, not "
                                  f"{args.config_hash!r}: not the policy you exported")
    except PolicyFileError as exc:
        why = str(exc).replace(" (--force flies it anyway)", "")
        raise UserError(f"--policy {args.policy}: {why}") from exc
    return str(path)


def _check_args(args: argparse.Namespace) -> None:
    if args.plan is None or args.link is None:
        raise UserError("give --plan FILE and --link URL (or --write-plan FILE)")
    if args.policy is None and args.controller is None:
        raise UserError("give --policy PATH or --controller NAME")
    if not args.listen_s >= 0:
        raise UserError(f"--listen-s must be >= 0, got {args.listen_s}")
    for name in ("silent_s", "heard_s", "speedup"):
        if not getattr(args, name) > 0:
            raise UserError(f"--{name.replace('_', '-')} must be > 0, got {getattr(args, name)}")
    if args.decisions is not None and args.decisions < 1:
        raise UserError(f"--decisions must be >= 1, got {args.decisions}")


def _key(args: argparse.Namespace) -> Path | None:
    if args.unsigned:
        return None
    path: Path = args.key_file if args.key_file is not None else default_key_path()
    try:
        signing_for(path, ROLE, COMPANION_LINK)  # a key set's link keys, or the one key
    except KeyFileError as exc:
        hint = "" if path.exists() else " (copy the swarm's key here, or point --key-file at it)"
        raise UserError(f"{exc}{hint}") from exc
    return path


def _peer(args: argparse.Namespace) -> tuple[str, int] | None:
    """--peer as (host, port); None when not given. A udpin link without it adopts only a
    sender whose frames pass the signature check, which an unsigned leader cannot do."""
    listens = args.link.partition(":")[0] in ("udpin", "udp")
    if args.peer is None:
        if listens and args.unsigned:
            raise UserError(f"--link {args.link} --unsigned: give --peer HOST:PORT (without "
                            "signing, the link cannot tell its vehicle from a stranger)")
        return None
    host, _, port = args.peer.rpartition(":")
    if not listens:
        raise UserError(f"--peer {args.peer}: only a udpin link takes --peer")
    if not host or not port.isdigit() or not 0 < int(port) <= 65535:
        raise UserError(f"--peer {args.peer}: expected HOST:PORT, e.g. 127.0.0.1:14560")
    return host, int(port)


def _open(args: argparse.Namespace) -> Link:
    peer = _peer(args)
    try:
        link = open_link(args.link, bind_port=args.bind_port, peer=peer, vouched=peer is None)
    except OSError as exc:  # LinkError for a bad URL; the OS's reason for a device or port
        raise UserError(f"--link {args.link}: {exc}") from exc
    return FramedLink(link) if isinstance(link, SerialLink | TcpLink) else link


def _printer(decision_time_s: float, decision: Decision) -> None:
    for sysid, msg in decision:
        a_v, alpha = msg.q[1], msg.q[2]
        print(f"dry-run t={decision_time_s:8.2f} s -> sysid {sysid}: SET_ATTITUDE_TARGET "
              f"roll_rate {msg.body_roll_rate:+.4f} rad/s thrust {msg.thrust:.3f} "
              f"(a_v {a_v:+.3f} m/s^2, alpha_phi {alpha:+.4f} rad/s^2)", flush=True)


def proc_policy_summary(proc: LeaderProcess) -> str:
    """``algo, task T, config HASH`` of the policy the leader flies."""
    meta = getattr(getattr(proc.brain.act, "policy", None), "meta", {})
    return (f"{meta.get('algo', '?')}, task {meta.get('task', '?')}, "
            f"config {meta.get('config_hash', '?')}")


def _stop(signum: int, frame: FrameType | None) -> None:
    raise SystemExit(0)


def run(args: argparse.Namespace) -> int:
    """Check everything that can be checked before the link, then the link, then fly."""
    if args.write_plan is not None:
        return _write_plan(args)
    _check_args(args)
    try:
        expect = expected_sysids(args.expect)
        plan = FlightPlan.read(args.plan)
    except ValueError as exc:
        raise UserError(str(exc)) from exc
    policy = _policy(args, plan)
    key_path = _key(args)
    cfg = LeaderConfig(mission=json.loads(plan.mission.to_json()), target=plan.target,
                       obstacle=plan.obstacle, ref_heading_rad=plan.ref_heading_rad,
                       companion_url=args.link, clock=args.clock, speedup=args.speedup,
                       policy=policy, controller=args.controller,
                       key_file=None if key_path is None else str(key_path),
                       companion_bind_port=args.bind_port,
                       counters_path=None if args.counters is None else str(args.counters))
    try:
        proc = LeaderProcess(cfg, _open(args), _printer if args.dry_run else None,
                             args.decisions)
    except PolicyFileError as exc:
        raise UserError(f"--policy {args.policy}: {exc}") from exc
    signal.signal(signal.SIGTERM, _stop)
    gc.freeze()  # as the SITL leader: keep start-up objects out of the collector's scans
    sg = None if key_path is None else signing_for(key_path, ROLE, COMPANION_LINK)
    key = None if sg is None else sg.key
    try:
        watch = startup_check(proc, expect, args.silent_s, args.heard_s, args.listen_s,
                              args.clock == "lockstep", key,
                              None if sg is None else sg.outgoing)
        for stranger in watch.strangers():
            print(f"swarm fly: ignoring refused frames from sysid {stranger} (not in the swarm)",
                  file=sys.stderr)
        signed = "unsigned" if key is None else f"signed, key {key_id(key)}"
        pilot = (f"policy {policy} ({proc_policy_summary(proc)})" if policy is not None
                 else f"controller {args.controller}")
        print(f"swarm fly: {args.link}: heard sysids {sorted(watch.heard)} ({signed}); "
              f"{pilot}; {'DRY RUN, no setpoints sent' if args.dry_run else 'flying'}",
              flush=True)
        if args.clock == "lockstep":
            proc.run_lockstep()
        else:
            proc.run_realtime()
    except StartupError as exc:
        raise UserError(str(exc)) from exc
    except (LinkTimeout, OSError) as exc:  # the link died in flight: say so in one line
        raise UserError(f"--link {args.link}: {exc}") from exc
    finally:
        proc.close()
    print(f"swarm fly: done; counters {json.dumps(proc.counters())}", file=sys.stderr)
    return 0
