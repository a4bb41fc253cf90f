"""``swarm bench leader``: the leader's time per decision, by phase, numpy beside onnxruntime.

The states are recorded: the env core flies one episode of the task with the slot controller
and its true states are what the leader hears, as the leader's vehicle would hand them over:
one datagram of six signed ODOMETRY frames per decision step (encoded before timing, since
encoding them is the vehicles' work). Each decision is timed in four phases, as the leader
process runs them (``leader_brain.runtime.leader_process``):

* gather: receive the datagram from a loopback UDP socket, check the signatures, decode
  the six states and keep them (``LeaderProcess.take``);
* observation: the leader's view and the env's observation (``build_observation``);
* inference: the policy's physical action, numpy (``NumpyPolicy``) or onnxruntime
  (``OnnxPolicy``, the same policy exported by ``swarm export --format onnx``);
* send: the six SET_ATTITUDE_TARGET messages, signed, sent as one datagram to a loopback
  socket.

The peer of each runtime is the other, on the same states in the same run; the ratio is
onnxruntime over numpy. A separate loop times the inference call alone many more times for
a steady figure. Targets: p99 <= 1 ms per whole decision, inference <= 10 us.
"""

from __future__ import annotations

import argparse
import gc
import json
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from follower_firmware.keys import new_key, replay_path
from follower_firmware.link import (
    AIR_LINK,
    HOST_LINK,
    Link,
    MavCodec,
    Signing,
    UdpLink,
    open_link,
)
from follower_firmware.messages import VEHICLE_COMPID, state_message
from follower_firmware.swarm import NUM_UAVS
from leader_brain.bridge import mission_from_scenario
from leader_brain.learning.core import FormationCore
from leader_brain.learning.onnx_export import export_onnx
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.leader_process import ROLE, LeaderConfig, LeaderProcess
from leader_brain.runtime.observation import build_observation
from leader_brain.runtime.policy import Policy, load_npz_policy, load_policy
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.scenario import sitl_episode

PHASES = ("gather", "observation", "inference", "send")
TOTAL_P99_TARGET_US = 1000.0
INFERENCE_TARGET_US = 10.0


def _check(args: argparse.Namespace) -> None:
    if args.passes < 1:
        raise ValueError(f"--passes must be >= 1, got {args.passes}")
    if args.inference_calls < 100:
        raise ValueError(f"--inference-calls must be >= 100, got {args.inference_calls}")


def recorded_flight(sc: Scenario, seed: int) -> list[tuple[float, np.ndarray]]:
    """(time_s, true states (6, 6)) per decision step of one slot-controller episode."""
    core = FormationCore(sc, 1)
    core.reset(seed=seed)
    ctl = make_controller("slot", core.mission)
    out = [(0.0, core.state[0].copy())]
    for step in range(1, sc.max_steps + 1):
        res = core.step(ctl(core.view()))
        out.append((step * sc.model.dt_s, core.state[0].copy()))
        if res.terminated[0] or res.truncated[0]:
            break
    return out


def _datagrams(flight: list[tuple[float, np.ndarray]], key: bytes, alt_m: float) -> list[bytes]:
    codecs = [MavCodec(i + 1, VEHICLE_COMPID,
                       signing=Signing(key, HOST_LINK if i == 0 else AIR_LINK))
              for i in range(NUM_UAVS)]
    return [b"".join(c.encode(state_message(states[i], t, alt_m)) for i, c in enumerate(codecs))
            for t, states in flight]


def _f3(v: np.ndarray) -> tuple[float, float, float]:
    a, b, c = (float(x) for x in v)
    return a, b, c


def _percentiles(us: np.ndarray) -> dict[str, float]:
    return {"p50_us": float(np.percentile(us, 50)), "p99_us": float(np.percentile(us, 99)),
            "p999_us": float(np.percentile(us, 99.9)), "max_us": float(us.max())}


