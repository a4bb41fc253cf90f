"""The formation core over JSBSim: the same episodes, observation and rules, six FDMs each.

:class:`JsbsimCore` is :class:`~leader_brain.learning.core.FormationCore` with its physics
replaced: every UAV of every episode is a ``swarm_sitl.backends.jsbsim_fdm.JsbsimBackend``
(the x8 behind the firmware's surface loops), started airborne at the episode's state in its
mean wind; the drift noise the core draws, ``(eta_x, eta_y)``, blows as that step's wind,
as in SITL (heading and roll noise are not applied). The leader sees each UAV as its firmware
reports it, with the surface loops' reference speed as its speed rather than the FDM's
measured airspeed (``JsbsimBackend.reported``, as a SITL vehicle on JSBSim reports); the
world's rules judge the FDMs' states. With a lossy or slow radio (or sensor
noise) each FDM flies the step substep by substep, its firmware steering from the FDM's
state (its reference speed as its speed) to the setpoint arrived by then, as a lockstep
SITL vehicle's does. The
FDMs live in worker processes, episodes dealt round-robin, so evaluation uses every core;
an FDM that diverges freezes its UAV where it was and is counted in ``fdm_diverged``, and
the FDMs of an episode that has ended wait for its reset (nobody reads them).
"""

from __future__ import annotations

import multiprocessing as mp
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from leader_brain.learning.core import FormationCore, StepResult, steer_commands
from swarm_sitl.backends import BackendError
from swarm_sitl.model.config import Scenario, scenario_from_dict, scenario_to_dict
from swarm_sitl.model.dynamics import ModelParams
from swarm_sitl.model.scenario import firmware_params

REPLY_TIMEOUT_S = 600.0
"""wall seconds a worker may take for one decision step of its episodes"""


def _worker(conn: Connection, scenario: dict[str, Any]) -> None:
    """Serve ``start``, ``step`` and ``substeps`` requests for a set of episodes until
    ``stop``; each reply is the episodes' states, their UAVs' reference speeds now, their
    states as reported at the report instant (``substeps`` only) and the diverged
    episodes."""
    from swarm_sitl.backends.jsbsim_fdm import JsbsimBackend, set_wind

    sc = scenario_from_dict(scenario)
    params = ModelParams.from_config(sc.model)
    fine = params._replace(dt_s=params.dt_s / params.substeps, substeps=1)
    fw = firmware_params(sc)
    fdms: dict[int, list[JsbsimBackend]] = {}
    truth: dict[int, np.ndarray] = {}
    speed: dict[int, np.ndarray] = {}
    diverged: set[int] = set()

    def refs(uavs: list[JsbsimBackend]) -> np.ndarray:
        return np.array([b.loops.ref.speed_mps for b in uavs])

    while True:
        kind, payload = conn.recv()
        if kind == "stop":
            return
        reported: dict[int, np.ndarray] = {}
        if kind == "start":
            for env, state, wind in payload:
                fdms[env] = [JsbsimBackend(sc, row, wind) for row in state]
                truth[env] = np.stack([b.truth for b in fdms[env]])
                speed[env] = refs(fdms[env])
                diverged.discard(env)
        elif kind == "step":
            for env, action, wind in payload:
                if env in diverged:
                    continue
                try:
                    for b, command, gust in zip(fdms[env], action, wind, strict=True):
                        set_wind(b.fdm, (float(gust[0]), float(gust[1])))
                        b.advance((float(command[0]), float(command[1])), params)
                except BackendError:
                    diverged.add(env)
                    continue
                truth[env] = np.stack([b.truth for b in fdms[env]])
                speed[env] = refs(fdms[env])
        elif kind == "substeps":
            for env, target, left, silent, wind, report_at in payload:
                if env in diverged:
                    continue
                uavs = fdms[env]
                for b, gust in zip(uavs, wind, strict=True):
                    set_wind(b.fdm, (float(gust[0]), float(gust[1])))
                try:
                    for j in range(target.shape[0]):
                        # the FDMs' states as their firmware holds them: the reference speed
                        held = np.stack([b.reported for b in uavs])
                        if j == report_at:
                            reported[env] = held
                        # the firmware steers from its own state, on what has arrived
                        command = steer_commands(held, target[j], left[j], silent[j], params,
                                                 fw)
                        for b, c in zip(uavs, command, strict=True):
                            b.advance((float(c[0]), float(c[1])), fine)
                    now = np.stack([b.truth for b in uavs])
                except BackendError:
                    diverged.add(env)
                    reported.pop(env, None)
                    continue
                truth[env] = now
                speed[env] = refs(uavs)
                reported.setdefault(env, np.stack([b.reported for b in uavs]))
        conn.send((truth, speed, reported, sorted(diverged)))


