"""``swarm bench sitl``: SITL speed and setpoint transit time, beside the in-process env.

Three figures from one invocation:

* lockstep realtime factor: simulation seconds per wall second of whole lockstep flights of
  the six UAV processes + radio + leader (the radio times from the first tick to the end,
  so process start-up is excluded; it is reported separately); target >= 50x;
* realtime transit: with no configured radio latency, the time from the leader process
  writing a SET_ATTITUDE_TARGET to the addressed follower's process receiving it from the
  radio, split into one hop and relayed (two or more hops); the clock is
  ``time.monotonic_ns`` (system-wide on Linux); targets median < 1 ms, p99 < 5 ms;
* the peers: the in-process env core (``leader_brain.learning.core.FormationCore``, one
  episode, same scenario, seed and controller) stepping the same flight, as a realtime
  factor; and the machine's floor for the transit figure, the one-way time (half the round
  trip) of a bare UDP ping between two Python processes on loopback, measured in the same
  run. A setpoint crosses three such process hops to a one-hop follower (leader, leader's
  vehicle, radio, follower) and five to a relayed one.

The lockstep and realtime flights are flown signed (the SITL default) and again unsigned,
and both sets of figures are printed side by side: what MAVLink 2 signing costs.
"""

from __future__ import annotations

import argparse
import json
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from leader_brain.learning.core import FormationCore
from leader_brain.runtime.controllers import make_controller
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import Scenario, load_scenario

LOCKSTEP_TARGET_X = 50.0
JSBSIM_TARGET_X = 30.0
"""lockstep target with one JSBSim FDM per vehicle"""
MEDIAN_TARGET_MS = 1.0
P99_TARGET_MS = 5.0


def _check(args: argparse.Namespace) -> None:
    if args.seeds < 1:
        raise ValueError(f"--seeds must be >= 1, got {args.seeds}")
    if not args.rt_duration > 2.0:
        raise ValueError(f"--rt-duration must exceed 2 s, got {args.rt_duration}")
    if not 0 < args.rt_speedup <= 20:
        raise ValueError(f"--rt-speedup must be in (0, 20], got {args.rt_speedup}")


def env_realtime_factor(seed: int, controller: str) -> dict[str, Any]:
    """The in-process env core flying the same episode: simulation s per wall s."""
    sc = load_scenario("keep")
    core = FormationCore(sc, 1)
    core.reset(seed=seed)
    ctl = make_controller(controller, core.mission)
    steps = 0
    start = time.perf_counter()
    for _ in range(sc.max_steps):
        res = core.step(ctl(core.view()))
        steps += 1
        if res.terminated[0] or res.truncated[0]:
            break
    wall = time.perf_counter() - start
    return {"steps": steps, "wall_time_s": wall,
            "realtime_factor": steps * sc.model.dt_s / wall}


_ECHO = """
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
sys.stdout.write(str(s.getsockname()[1]) + "\\n")
sys.stdout.flush()
while True:
    data, addr = s.recvfrom(64)
    if data == b"stop":
        break
    s.sendto(data, addr)
"""


