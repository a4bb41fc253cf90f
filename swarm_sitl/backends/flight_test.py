"""Flight tests of one JSBSim airframe behind the surface loops: traces and step metrics.

Used by ``tools/x8_envelope.py`` (trim table, stall, roll rate, acceleration) and by the
step-response tests of the surface loops. A solo aircraft starts like the swarm's leader of
the keep scenario, at a chosen airspeed; :func:`record` flies it at the FDM's rate while a
``hook`` may change the loops' references (the step), and samples what it measures.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from follower_firmware.surfaces import SurfaceGains
from swarm_sitl.backends.jsbsim_fdm import FT_M, JsbsimBackend, air_state
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.scenario import sitl_episode

SIGNALS = ("phi_rad", "theta_rad", "phidot_radps", "q_radps", "r_radps", "beta_rad",
           "airspeed_mps", "alt_m", "climb_mps", "alpha_rad", "aileron", "elevator", "rudder",
           "throttle")


class StepMetrics(NamedTuple):
    """Rise time (10 % to 90 % of the step), overshoot (fraction of the step) and the
    steady-state error (absolute, mean over the trace's last second)."""

    rise_s: float
    overshoot: float
    steady_error: float


def solo(speed_mps: float = 15.0, gains: SurfaceGains | None = None) -> JsbsimBackend:
    """One x8 at the keep scenario's leader start (seed 0), wings level at ``speed_mps``."""
    sc = load_scenario("keep")
    start = sitl_episode(sc, 0).setup.state[0, 0].copy()
    start[4] = speed_mps
    return JsbsimBackend(sc, start, (0.0, 0.0), gains=gains)


def record(backend: JsbsimBackend, seconds: float, command: tuple[float, float] = (0.0, 0.0),
           hook: Callable[[JsbsimBackend, float], None] | None = None) -> dict[str, np.ndarray]:
    """Fly ``seconds`` at the FDM's rate; ``hook(backend, t_s)`` runs before every step.

    Returns each of :data:`SIGNALS` and ``t_s`` as arrays, one sample per FDM step.
    """
    fine = backend.params._replace(dt_s=1.0 / backend.cfg.rate_hz, substeps=1)
    out: dict[str, list[float]] = {name: [] for name in ("t_s", *SIGNALS)}
    t0 = backend.time_s
    for _ in range(int(round(seconds * backend.cfg.rate_hz))):
        if hook is not None:
            hook(backend, backend.time_s - t0)
        backend.advance(command, fine)
        fdm = backend.fdm
        out["t_s"].append(backend.time_s - t0)
        for name, value in air_state(fdm)._asdict().items():
            out[name].append(value)
        out["alpha_rad"].append(fdm["aero/alpha-rad"])
        for surface in ("aileron", "elevator", "rudder"):
            out[surface].append(fdm[f"fcs/{surface}-cmd-norm"])
        out["throttle"].append(fdm["fcs/motor-cmd-norm"])
    return {name: np.asarray(values) for name, values in out.items()}


def step_metrics(t_s: np.ndarray, y: np.ndarray, t_step_s: float, y0: float,
                 y1: float) -> StepMetrics:
    """Metrics of the response ``y`` to a step from ``y0`` to ``y1`` at ``t_step_s``."""
    after = t_s >= t_step_s
    t, e = t_s[after] - t_step_s, (y[after] - y0) / (y1 - y0)
    reach10 = t[np.argmax(e >= 0.1)] if (e >= 0.1).any() else math.inf
    reach90 = t[np.argmax(e >= 0.9)] if (e >= 0.9).any() else math.inf
    last = t >= t[-1] - 1.0
    steady = float(abs(np.mean(y[after][last]) - y1))
    return StepMetrics(float(reach90 - reach10), float(max(0.0, e.max() - 1.0)), steady)


def alt_error_m(backend: JsbsimBackend) -> float:
    """Altitude above the hold altitude now."""
    return float(backend.fdm["position/h-sl-ft"] * FT_M - backend.alt_ref_m)