def _collections() -> int:
    """Garbage collections so far, all generations (a collection is a pause)."""
    return sum(int(g["collections"]) for g in gc.get_stats())


def _fresh_leader(cfg: LeaderConfig, flight: list[tuple[float, np.ndarray]], key: bytes,
                  link: Link) -> tuple[LeaderProcess, list[bytes]]:
    """A leader that has heard nothing, and the flight's datagrams signed now for it.

    The bench replays one recorded flight to each leader it times: the leader's replay
    protection would rightly refuse a second hearing (its replay state outlives it, and it
    refuses frames signed before it started), so each gets its own start and its own
    signing."""
    if cfg.key_file is not None:
        shutil.rmtree(replay_path(Path(cfg.key_file), ROLE).parent, ignore_errors=True)
    datagrams = _datagrams(flight, key, 100.0)
    return LeaderProcess(cfg, link), datagrams


def _time_decisions(cfg: LeaderConfig, policy: Policy, flight: list[tuple[float, np.ndarray]],
                    key: bytes, passes: int) -> dict[str, Any]:
    """Per-phase time of every decision over ``passes`` replays of the flight."""
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # the leader's vehicle
    vehicle.bind(("127.0.0.1", 0))
    link = open_link("udpin:127.0.0.1:0", peer=("127.0.0.1", vehicle.getsockname()[1]))
    assert isinstance(link, UdpLink)  # a udpin URL
    target = ("127.0.0.1", link.local_address[1])
    times: dict[str, list[float]] = {p: [] for p in PHASES}
    collections = _collections()
    try:
        for _ in range(passes):
            proc, datagrams = _fresh_leader(cfg, flight, key, link)
            mission = proc.brain.mission
            for data in datagrams:
                vehicle.sendto(data, target)
                t0 = time.perf_counter_ns()
                proc.take(link.recv(1.0))
                t1 = time.perf_counter_ns()
                view = proc.brain.view()
                obs = build_observation(view, mission)
                t2 = time.perf_counter_ns()
                action = policy.act_physical(obs)
                t3 = time.perf_counter_ns()
                frames = [proc.codec.encode(m) for _, m in proc.brain.setpoints(action, view)]
                link.send(b"".join(frames))
                t4 = time.perf_counter_ns()
                for p, dt in zip(PHASES, (t1 - t0, t2 - t1, t3 - t2, t4 - t3), strict=True):
                    times[p].append(dt / 1e3)
                vehicle.recv(65536)
    finally:
        link.close()
        vehicle.close()
    collections = _collections() - collections
    arr = {p: np.asarray(v) for p, v in times.items()}
    total = sum(arr.values(), start=np.zeros(len(arr[PHASES[0]])))
    return {**{p: _percentiles(a) for p, a in arr.items()}, "total": _percentiles(total),
            "decisions": len(total), "gc_collections": collections}


def _time_inference(policy: Policy, obs: np.ndarray, calls: int) -> dict[str, float]:
    us = np.empty(calls)
    for i in range(calls):
        o = obs[i % len(obs)][None]
        t0 = time.perf_counter_ns()
        policy.act_physical(o)
        us[i] = (time.perf_counter_ns() - t0) / 1e3
    return _percentiles(us)