class JsbsimCore(FormationCore):
    """``num_envs`` formation episodes, each UAV a JSBSim FDM."""

    def __init__(self, scenario: Scenario, num_envs: int, workers: int | None = None) -> None:
        super().__init__(scenario, num_envs)
        from swarm_sitl.backends.jsbsim_fdm import FdmConfig

        rate_hz = FdmConfig().rate_hz
        per_substep = self.params.dt_s / self.params.substeps * rate_hz
        if not self._ideal and abs(per_substep - round(per_substep)) > 1e-9:
            # the FDM flies whole steps: a fraction would change the step's flight time
            raise ValueError(f"a model substep of {self.params.dt_s / self.params.substeps} s "
                             f"is not a whole number of FDM steps at {rate_hz} Hz")
        n_workers = max(1, min(workers or mp.cpu_count(), num_envs))
        self._conns: list[Connection] = []
        self._procs: list[mp.process.BaseProcess] = []
        ctx = mp.get_context("fork")
        for _ in range(n_workers):
            mine, theirs = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(theirs, scenario_to_dict(scenario)),
                               daemon=True)
            proc.start()
            self._conns.append(mine)
            self._procs.append(proc)
        self.diverged = np.zeros(num_envs, dtype=bool)
        self.ended = np.zeros(num_envs, dtype=bool)
        """episodes over (terminated or truncated) until their reset: their FDMs wait"""
        self.speed_ref = self.state[..., 4].copy()
        """``(N, 6)`` each UAV's firmware reference speed now (``SurfaceLoops.ref``): the
        speed it reports, where the state holds its measured airspeed"""
        self._reported = self.state.copy()
        """the states as reported at the last step's report instant"""

    def _ask(self, kind: str, per_env: list[tuple[Any, ...]]) -> None:
        """Deal per-env requests to the workers and take their states back (and, where
        they fly substeps, those at the report instant; else the states)."""
        w = len(self._conns)
        mine: dict[int, np.ndarray] = {}
        for i, conn in enumerate(self._conns):
            conn.send((kind, [item for item in per_env if item[0] % w == i]))
        for conn in self._conns:
            if not conn.poll(REPLY_TIMEOUT_S):
                raise RuntimeError(f"a JSBSim worker did not answer within {REPLY_TIMEOUT_S} s")
            truth, speed, reported, diverged = conn.recv()
            for env, state in truth.items():
                self.state[env] = state
            for env, ref in speed.items():
                self.speed_ref[env] = ref
            self.diverged[diverged] = True
            mine.update(reported)
        self._reported = self._seen()
        for env, state in mine.items():
            self._reported[env] = state

    def reset(self, seed: int | None = None, mask: np.ndarray | None = None) -> None:
        """New episodes as the kinematic core draws them, then their FDMs started there."""
        super().reset(seed, mask)
        idx = np.arange(self.num_envs) if mask is None else np.flatnonzero(mask)
        self.diverged[idx] = False
        self.ended[idx] = False
        self._ask("start", [(int(e), self.state[e].copy(),
                             (float(self.noise.mean_x_mps[e]), float(self.noise.mean_y_mps[e])))
                            for e in idx])

    def _started(self, idx: np.ndarray) -> None:
        """A started UAV's reference speed is its start speed (``JsbsimBackend`` starts its
        loops' reference there): what it reports until its FDM has flown."""
        self.speed_ref[idx] = self.state[idx, :, 4]

    def _seen(self) -> np.ndarray:
        """The states as the firmware reports them: each FDM's state with its firmware
        reference speed (the commanded a_v integrated, the speed its loops hold it to) in
        place of its measured airspeed, which swings with every gust. The kinematic model's
        speed is that reference, so the leader's view means the same on both; the world's
        rules judge the FDMs' states."""
        seen = self.state.copy()
        seen[..., 4] = self.speed_ref
        return seen

    def step(self, action: np.ndarray) -> StepResult:
        """One decision step; an episode that ends here stops flying until its reset."""
        res = super().step(action)
        self.ended |= res.terminated | res.truncated
        return res

    def advance(self, action: np.ndarray, eta: np.ndarray) -> np.ndarray:
        """Fly the FDMs of running episodes one decision step, the drift noise as gusts."""
        self._ask("step", [(e, action[e], eta[e, :, :2]) for e in np.flatnonzero(~self.ended)])
        return self.state.copy()

    def advance_substeps(self, target: np.ndarray, left: np.ndarray, silent: np.ndarray,
                         eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fly the FDMs of running episodes one decision step substep by substep, each
        firmware steering from its FDM's state to what has arrived by then (as a lockstep
        SITL vehicle's); the states at the end and, as reported, at the report instant."""
        at = self.params.substeps - self._lead_steps
        self._ask("substeps", [(e, target[e], left[e], silent[e], eta[e, :, :2], at)
                               for e in np.flatnonzero(~self.ended)])
        return self.state.copy(), self._reported.copy()

    def backend_stats(self) -> dict[str, Any]:
        """The backend and how many episodes had an FDM diverge."""
        return {"backend": "jsbsim", "fdm_diverged": int(self.diverged.sum())}

    def close(self) -> None:
        """Stop the workers."""
        for conn in self._conns:
            conn.send(("stop", None))
        for proc in self._procs:
            proc.join(10.0)
            if proc.is_alive():
                proc.kill()
                proc.join(10.0)
        self._conns, self._procs = [], []
