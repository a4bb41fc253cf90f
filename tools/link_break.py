"""Which radio link breaks, when, and how each airframe was flying then: one grid point's
episodes on both backends, per episode and per UAV.

    python tools/link_break.py "corner wind_x_mps=-4.0 turbulence=\\"moderate\\" d_com_m=26.0" \\
        --pilot default --batch 777004:110 --npz /tmp/minus4.npz

Each ``--batch SEED:EPISODES`` flies what ``swarm eval --robustness --episodes EPISODES --seed
SEED`` (and ``tools/jsbsim_point.py``) flies at that point: the same draws, so the successes
are the recorded ones. The JSBSim FDMs fly in this process, as a worker of
``leader_brain.learning.jsbsim_core`` flies them (wind, then the step's command), so the loops'
throttle, angle of attack and ground speed can be read at every FDM step. Only points whose
radio is ideal (no loss, latency or sensor noise) are supported: the substep feed is not
copied here. Prints one JSON object; ``--npz`` also saves every step's per-UAV records.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from follower_firmware import protocol
from follower_firmware.swarm import NUM_UAVS
from leader_brain.commands.eval import pilot_factory
from leader_brain.learning import robustness
from leader_brain.learning.core import FormationCore, StepResult
from leader_brain.learning.evaluate import evaluate
from swarm_sitl.backends import BackendError
from swarm_sitl.model.config import ConfigError, Scenario
from swarm_sitl.model.outcome import Outcome

FIELDS = ("x", "y", "psi", "phi", "airspeed", "w", "ground_speed", "wind_x", "wind_y",
          "a_v_cmd", "throttle_max", "throttle_sat", "airspeed_min", "airspeed_max",
          "alpha_max", "beta_abs_max", "speed_ref", "throttle_idle")
"""per step and UAV; the JSBSim-only ones (throttle_max...) are NaN on the kinematic model;
throttle_sat (throttle_idle) is the share of the step's FDM steps at full (zero) throttle"""
COL = {name: k for k, name in enumerate(FIELDS)}