def run_bench_leader(args: argparse.Namespace, scenario: Scenario) -> dict[str, Any]:
    """Time both runtimes on the same recorded flight; return the figures."""
    _check(args)
    spec = args.policy or "default"
    numpy_policy = load_npz_policy(spec, scenario.task)
    flight = recorded_flight(scenario, args.seed)
    setup = sitl_episode(scenario, args.seed).setup
    mission = mission_from_scenario(scenario)
    with tempfile.TemporaryDirectory(prefix="bench-leader-") as tmp:
        key_path = Path(tmp) / "swarm.key"
        key = new_key(key_path)
        onnx_path = export_onnx(numpy_policy, Path(tmp) / "policy.onnx")
        onnx_policy = load_policy(onnx_path)
        cfg = LeaderConfig(mission=json.loads(mission.to_json()),
                           target=_f3(setup.target[0]), obstacle=_f3(setup.obstacle[0]),
                           ref_heading_rad=float(setup.ref_heading_rad[0]),
                           companion_url="udpin:127.0.0.1:0", controller="slot",
                           key_file=str(key_path))
        probe, datagrams = _fresh_leader(cfg, flight, key, open_link("udpin:127.0.0.1:0"))
        seen = []
        for data in datagrams:
            probe.take(data)
            seen.append(build_observation(probe.brain.view(), mission))
        probe.link.close()
        recorded_obs = np.concatenate(seen)
        gc.collect()
        gc.freeze()  # as the leader process does: start-up objects out of the collector's way
        result: dict[str, Any] = {"task": scenario.task, "policy": str(spec),
                                  "arch": numpy_policy.arch, "steps": len(flight),
                                  "inference_calls": args.inference_calls}
        for name, pol in (("numpy", numpy_policy), ("onnxruntime", onnx_policy)):
            result[name] = _time_decisions(cfg, pol, flight, key, args.passes)
            result[name]["inference_alone"] = _time_inference(pol, recorded_obs,
                                                              args.inference_calls)
        gc.unfreeze()
    result["ratio_onnx_over_numpy"] = {
        p: result["onnxruntime"][p]["p50_us"] / result["numpy"][p]["p50_us"]
        for p in (*PHASES, "total")}
    result["ratio_onnx_over_numpy"]["inference_alone"] = (
        result["onnxruntime"]["inference_alone"]["p50_us"]
        / result["numpy"]["inference_alone"]["p50_us"])
    result["targets"] = {"total_p99_us": TOTAL_P99_TARGET_US,
                         "inference_us": INFERENCE_TARGET_US}
    return result


def format_bench_leader(r: dict[str, Any]) -> str:
    """Human-readable result."""
    rows = [*PHASES, "total", "inference_alone"]
    lines = [f"leader time per decision, us ({r['task']} task, {r['arch']} policy {r['policy']}, "
             f"{r['numpy']['decisions']} decisions replaying a flight of {r['steps']} steps; "
             f"inference_alone: {r['inference_calls']} single calls)",
             f"  {'phase':<16}{'numpy p50':>11}{'p99':>9}   {'onnxrt p50':>11}{'p99':>9}"
             f"   {'ratio p50':>9}"]
    for p in rows:
        a, b = r["numpy"][p], r["onnxruntime"][p]
        lines.append(f"  {p:<16}{a['p50_us']:>11.1f}{a['p99_us']:>9.1f}   {b['p50_us']:>11.1f}"
                     f"{b['p99_us']:>9.1f}   {r['ratio_onnx_over_numpy'][p]:>8.2f}x")
    t = r["targets"]
    a, b = r["numpy"], r["onnxruntime"]
    lines.append(f"  total p99.9 / max: numpy {a['total']['p999_us']:.0f} / "
                 f"{a['total']['max_us']:.0f} us, onnxruntime {b['total']['p999_us']:.0f} / "
                 f"{b['total']['max_us']:.0f} us; garbage collections while timing: numpy "
                 f"{a['gc_collections']}, onnxruntime {b['gc_collections']}")
    for name in ("numpy", "onnxruntime"):
        total, inf = r[name]["total"]["p99_us"], r[name]["inference_alone"]["p50_us"]
        lines.append(f"  {name}: total p99 {total:.0f} us (target <= {t['total_p99_us']:.0f}: "
                     f"{'met' if total <= t['total_p99_us'] else 'MISSED'}), inference p50 "
                     f"{inf:.1f} us (target <= {t['inference_us']:.0f}: "
                     f"{'met' if inf <= t['inference_us'] else 'MISSED'})")
    return "\n".join(lines)
