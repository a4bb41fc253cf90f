"""The leader's view of the swarm: everything an observation or a controller may use.

The env builds it from the protocol's deliveries; the leader process builds it from MAVLink
telemetry. Both feed the same :func:`leader_brain.runtime.observation.build_observation`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from follower_firmware.kinematics import FlightLimits, KinState, air_velocity, substep
from follower_firmware.params import FirmwareParams
from follower_firmware.setpoint import end_targets, level_command, steer
from leader_brain.runtime.mission import Mission


class LeaderView(NamedTuple):
    """Batched arrays, leading axis ``num_envs``.

    States use the layout of ``swarm_sitl.model.dynamics``: ``(x_m, y_m, psi_rad, phi_rad,
    speed_mps, w_radps)``.
    """

    own: np.ndarray
    """``(N, 6)`` the leader's own state"""
    followers: np.ndarray
    """``(N, 5, 6)`` each follower's state as last delivered to the leader"""
    age_s: np.ndarray
    """``(N, 5)`` seconds since that delivery (0 = fresh this step)"""
    ref_heading_rad: np.ndarray
    """``(N,)`` heading the slot bearings are measured from"""
    target: np.ndarray
    """``(N, 3)`` target circle ``(x_m, y_m, radius_m)``"""
    obstacle: np.ndarray
    """``(N, 3)`` obstacle circle ``(x_m, y_m, radius_m)``; radius 0 means none"""
    own_drift_mps: np.ndarray
    """``(N, 2)`` the leader's estimate of how the air carries it (wind), from its own track:
    :func:`track_drift`"""


def slot_positions(view: LeaderView, bearing_rad: np.ndarray, length_m: np.ndarray) -> np.ndarray:
    """World positions ``(N, 5, 2)`` of the slots around the leader."""
    ang = view.ref_heading_rad[:, None] + bearing_rad[None, :]
    offs = np.stack([np.cos(ang), np.sin(ang)], axis=-1) * length_m[None, :, None]
    pos: np.ndarray = view.own[:, None, :2] + offs
    return pos


MAX_PREDICTION_S = 2.0
"""older states are advanced no further: beyond this the guess is worse than the sample"""


def kept_decisions(dt_s: float) -> int:
    """How many of its last decisions' setpoints the leader remembers for :func:`predict`,
    in the env (on an ideal radio, its ring of setpoints, ``learning.delivery``) and in the
    leader process alike: the prediction's horizon and two more.

    A sample older than that is still flown ``MAX_PREDICTION_S`` from its own stamp, under
    the remembered setpoints only (before them: wings level), so the two leaders must
    remember the same ones: the leader process that kept more (22 at any step) predicted a
    follower never heard (known from the flight plan) differently from its 4th second on.
    """
    return 2 + math.ceil(MAX_PREDICTION_S / dt_s)


_EPS_S = 1e-9


DRIFT_TAU_S = 4.0
"""time constant of the leader's drift estimate: long enough to average out the gusts of one
step (sigma_xy up to 2 m/s gives about 0.5 m/s of spread), short enough to settle well
within the first fifth of a 100 s flight"""


def track_drift(drift_mps: np.ndarray, before: np.ndarray, after: np.ndarray,
                elapsed_s: float | np.ndarray) -> np.ndarray:
    """The leader's drift estimate ``(N, 2)`` updated from two of its own states ``(N, 6)``
    ``elapsed_s`` apart: how far it went over the ground minus what its heading and airspeed
    (averaged over the two ends) account for, smoothed over :data:`DRIFT_TAU_S`.

    A GPS ground velocity would do the same; the track needs nothing the leader's own
    vehicle does not already report, in the env and in flight alike.
    """
    dt = np.asarray(elapsed_s, dtype=float)
    air = 0.5 * (air_velocity(before) + air_velocity(after))
    seen = (after[..., :2] - before[..., :2]) / np.maximum(dt, _EPS_S)[..., None] - air
    gain = (1.0 - np.exp(-dt / DRIFT_TAU_S))[..., None]
    out: np.ndarray = drift_mps + gain * (seen - drift_mps)
    return out


class Limits(NamedTuple):
    """What the prediction needs of the model and the firmware: step, substeps, the flight
    limits, and the gains of the firmware's wings-level fallback."""

    dt_s: float
    substeps: int
    flight: FlightLimits
    k_bank_hz: float
    k_rate_hz: float

    @classmethod
    def of(cls, m: Mission) -> Limits:
        """The limits of a mission, with the firmware's default fallback gains."""
        fw = FirmwareParams()
        return cls(m.dt_s, m.substeps, m.limits, fw.k_bank_hz, fw.k_rate_hz)

    def targets(self, estimate: np.ndarray, action: np.ndarray) -> np.ndarray:
        """The ``(v_end, w_end)`` targets ``(..., 2)`` of setpoints ``action`` ``(..., 2)`` for
        vehicles the leader believes in ``estimate`` ``(..., 6)``."""
        f = self.flight
        return end_targets(estimate[..., 4], estimate[..., 5], action, self.dt_s,
                           f.v_min_mps, f.v_max_mps, f.w_max_radps)