class Recorder(FormationCore):
    """The kinematic core, keeping every step's per-UAV record."""

    def __init__(self, scenario: Scenario, num_envs: int) -> None:
        super().__init__(scenario, num_envs)
        if not self._ideal:
            raise ValueError("link_break flies ideal-radio points only (no loss, latency, sensor)")
        self.log: list[np.ndarray] = []
        self._row = np.full((num_envs, NUM_UAVS, len(FIELDS)), np.nan)

    def advance(self, action: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """The physics, with the step's wind and commanded acceleration noted."""
        self._row = np.full_like(self._row, np.nan)
        self._row[..., COL["wind_x"]] = eta[..., 0]
        self._row[..., COL["wind_y"]] = eta[..., 1]
        self._row[..., COL["a_v_cmd"]] = action[..., 0]
        return self.fly(action, eta)

    def fly(self, action: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """The kinematic model; its ground speed is its air velocity plus the wind."""
        state = super().advance(action, eta)
        self._row[..., COL["ground_speed"]] = np.hypot(
            state[..., 4] * np.cos(state[..., 2]) + eta[..., 0],
            state[..., 4] * np.sin(state[..., 2]) + eta[..., 1])
        return state

    def step(self, action: np.ndarray) -> StepResult:
        """One decision step, then its record."""
        res = super().step(action)
        self._row[..., :6] = self.state
        self.log.append(self._row.copy())
        return res


class JsbsimRecorder(Recorder):
    """Every UAV a JSBSim FDM in this process, flown as ``JsbsimCore``'s workers fly it."""

    view_speed = "reference"
    """what the leader is told a UAV's speed is: ``reference``, the firmware's reference
    speed (as JsbsimCore and SITL report it since the speed-report change: the airspeed
    without the gusts' swings, what the kinematic model reports), or ``airspeed``, the
    FDM's measured airspeed (what they reported before it)"""

    def __init__(self, scenario: Scenario, num_envs: int) -> None:
        super().__init__(scenario, num_envs)
        self.fdms: list[list[Any]] = []
        self.ended = np.zeros(num_envs, dtype=bool)
        self.diverged = np.zeros(num_envs, dtype=bool)

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        """The kinematic core's episodes, then their FDMs started there (full resets only)."""
        from swarm_sitl.backends.jsbsim_fdm import JsbsimBackend

        super().reset(seed, mask)
        self.fdms = [[JsbsimBackend(self.scenario, row, (float(self.noise.mean_x_mps[e]),
                                                         float(self.noise.mean_y_mps[e])))
                      for row in self.state[e]] for e in range(self.num_envs)]
        self.ended[:] = False

    def step(self, action: np.ndarray) -> StepResult:
        """One decision step; an ended episode's FDMs stop, as in ``JsbsimCore``."""
        res = super().step(action)
        self.ended |= res.terminated | res.truncated
        return res

    def fly(self, action: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """Each running episode's FDMs one decision step, the loops watched at every FDM step."""
        from swarm_sitl.backends.jsbsim_fdm import FT_M, set_wind

        for e in np.flatnonzero(~self.ended & ~self.diverged):
            try:
                for u, b in enumerate(self.fdms[e]):
                    set_wind(b.fdm, (float(eta[e, u, 0]), float(eta[e, u, 1])))
                    seen: list[tuple[float, float, float, float]] = []
                    command = (float(action[e, u, 0]), float(action[e, u, 1]))

                    def surfaces(air: Any, dt_s: float, b: Any = b, seen: list[Any] = seen,
                                 command: tuple[float, float] = command) -> Any:
                        s = b.loops.step(command, air, dt_s)
                        seen.append((s.throttle, air.airspeed_mps, b.fdm["aero/alpha-rad"],
                                     abs(air.beta_rad)))
                        return s

                    b.advance_with(surfaces, self.params.dt_s)
                    t, v, alpha, beta = np.array(seen).T
                    r = self._row[e, u]
                    r[COL["throttle_max"]] = t.max()
                    r[COL["throttle_sat"]] = np.mean(t >= 1.0)
                    r[COL["throttle_idle"]] = np.mean(t <= 0.0)
                    r[COL["airspeed_min"]], r[COL["airspeed_max"]] = v.min(), v.max()
                    r[COL["alpha_max"]] = math.degrees(alpha.max())
                    r[COL["beta_abs_max"]] = math.degrees(beta.max())
                    r[COL["speed_ref"]] = b.loops.ref.speed_mps
                    r[COL["ground_speed"]] = b.fdm["velocities/vg-fps"] * FT_M
            except BackendError:
                self.diverged[e] = True
                continue
            self.state[e] = np.stack([b.truth for b in self.fdms[e]])
        return self.state.copy()

    def _seen(self) -> np.ndarray:
        """The states the leader is shown: with the reference speed (as ``JsbsimCore``),
        or with ``view_speed = "airspeed"`` the states themselves."""
        if self.view_speed == "airspeed" or not self.fdms:
            return self.state
        seen = self.state.copy()
        seen[..., 4] = [[b.loops.ref.speed_mps for b in uavs] for uavs in self.fdms]
        return seen

    def backend_stats(self) -> dict[str, Any]:
        """The backend and its diverged episodes."""
        return {"backend": "jsbsim", "fdm_diverged": int(self.diverged.sum())}


def broken_link(log: np.ndarray, end: int, d_com_m: float) -> tuple[int, int, float] | None:
    """The link whose loss cut the graph at step ``end`` (0-based record index): the pair in
    range a step before, out of range now, across two of the graph's components now, as
    ``(parent side, cut-off side, distance m)``; the cut-off side is the node without a path
    to the leader."""
    pairs = protocol.PAIRS

    def dist(k: int) -> np.ndarray:
        d: np.ndarray = protocol.pair_distances(log[k, None, :, COL["x"]],
                                                log[k, None, :, COL["y"]])[0]
        return d
    now = dist(end)
    before = dist(end - 1) if end > 0 else now
    code = protocol.graph_codes(now[None], d_com_m)
    hops = protocol.hop_counts(protocol.adjacency_from_codes(code))[0]
    for k, (i, j) in enumerate(pairs):
        if before[k] < d_com_m <= now[k] and (hops[i] == protocol.UNREACHABLE) != (
                hops[j] == protocol.UNREACHABLE):
            cut, kept = (i, j) if hops[i] == protocol.UNREACHABLE else (j, i)
            return int(kept), int(cut), float(now[k])
    return None


def slot_errors(log: np.ndarray, k: int, ref_heading: float, bearing: np.ndarray,
                length: np.ndarray) -> np.ndarray:
    """``(5, 2)`` each follower's position minus its slot at record ``k``: along the track
    (the reference heading, + ahead) and across it (+ to the left)."""
    pos = log[k, :, [COL["x"], COL["y"]]].T
    ang = ref_heading + bearing
    slot = pos[0] + length[:, None] * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
    d = pos[1:] - slot
    c, s = math.cos(ref_heading), math.sin(ref_heading)
    return np.stack([d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c], axis=-1)


def fly(sc: Scenario, act: Callable[..., np.ndarray], seed: int, episodes: int,
        core_type: type[Recorder]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Outcomes ``(N,)``, lengths ``(N,)``, the records ``(steps, N, 6, F)`` and the
    reference headings ``(N,)`` of one batch on one backend."""
    made: list[Recorder] = []

    def make(scenario: Scenario, n: int) -> Recorder:
        made.append(core_type(scenario, n))
        return made[-1]

    res = evaluate(act, sc, episodes, seed, make_core=make)
    core = made[0]
    return res.outcome, res.lengths, np.stack(core.log), core.ref_heading.copy()


def summarize(outcome: np.ndarray, lengths: np.ndarray, log: np.ndarray, ref: np.ndarray,
              sc: Scenario) -> list[dict[str, Any]]:
    """Per episode: the outcome, its end, the broken link and the followers' slot errors
    over the 10 steps before it, and per UAV the airspeed, bank and throttle margins."""
    bearing = np.asarray(sc.formation.slot_bearing_deg, dtype=float) * math.pi / 180
    length = np.asarray(sc.formation.slot_length_m, dtype=float)
    phi_max = math.radians(sc.model.phi_max_deg)
    out = []
    for e in range(outcome.size):
        end = int(lengths[e]) - 1
        rec = log[: end + 1, e]
        errs = np.stack([slot_errors(log[:, e], k, float(ref[e]), bearing, length)
                         for k in range(max(0, end - 9), end + 1)])
        row: dict[str, Any] = {"episode": e, "outcome": Outcome(int(outcome[e])).name.lower(),
                               "end_s": (end + 1) * sc.model.dt_s,
                               "slot_err_last10_along_across_m":
                               errs.mean(axis=0).round(1).tolist()}
        if outcome[e] == Outcome.COMM_FAILURE:
            row["broken"] = broken_link(log[:, e], end, sc.comm.d_com_m)
        # the kinematic records have no FDM-step extremes: their airspeed is the step's
        lo = rec[..., COL["airspeed_min"]]
        hi = rec[..., COL["airspeed_max"]]
        if np.isnan(lo).all():
            lo = hi = rec[..., COL["airspeed"]]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN: a kinematic record
            row["uav"] = {
                "airspeed_min": np.nanmin(lo, axis=0).round(2).tolist(),
                "airspeed_max": np.nanmax(hi, axis=0).round(2).tolist(),
                "ground_speed_mean": rec[..., COL["ground_speed"]].mean(axis=0).round(2).tolist(),
                "bank_at_limit_share": (np.abs(rec[..., COL["phi"]]) >= 0.98 * phi_max
                                        ).mean(axis=0).round(3).tolist(),
                "throttle_sat_share": np.nanmean(rec[..., COL["throttle_sat"]], axis=0
                                                 ).round(3).tolist(),
                "throttle_idle_share": np.nanmean(rec[..., COL["throttle_idle"]], axis=0
                                                  ).round(3).tolist(),
                "throttle_idle_last10_share": np.nanmean(
                    rec[-10:, :, COL["throttle_idle"]], axis=0).round(3).tolist(),
                "speed_ref_minus_airspeed_last_mps": (
                    rec[-1, :, COL["speed_ref"]] - rec[-1, :, COL["airspeed"]]).round(2).tolist(),
                "alpha_max_deg": np.nanmax(rec[..., COL["alpha_max"]], axis=0).round(1).tolist(),
            }
        out.append(row)
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("point", help="the grid point's label, as `swarm eval --robustness` prints it")
    ap.add_argument("--grid", default=None, help="grid file (default: the task's)")
    ap.add_argument("--task", default="keep")
    ap.add_argument("--pilot", default="default")
    ap.add_argument("--batch", action="append", required=True, metavar="SEED:EPISODES")
    ap.add_argument("--view-speed", choices=("airspeed", "reference"), default="reference",
                    help="JSBSim: the speed the leader sees (reference: as JsbsimCore reports "
                         "it; airspeed: the measured airspeed, as it reported before)")
    ap.add_argument("--npz", type=Path, default=None, help="save every step's records here")
    args = ap.parse_args()
    try:
        grid, point = robustness.grid_point(args.task, args.point, args.grid)
    except ConfigError as exc:
        sys.exit(str(exc))
    sc = grid.scenario(point)
    JsbsimRecorder.view_speed = args.view_speed
    act = pilot_factory(args.pilot, False)(sc)
    result: dict[str, Any] = {"point": args.point, "pilot": args.pilot, "batches": args.batch}
    saved: dict[str, np.ndarray] = {}
    for backend, core_type in (("kinematic", Recorder), ("jsbsim", JsbsimRecorder)):
        rows: list[dict[str, Any]] = []
        for batch in args.batch:
            seed, episodes = (int(x) for x in batch.split(":"))
            outcome, lengths, log, ref = fly(sc, act, seed, episodes, core_type)
            for r in summarize(outcome, lengths, log, ref, sc):
                rows.append({"batch": batch, **r})
            tag = f"{backend}_{seed}"
            saved.update({f"{tag}_outcome": outcome, f"{tag}_lengths": lengths,
                          f"{tag}_log": log, f"{tag}_ref": ref})
            print(f"{batch} on {backend}: {int(np.sum(outcome == Outcome.SUCCESS))} successes",
                  file=sys.stderr, flush=True)
        result[backend] = rows
    if args.npz is not None:
        saved["fields"] = np.array(FIELDS)
        np.savez_compressed(args.npz, allow_pickle=False, **saved)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