def loopback_floor(pings: int = 300, gap_s: float = 0.003) -> dict[str, Any]:
    """One-way UDP time between two Python processes: half the ping round trip, in ms."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        port = int(echo.stdout.readline())  # type: ignore[union-attr]
        one_way = []
        for _ in range(pings):
            t0 = time.monotonic_ns()
            sock.sendto(b"ping", ("127.0.0.1", port))
            if not select.select([sock], [], [], 1.0)[0]:
                raise RuntimeError("loopback echo process did not answer within 1 s")
            sock.recvfrom(64)
            one_way.append((time.monotonic_ns() - t0) / 2e6)
            time.sleep(gap_s)
        sock.sendto(b"stop", ("127.0.0.1", port))
        echo.wait(5)
    finally:
        sock.close()
        if echo.poll() is None:
            echo.kill()
            echo.wait()
    return _stats(one_way)


def transit_times(log_dir: Path) -> dict[str, list[float]]:
    """Setpoint transit times in ms, by 'one_hop' / 'relayed', from a transit-logged run."""
    sent = json.loads((log_dir / "transit_leader.json").read_text())
    by_key = {}
    for crc, length, t_ns, sysid in sent:
        by_key[(crc, length, sysid)] = t_ns
    out: dict[str, list[float]] = {"one_hop": [], "relayed": []}
    for path in sorted(log_dir.glob("transit_vehicle*.json")):
        sysid = int(path.stem.removeprefix("transit_vehicle"))
        for crc, length, t_ns, hops in json.loads(path.read_text()):
            t0 = by_key.get((crc, length, sysid))
            if t0 is not None:
                out["one_hop" if hops <= 1 else "relayed"].append((t_ns - t0) / 1e6)
    return out


def _stats(values_ms: list[float]) -> dict[str, Any]:
    if not values_ms:
        return {"count": 0, "median_ms": None, "p99_ms": None, "max_ms": None}
    arr = np.asarray(values_ms)
    return {"count": int(arr.size), "median_ms": float(np.median(arr)),
            "p99_ms": float(np.percentile(arr, 99)), "max_ms": float(arr.max())}


def lockstep_flights(sc: Scenario, seeds: int, controller: str, backend: str, tmp: Path,
                     signed: bool) -> list[dict[str, Any]]:
    """Lockstep flights of seeds 0..seeds-1 on ``backend``: outcome, steps, speed."""
    tag = f"{backend}-{'signed' if signed else 'unsigned'}"
    out = []
    for seed in range(seeds):
        started = time.monotonic()
        flight = fly(FlightSpec(scenario=sc, seed=seed, controller=controller,
                                gcs_url="udpout:127.0.0.1:9", backend=backend, signed=signed,
                                log_dir=tmp / f"lockstep-{tag}{seed}"))
        total = time.monotonic() - started
        if flight.exit_code != 0 or flight.summary is None:
            raise RuntimeError(f"lockstep flight seed {seed} ({tag}) failed: {flight.reason}")
        s = flight.summary
        out.append({"seed": seed, "outcome": s["outcome"], "steps": s["steps"],
                    "sim_time_s": s["sim_time_s"], "wall_time_s": s["wall_time_s"],
                    "realtime_factor": s["realtime_factor"], "with_startup_s": total})
    return out


def realtime_transit(sc: Scenario, args: argparse.Namespace, tmp: Path,
                     signed: bool) -> dict[str, Any]:
    """The realtime flight's setpoint transit times, one hop and relayed."""
    tag = "signed" if signed else "unsigned"
    rt_dir = tmp / f"realtime-{tag}"
    flight = fly(FlightSpec(scenario=sc, seed=0, controller=args.controller, clock="realtime",
                            speedup=args.rt_speedup, duration_s=args.rt_duration,
                            gcs_url="udpout:127.0.0.1:9", log_dir=rt_dir, transit_log=True,
                            signed=signed))
    if flight.exit_code != 0:
        raise RuntimeError(f"realtime flight ({tag}) failed: {flight.reason}")
    transit = transit_times(rt_dir)
    return {"one_hop": _stats(transit["one_hop"]), "relayed": _stats(transit["relayed"])}