def align_to_leader(followers: np.ndarray, own: np.ndarray, ahead_s: float) -> np.ndarray:
    """Followers predicted ``ahead_s`` past now, moved back by the leader's own straight-line
    travel over that time: positions relative to the leader at one instant, so a slot error
    is not biased by the leader's speed times the delay."""
    if ahead_s <= 0:
        return followers
    out = np.array(followers, dtype=float, copy=True)
    travel = own[..., 4] * ahead_s
    out[..., 0] -= (travel * np.cos(own[..., 2]))[..., None]
    out[..., 1] -= (travel * np.sin(own[..., 2]))[..., None]
    return out


def predict(states: np.ndarray, stamp_s: np.ndarray, now_s: np.ndarray, targets: np.ndarray,
            cmd_s: np.ndarray, lim: Limits, delay_s: float = 0.0) -> np.ndarray:
    """Each follower's state ``(N, 5, 6)`` at ``now_s`` ``(N,)`` from its sample at ``stamp_s``
    ``(N, 5)``, flown under the setpoints the leader sent: their targets ``targets``
    ``(N, K, 5, 2)`` (``Limits.targets``), decided at ``cmd_s`` ``(N, K)`` (-inf: none).

    This is how the leader plans with what it knows and how old it is. Each setpoint is
    assumed to arrive ``delay_s`` after its decision and to be steered to for one decision
    period from then, then the wings levelled at the speed held (the firmware's rules,
    ``follower_firmware.setpoint``), by the model's own substep
    (``follower_firmware.kinematics.substep``, roll rate stopped at the bank limit included),
    without noise; at most ``MAX_PREDICTION_S``; a state of age 0 comes back unchanged.
    """
    out = np.array(states, dtype=float, copy=True)
    # Only the samples older than now move, and each only while it is: flying the fresh
    # ones with zero steps (as one batch would) costs most of a lossy env's step.
    env, col = np.nonzero(stamp_s < now_s[:, None] - _EPS_S)
    if env.size:
        t = np.maximum(now_s[:, None] - stamp_s, 0.0)
        h = lim.dt_s / lim.substeps
        steps = int(np.ceil(min(float(t.max(initial=0.0)), MAX_PREDICTION_S) / h - 1e-6))
        if steps > 0:
            _fly(out, env, col, stamp_s[env, col], now_s[env], targets[env, :, col],
                 cmd_s[env], lim, delay_s, steps)
    out[..., 2] = np.arctan2(np.sin(out[..., 2]), np.cos(out[..., 2]))
    return out


def _fly(out: np.ndarray, env: np.ndarray, col: np.ndarray, stamp_s: np.ndarray,
         now_s: np.ndarray, targets: np.ndarray, cmd_s: np.ndarray, lim: Limits,
         delay_s: float, steps: int) -> None:
    """:func:`predict`'s substeps for the samples ``out[env, col]`` ``(M,)``, in place: their
    stamps and ends ``(M,)``, their setpoints' targets ``(M, K, 2)`` and decisions ``(M, K)``.

    A sample flies substep ``j`` while ``stamp + j * h < now``: the first ``n`` substeps, ``n``
    its own. Sorted by ``n`` (longest first), the samples still flying at substep ``j`` are a
    prefix, so each substep works on views of the sorted arrays instead of gathering and
    scattering the live ones; the arithmetic per sample is the same, so are the bits.
    """
    h = lim.dt_s / lim.substeps
    f = lim.flight
    offsets = np.arange(steps) * h
    flies = stamp_s[:, None] + offsets[None, :] < now_s[:, None] - _EPS_S
    n = flies.sum(axis=1)
    order = np.argsort(-n, kind="stable")
    n = n[order]
    # live[j]: how many (a prefix of the sorted samples) fly substep j
    live = np.searchsorted(-n, -np.arange(steps), side="left")
    env, col = env[order], col[order]
    stamp_s, now_s = stamp_s[order], now_s[order]
    arrive = (cmd_s + delay_s)[order]
    targets = targets[order]
    x, y, psi, phi, v, w = (out[env, col, k] for k in range(6))
    for j in range(steps):
        k = int(live[j])
        if k == 0:
            break
        tau = stamp_s[:k] + j * h
        # the newest setpoint arrived by tau, if less than one period before it
        when = np.where(arrive[:k] <= tau[:, None] + _EPS_S, arrive[:k], -np.inf)
        pick = when.argmax(axis=1)
        rows = np.arange(k)
        left = when[rows, pick] + lim.dt_s - tau
        vl, wl, phil = v[:k], w[:k], phi[:k]
        act = np.where((left > _EPS_S)[:, None],
                       steer(vl, wl, targets[rows, pick], left, h, f.a_v_max_mps2,
                             f.alpha_phi_max_radps2),
                       level_command(phil, wl, lim.k_bank_hz, lim.k_rate_hz, f.w_max_radps,
                                     f.alpha_phi_max_radps2))
        step = np.minimum(h, np.maximum(now_s[:k] - tau, 0.0))
        s = substep(KinState(x[:k], y[:k], psi[:k], phil, vl, wl), act[:, 0], act[:, 1],
                    step, f)
        x[:k], y[:k], psi[:k], phi[:k], v[:k], w[:k] = s
    for k, arr in enumerate((x, y, psi, phi, v, w)):
        out[env, col, k] = arr
