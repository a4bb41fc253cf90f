"""How the JSBSim core is fed delayed setpoints: substep by substep, each firmware steering
from its FDM's state (its reference speed as its speed) to the setpoint arrived by then, as
the kinematic model and a lockstep SITL vehicle do (not one command for the whole step)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swarm_sitl.model.config import load_scenario

ENVS = 2
STEPS = 5


def test_a_delayed_setpoint_is_flown_from_the_substep_it_arrives_in(tmp_path: Path,
                                                                     monkeypatch) -> None:
    pytest.importorskip("jsbsim")
    from leader_brain.learning.jsbsim_core import JsbsimCore
    from swarm_sitl.backends import jsbsim_fdm

    log = tmp_path / "flown.jsonl"
    original = jsbsim_fdm.JsbsimBackend.advance

    def spy(self: Any, command: tuple[float, float], params: Any) -> None:
        # the workers are forked after this patch: each call is one line of the log
        with log.open("a") as f:
            f.write(json.dumps([self.truth.tolist(), list(command), params.dt_s,
                                self.loops.ref.speed_mps]) + "\n")
        original(self, command, params)

    monkeypatch.setattr(jsbsim_fdm.JsbsimBackend, "advance", spy)

    class Core(JsbsimCore):
        def advance_substeps(self, target: np.ndarray, left: np.ndarray, silent: np.ndarray,
                             eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            end, reported = super().advance_substeps(target, left, silent, eta)
            self.fed.append((target.copy(), left.copy(), silent.copy(), reported.copy()))
            return end, reported

    sc = load_scenario("keep", ["comm.latency_s=0.15"])
    core = Core(sc, ENVS, workers=1)
    core.fed = []
    try:
        core.reset(seed=11)
        for _ in range(STEPS):
            core.step(np.zeros((ENVS, 6, 2)))
    finally:
        core.close()

    s = core.params.substeps
    rows = [json.loads(line) for line in log.read_text().splitlines()]
    # one call per UAV and substep, each a substep long (the old feed: one call a step)
    assert len(rows) == STEPS * ENVS * s * 6
    np.testing.assert_allclose([r[2] for r in rows], core.params.dt_s / s)
    truth = np.array([r[0] for r in rows]).reshape(STEPS, ENVS, s, 6, 6)
    ref = np.array([r[3] for r in rows]).reshape(STEPS, ENVS, s, 6)
    flown = np.array([r[1] for r in rows]).reshape(STEPS, ENVS, s, 6, 2)
    at = s - core._lead_steps
    assert 0 < at < s
    arrivals = 0
    for t, (target, left, silent, reported) in enumerate(core.fed):
        for e in range(ENVS):
            for j in range(s):
                # each substep's command: the firmware's, from the FDM's state then, with
                # its reference speed as its speed (what its loops hold it to)
                held = truth[t, e, j].copy()
                held[:, 4] = ref[t, e, j]
                want = core._steer(held[None], target[e, j][None],
                                   left[e, j][None], silent[e, j][None])[0]
                np.testing.assert_allclose(flown[t, e, j], want, rtol=1e-12, atol=1e-12)
            arrivals += int(np.any(target[e, 1:] != target[e, :-1]))
            # the followers report from the report instant, not the step's end, with their
            # firmware's reference speed as their speed (not the measured airspeed)
            want = truth[t, e, at].copy()
            want[:, 4] = ref[t, e, at]
            np.testing.assert_array_equal(reported[e], want)
    # the test means something: some setpoint arrived mid-step
    assert arrivals > 0
