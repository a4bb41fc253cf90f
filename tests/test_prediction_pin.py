"""The leader's prediction and the env's cached view, restructured for speed, fly exactly as
the plain batched version did: same numbers for the same seed."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from follower_firmware.kinematics import KinState, substep
from follower_firmware.setpoint import level_command, steer
from leader_brain.bridge import mission_from_scenario
from leader_brain.learning import core as core_module
from leader_brain.learning.core import FormationCore
from leader_brain.learning.envs.vector import FormationVectorEnv
from leader_brain.runtime.view import MAX_PREDICTION_S, Limits, predict
from swarm_sitl.model.config import load_scenario

LOSSY = ["comm.loss_prob=0.1", "comm.latency_s=0.1", "comm.jitter_s=0.02"]
_EPS_S = 1e-9


def batched_predict(states: np.ndarray, stamp_s: np.ndarray, now_s: np.ndarray,
                    targets: np.ndarray, cmd_s: np.ndarray, lim: Limits,
                    delay_s: float = 0.0) -> np.ndarray:
    """The prediction as it was before (commit 08b1467): every sample of the batch flown
    through every substep, the finished ones with a zero step (each substep the model's
    own, ``follower_firmware.kinematics.substep``, as the prediction's is now)."""
    out = np.array(states, dtype=float, copy=True)
    t = np.maximum(now_s[:, None] - stamp_s, 0.0)
    h = lim.dt_s / lim.substeps
    steps = int(np.ceil(min(float(t.max(initial=0.0)), MAX_PREDICTION_S) / h - 1e-6))
    x, y, psi, phi, v, w = (out[..., k] for k in range(6))
    rows, cols = np.arange(out.shape[0])[:, None], np.arange(out.shape[1])[None, :]
    for j in range(steps):
        tau = stamp_s + j * h
        run = tau < now_s[:, None] - _EPS_S
        if not run.any():
            break
        known = cmd_s[:, :, None] + delay_s <= tau[:, None, :] + _EPS_S
        when = np.where(known, cmd_s[:, :, None] + delay_s, -np.inf)
        pick = when.argmax(axis=1)
        left = when[rows, pick, cols] + lim.dt_s - tau
        fresh = left > _EPS_S
        f = lim.flight
        act = np.where(fresh[..., None],
                       steer(v, w, targets[rows, pick, cols], left, h, f.a_v_max_mps2,
                             f.alpha_phi_max_radps2),
                       level_command(phi, w, lim.k_bank_hz, lim.k_rate_hz, f.w_max_radps,
                                     f.alpha_phi_max_radps2))
        step = np.minimum(h, np.maximum(now_s[:, None] - tau, 0.0)) * run
        # the model's substep (what predict flies since the roll rate stops at the bank
        # limit there too); a zero step leaves a sample as it is
        s = substep(KinState(x, y, psi, phi, v, w), act[..., 0], act[..., 1], step, f)
        x[...], y[...], psi[...], phi[...], v[...], w[...] = s
    out[..., 2] = np.arctan2(np.sin(psi), np.cos(psi))
    return out


@pytest.fixture
def unoptimized(monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """The env as before: the batched prediction, and a view recomputed at every call."""
    original = FormationCore.view

    def fresh_view(self: FormationCore) -> object:
        self._view = None
        return original(self)

    with monkeypatch.context() as m:
        m.setattr(core_module, "predict", batched_predict)
        m.setattr(FormationCore, "view", fresh_view)
        yield


def test_prediction_matches_the_batched_version_on_mixed_ages() -> None:
    lim = Limits.of(mission_from_scenario(load_scenario("keep")))
    rng = np.random.default_rng(5)
    n, k = 64, 6
    states = np.column_stack([rng.uniform(-50, 50, (n * 5, 2)), rng.uniform(-3, 3, n * 5),
                              rng.uniform(-0.5, 0.5, n * 5), rng.uniform(12, 18, n * 5),
                              rng.uniform(-0.3, 0.3, n * 5)]).reshape(n, 5, 6)
    now = np.full(n, 10.0)
    # fresh, a substep old, a decision old, older than the prediction's horizon
    stamp = now[:, None] - rng.choice([0.0, 0.1, 0.5, 1.3, 2.7], (n, 5))
    cmd = now[:, None] - 0.5 * np.arange(k)[::-1][None, :] - rng.choice([0.0, 0.5], (n, 1))
    cmd[::7, :2] = -np.inf
    targets = np.concatenate([rng.uniform(12, 18, (n, k, 5, 1)),
                              rng.uniform(-0.3, 0.3, (n, k, 5, 1))], axis=-1)
    for delay in (0.0, 0.15):
        got = predict(states, stamp, now + delay, targets, cmd, lim, delay)
        want = batched_predict(states, stamp, now + delay, targets, cmd, lim, delay)
        assert np.array_equal(got, want)
        assert not np.array_equal(got[..., :2], states[..., :2])  # it did fly


def slot_rollout(sets: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """A residual training env's states and observations over 30 steps, zero corrections."""
    env = FormationVectorEnv(num_envs=24, scenario=load_scenario("keep", sets),
                             residual="slot", residual_scale=0.6, residual_leader=False)
    obs, _ = env.reset(seed=3)
    states, seen = [], [obs]
    rng = np.random.default_rng(1)
    for _ in range(30):
        obs, *_ = env.step(rng.uniform(-1, 1, (24, 12)))
        states.append(env.core.state.copy())
        seen.append(obs)
    return np.array(states), np.array(seen)


@pytest.mark.parametrize("sets", [[], LOSSY], ids=["ideal", "loss-latency"])
def test_env_rollout_matches_the_unoptimized_env(sets: list[str],
                                                 request: pytest.FixtureRequest) -> None:
    fast = slot_rollout(sets)
    request.getfixturevalue("unoptimized")
    slow = slot_rollout(sets)
    assert np.array_equal(fast[0], slow[0]) and np.array_equal(fast[1], slow[1])
