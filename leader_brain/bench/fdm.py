"""``swarm bench fdm``: one JSBSim UAV's FDM step as flown, against the step it replaced.

Ours is :meth:`~swarm_sitl.backends.jsbsim_fdm.JsbsimBackend.advance`: the loops read and
write the FDM through property nodes looked up once (``FdmIO``) and the reference model runs
on Python floats (``advance_rates_scalar``). The peer, :func:`by_name_advance`, is the step
as it was: every property read and written by name (``fdm["..."]``, a walk of JSBSim's
property tree per call) and the reference model on numpy (``advance_rates``). Both fly
copies of the same UAV under the same commands and wind, in alternating blocks of decision
steps in one process, timed in process CPU time; their states must agree bit for bit, or
the benchmark says so (a faster step that flies something else is no speed-up).
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from follower_firmware.kinematics import advance_rates
from follower_firmware.surfaces import AirState, Reference, Surfaces
from swarm_sitl.backends import BackendError
from swarm_sitl.backends.jsbsim_fdm import (
    FT_M,
    FdmConfig,
    JsbsimBackend,
    divergence,
    planar_state,
    set_wind,
)
from swarm_sitl.model.config import Scenario


def _air_by_name(fdm: Any) -> AirState:
    return AirState(
        fdm["attitude/phi-rad"], fdm["attitude/theta-rad"], fdm["velocities/phidot-rad_sec"],
        fdm["velocities/q-rad_sec"], fdm["velocities/r-rad_sec"], fdm["aero/beta-rad"],
        fdm["velocities/vt-fps"] * FT_M, fdm["position/h-sl-ft"] * FT_M,
        fdm["velocities/h-dot-fps"] * FT_M)


def _numpy_loops_step(b: JsbsimBackend, command: tuple[float, float], air: AirState,
                      dt_s: float) -> Surfaces:
    """``SurfaceLoops.step`` with the reference model on numpy's ``advance_rates``."""
    loops, lim = b.loops, b.loops.limits
    speed, w = advance_rates(loops.ref.speed_mps, loops.ref.w_radps, command[0], command[1],
                             dt_s, lim)
    stopped = abs(air.phi_rad) >= lim.phi_max_rad and w * air.phi_rad > 0
    loops.ref = Reference(float(speed), 0.0 if stopped else float(w))
    return loops.surfaces(command, air, dt_s)


def by_name_advance(b: JsbsimBackend, command: tuple[float, float], dt_s: float) -> None:
    """The peer: :meth:`JsbsimBackend.advance` as it was, properties by name, numpy
    reference (it updates ``b`` as ``advance`` does; BackendError on divergence)."""
    f = b.fdm
    for _ in range(max(1, round(dt_s * b.cfg.rate_hz))):
        s = _numpy_loops_step(b, command, _air_by_name(f), b.dt_s)
        authority = min(1.0, b.time_s / b.cfg.spinup_s)
        f["fcs/aileron-cmd-norm"] = s.aileron
        f["fcs/elevator-cmd-norm"] = s.elevator
        f["fcs/rudder-cmd-norm"] = s.rudder
        f["fcs/motor-cmd-norm"] = min(s.throttle, authority)
        f.run()
        b.time_s += b.dt_s
    b._truth = planar_state(f, b.home)
    why = divergence(_air_by_name(f), b._truth, b.alt_ref_m, b.cfg)
    if why is not None:
        raise BackendError(f"JSBSim FDM diverged at t={b.time_s:.2f} s: {why}")


def flight_inputs(steps: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A turning, speeding and slowing flight: commands ``(steps, 2)`` (a_v, alpha_phi)
    and gusty winds ``(steps, 2)`` in m/s, from ``seed``."""
    rng = np.random.default_rng(seed)
    commands = np.column_stack([rng.uniform(-1.5, 1.5, steps), rng.uniform(-0.5, 0.5, steps)])
    winds = np.array([2.0, -1.0]) + rng.normal(0.0, 1.5, (steps, 2))
    return commands, winds


Advance = Callable[[JsbsimBackend, tuple[float, float], float], None]


def fly(scenario: Scenario, steps: int, seed: int, advance: Advance) -> tuple[np.ndarray, float]:
    """Fly one UAV ``steps`` decision steps by ``advance``; its truths ``(steps + 1, 6)`` and
    the process CPU seconds the steps took."""
    commands, winds = flight_inputs(steps, seed)
    b = JsbsimBackend(scenario, np.array([0.0, 0.0, 0.4, 0.0, 15.0, 0.0]), (2.0, -1.0))
    dt_s = b.params.dt_s
    truths, cpu_s = [b.truth.copy()], 0.0
    for k in range(steps):
        t0 = time.process_time()
        set_wind(b.fdm, (float(winds[k, 0]), float(winds[k, 1])))
        advance(b, (float(commands[k, 0]), float(commands[k, 1])), dt_s)
        cpu_s += time.process_time() - t0
        truths.append(b.truth.copy())
    return np.stack(truths), cpu_s


def _ours(b: JsbsimBackend, command: tuple[float, float], dt_s: float) -> None:
    b.advance(command, b.params)


def run_bench_fdm(args: argparse.Namespace, scenario: Scenario) -> dict[str, Any]:
    """Time ours and the peer over ``args.rounds`` alternating rounds of ``args.steps``
    decision steps each; per FDM step in microseconds, and whether they flew the same."""
    if args.steps < 1 or args.rounds < 1:
        raise ValueError(f"--steps and --rounds must be >= 1, got {args.steps}, {args.rounds}")
    ours_s = peer_s = 0.0
    identical = True
    for r in range(args.rounds):  # alternate, so load changes hit both sides alike
        a, a_cpu = fly(scenario, args.steps, args.seed + r, _ours)
        b, b_cpu = fly(scenario, args.steps, args.seed + r, by_name_advance)
        ours_s, peer_s = ours_s + a_cpu, peer_s + b_cpu
        identical &= bool(np.array_equal(a, b))
    fdm_steps = args.rounds * args.steps * round(scenario.model.dt_s * FdmConfig().rate_hz)
    ours_us, peer_us = 1e6 * ours_s / fdm_steps, 1e6 * peer_s / fdm_steps
    return {"fdm_steps_per_side": fdm_steps, "ours_us_per_fdm_step": ours_us,
            "peer_us_per_fdm_step": peer_us, "speedup": peer_us / ours_us,
            "bit_identical": identical,
            "peer": "properties by name, reference model on numpy (the step before FdmIO)"}


def format_bench_fdm(r: dict[str, Any]) -> str:
    """The two figures and their ratio."""
    same = "bit for bit the same flight" if r["bit_identical"] else "DIFFERENT FLIGHTS"
    return "\n".join([
        f"JSBSim UAV step (x8 at 120 Hz behind the surface loops), {r['fdm_steps_per_side']} "
        "FDM steps per side, process CPU time",
        f"  ours (property nodes, scalar reference): {r['ours_us_per_fdm_step']:7.1f} us",
        f"  peer ({r['peer']}): {r['peer_us_per_fdm_step']:7.1f} us",
        f"  ratio peer / ours: {r['speedup']:.2f}x; {same}",
    ])