def run_bench_sitl(args: argparse.Namespace) -> dict[str, Any]:
    """Fly the benchmark flights and return every figure (see the module docstring).

    The kinematic flights are flown twice, signed (the default) and unsigned, to show
    signing's cost; ``--backend jsbsim`` adds the same lockstep flights on JSBSim.
    """
    _check(args)
    sc = load_scenario("keep")
    with tempfile.TemporaryDirectory(prefix="bench-sitl-") as tmp:
        lockstep = lockstep_flights(sc, args.seeds, args.controller, "kinematic", Path(tmp),
                                    signed=True)
        plain_lockstep = lockstep_flights(sc, args.seeds, args.controller, "kinematic",
                                          Path(tmp), signed=False)
        jsbsim = (lockstep_flights(sc, args.seeds, args.controller, "jsbsim", Path(tmp),
                                   signed=True) if args.backend == "jsbsim" else None)
        transit = realtime_transit(sc, args, Path(tmp), signed=True)
        plain_transit = realtime_transit(sc, args, Path(tmp), signed=False)
    env = [env_realtime_factor(r["seed"], args.controller) for r in lockstep]
    floor = loopback_floor()
    factor = float(np.median([r["realtime_factor"] for r in lockstep]))
    one, relayed = transit["one_hop"], transit["relayed"]
    result = {
        "scenario": "keep", "controller": args.controller, "uavs": 6,
        "lockstep": {"flights": lockstep, "median_realtime_factor": factor,
                     "target_x": LOCKSTEP_TARGET_X, "meets_target": factor >= LOCKSTEP_TARGET_X},
        "env_in_process": {"flights": env, "median_realtime_factor": float(
            np.median([e["realtime_factor"] for e in env]))},
        "realtime_transit": {
            "speedup": args.rt_speedup, "sim_duration_s": args.rt_duration, "latency_s": 0.0,
            "one_hop": one, "relayed": relayed, "loopback_one_way_floor": floor,
            "target_median_ms": MEDIAN_TARGET_MS, "target_p99_ms": P99_TARGET_MS,
            "meets_target": all(st["count"] > 0 and st["median_ms"] < MEDIAN_TARGET_MS
                                and st["p99_ms"] < P99_TARGET_MS for st in (one, relayed)),
        },
        "unsigned": {
            "lockstep": {"flights": plain_lockstep, "median_realtime_factor": float(
                np.median([r["realtime_factor"] for r in plain_lockstep]))},
            "realtime_transit": plain_transit,
        },
    }
    if jsbsim is not None:
        jfactor = float(np.median([r["realtime_factor"] for r in jsbsim]))
        result["lockstep_jsbsim"] = {"flights": jsbsim, "median_realtime_factor": jfactor,
                                     "target_x": JSBSIM_TARGET_X,
                                     "meets_target": jfactor >= JSBSIM_TARGET_X}
    return result


def format_bench_sitl(result: dict[str, Any]) -> str:
    """The figures as a short human-readable table."""
    ls, env, rt = result["lockstep"], result["env_in_process"], result["realtime_transit"]
    plain = result["unsigned"]
    lines = [
        f"SITL bench, keep scenario, {result['uavs']} UAVs, controller {result['controller']}, "
        "MAVLink 2 signing on (unsigned figures from the same run beside)",
        f"  lockstep realtime factor (median of {len(ls['flights'])} flights): "
        f"{ls['median_realtime_factor']:8.1f}x   target >= {ls['target_x']:g}x  "
        f"{'OK' if ls['meets_target'] else 'MISSED'}",
        *([f"  lockstep, jsbsim backend (same flights):        "
           f"{result['lockstep_jsbsim']['median_realtime_factor']:8.1f}x   target >= "
           f"{result['lockstep_jsbsim']['target_x']:g}x  "
           f"{'OK' if result['lockstep_jsbsim']['meets_target'] else 'MISSED'}"]
          if "lockstep_jsbsim" in result else []),
        f"  the same flights unsigned:                     "
        f"{plain['lockstep']['median_realtime_factor']:8.1f}x",
        f"  in-process env, same flights:                  "
        f"{env['median_realtime_factor']:8.1f}x",
        f"  realtime setpoint transit (speedup {rt['speedup']:g}, no radio latency):",
    ]
    for name in ("one_hop", "relayed"):
        st = rt[name]
        for tag, st in (("signed", rt[name]), ("unsigned", plain["realtime_transit"][name])):
            if st["count"]:
                lines.append(f"    {name:8s} {tag:8s} n={st['count']:5d}  median "
                             f"{st['median_ms']:.3f} ms  p99 {st['p99_ms']:.3f} ms  "
                             f"max {st['max_ms']:.3f} ms")
            else:
                lines.append(f"    {name:8s} {tag:8s} no samples")
    fl = rt["loopback_one_way_floor"]
    lines.append(f"    floor: bare UDP one-way between two processes, median {fl['median_ms']:.3f}"
                 f" ms, p99 {fl['p99_ms']:.3f} ms (one hop crosses 3 such, relayed 5)")
    lines.append(f"    targets: median < {rt['target_median_ms']:g} ms, p99 < "
                 f"{rt['target_p99_ms']:g} ms  {'OK' if rt['meets_target'] else 'MISSED'}")
    return "\n".join(lines)
