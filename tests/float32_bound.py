"""How far two float32 runs of the same actor may differ, from float32 arithmetic alone.

numpy (OpenBLAS), torch (MKL, ATen kernels) and onnxruntime (MLAS) compute the same
products in different orders, blocked, with or without FMA, split over any number of
threads, and each picks its kernels by CPU. None of them promises a summation order, so the
tolerance of a parity test must hold for every order: the classic forward error bound does
(Higham, *Accuracy and Stability of Numerical Algorithms*, 2nd ed., section 3.1). With
``u = 2**-24`` (float32's unit roundoff) and ``gamma(n) = n u / (1 - n u)``, a sum of ``n``
products computed in any order is within ``gamma(n) * sum |w_i x_i|`` of the exact sum.

Layer by layer, from the exact (float64) forward pass, this module carries a bound ``d`` on
how far one float32 run can be from exact:

* normalization ``(obs - mean) / sqrt(var + eps)``: four correctly rounded operations, so
  ``4 u |z|`` (the clip to +-10 is 1-Lipschitz);
* affine layer: the input's error through ``|W|`` plus ``gamma(fan_in + 2) (|W| (|x| + d) +
  |b|)`` (the bias, and the one-hot row the folded actor adds into it, are two more terms);
* tanh: the slope of tanh over the interval ``y +- dy`` (mean value theorem; small where
  tanh saturates) times ``dy``, plus the function's own error, ``TANH_U u |tanh|``;
* the action clip to [-1, 1] is 1-Lipschitz.

Two runs are each within ``d`` of exact, so within ``2 d`` of each other: :func:`act_bound`.
A bound, not an estimate: typical differences are ~100 times smaller (errors of random sign
add like sqrt(n), not n); a real bug (a wrong weight, normalizer or clip) costs ~1e-2 or more.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from follower_firmware.swarm import NUM_FOLLOWERS
from leader_brain.runtime.folded import NORM_CLIP, NORM_EPS, head_layers

U = 2.0 ** -24
"""float32 unit roundoff (half of np.finfo(np.float32).eps)"""
NORM_U = 4.0
"""roundings of the normalization: var + eps, sqrt, obs - mean, the division"""
TANH_U = 8.0
"""float32 tanh's relative error bound in units of U: measured max 1.1 (torch), 1.8 (numpy),
5.5 (onnxruntime's MLAS) over 6e6 points in [-12, 12]"""

F64 = np.ndarray


def _gamma(n: int) -> float:
    return n * U / (1.0 - n * U)


def _affine(wt: F64, b: F64, x: F64, d: F64) -> tuple[F64, F64]:
    """Exact pre-activation and its error bound, for input ``x`` known to within ``d``."""
    aw = np.abs(wt)
    y = x @ wt + b
    dy = d @ aw + _gamma(wt.shape[0] + 2) * ((np.abs(x) + d) @ aw + np.abs(b))
    return y, dy


def _tanh(y: F64, dy: F64) -> tuple[F64, F64]:
    t = np.tanh(y)
    slope = 1.0 - np.tanh(np.maximum(np.abs(y) - dy, 0.0)) ** 2
    dt = slope * dy
    return t, dt + TANH_U * U * (np.abs(t) + dt)


def _head(layers: list[tuple[np.ndarray, np.ndarray]], x: F64, d: F64) -> tuple[F64, F64]:
    for i, (wt, b) in enumerate(layers):
        x, d = _affine(wt.astype(np.float64), b.astype(np.float64), x, d)
        if i < len(layers) - 1:
            x, d = _tanh(x, d)
    return x, d


def run_bound(arrays: dict[str, np.ndarray], meta: dict[str, Any], obs: np.ndarray) -> F64:
    """``(N, act_dim)``: how far ONE float32 run's normalized action can be from exact."""
    a = {k: np.asarray(v, np.float64) for k, v in arrays.items()}
    std = np.sqrt(a["norm.var"] + float(meta.get("norm_eps", NORM_EPS)))
    lim = float(meta.get("norm_clip", NORM_CLIP))
    z = np.clip((np.asarray(obs, np.float32).astype(np.float64) - a["norm.mean"]) / std,
                -lim, lim)
    dz = NORM_U * U * np.abs(z)
    if meta["arch"] == "mlp":
        out, d = _head(head_layers(arrays, "body"), z, dz)
    else:
        n, lf, ff = len(z), int(meta["leader_features"]), int(meta["follower_features"])

        def fol_in(v: F64, eye: float) -> F64:
            return np.concatenate([
                np.broadcast_to(v[:, None, :lf], (n, NUM_FOLLOWERS, lf)),
                v[:, lf:].reshape(n, NUM_FOLLOWERS, ff),
                np.broadcast_to(eye * np.eye(NUM_FOLLOWERS), (n, NUM_FOLLOWERS, NUM_FOLLOWERS))],
                axis=-1)

        lead, dlead = _head(head_layers(arrays, "leader"), z, dz)
        fol, dfol = _head(head_layers(arrays, "follower"), fol_in(z, 1.0), fol_in(dz, 0.0))
        out = np.concatenate([lead, fol.reshape(n, -1)], axis=-1)
        d = np.concatenate([dlead, dfol.reshape(n, -1)], axis=-1)
    if meta.get("output", "clip") == "tanh":
        out, d = _tanh(out, d)
    return np.asarray(d)


def act_bound(arrays: dict[str, np.ndarray], meta: dict[str, Any], obs: np.ndarray) -> F64:
    """``(N, act_dim)``: how far two float32 runs' normalized actions ``act(obs)`` can differ
    (any two runtimes, kernels, summation orders or thread counts)."""
    return 2.0 * run_bound(arrays, meta, obs)


def physical_bound(arrays: dict[str, np.ndarray], meta: dict[str, Any], obs: np.ndarray
                   ) -> F64:
    """``(N, act_dim / 2, 2)``: the same for ``act_physical`` (scaled per UAV component; the
    float64 scaling adds ~1e-16)."""
    unit = act_bound(arrays, meta, obs)
    scale = np.asarray(meta["action_scale"], np.float64)
    return np.asarray(unit.reshape(len(obs), -1, 2) * scale * (1 + 4 * 2.0 ** -53))
