"""The actor's layers folded at load into the few large arrays one decision needs.

A structured actor, as trained, is a leader head on the whole normalized observation and one
follower head shared by the five followers, each follower seeing the leader features, its own
features and a one-hot of its index. Run as written, one observation costs some thirty small
array operations, and at one observation per call each operation's fixed cost (0.3-1 us in
numpy and in onnxruntime alike) is nearly all the time. Folded, the same arithmetic is:

* first layer: ONE matrix ``(obs_dim, G * h)`` over the whole normalized observation, column
  block ``g`` for group ``g`` (the leader, then followers 1..5). A follower's block holds the
  follower head's leader-feature rows and, at that follower's slot of the observation, its
  own-feature rows; zeros elsewhere. The one-hot's term is a constant per follower: it joins
  the bias.
* hidden layers: the hidden state is ``(G, h)``, one row per group; the leader row times the
  leader head's matrix, the five follower rows (one shared head) as ONE ``(5, h)`` product.
* last layer: ONE block-diagonal matrix ``(G * h, act_dim)`` sending each group's two outputs
  to its UAV's slot of the action.

An ``mlp`` actor is the case ``G = 1`` without a follower head. Only the order of float32 sums
changes: parity with the unfolded layers and the torch actor stays ~1e-7
(``leader_brain.learning.parity``). Numpy runs these arrays here; the ONNX export
(``leader_brain.learning.onnx_export``) writes the same arrays into its graph.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from follower_firmware.policy_file import NORM_CLIP, NORM_EPS
from follower_firmware.swarm import NUM_FOLLOWERS
from leader_brain.runtime.policy_meta import PolicyFileError

F32 = NDArray[np.float32]
GROUPS = 1 + NUM_FOLLOWERS
"""rows of a structured actor's hidden state: the leader, then the followers"""

Layers = list[tuple[F32, F32]]
"""a tanh MLP head's (weight transposed to (in, out), bias) per layer"""


@dataclass(frozen=True)
class Hidden:
    """One hidden layer of the folded actor: ``x (G, h) -> tanh(x @ wt + bias) (G, h')``."""

    lead_wt: F32
    """``(h, h')``, for row 0 (the leader, or an mlp's only row)"""
    fol_wt: F32 | None
    """``(h, h')``, for rows 1.. (the followers, one shared head); None for an mlp"""
    bias: F32
    """``(G, h')``: the leader head's bias in row 0, the follower head's in the others"""


@dataclass(frozen=True)
class FoldedActor:
    """The deterministic actor up to its output squashing: normalization, then the layers."""

    groups: int
    """rows of the hidden state: GROUPS (structured) or 1 (mlp)"""
    mean: F32
    """``(1, obs_dim)``: 2-D, since broadcasting a single observation costs time"""
    std: F32
    """``(1, obs_dim)``: ``sqrt(var + eps)``, divided by as the torch normalizer does"""
    norm_clip: float
    first_wt: F32
    """``(obs_dim, G * h0)``"""
    first_b: F32
    """``(G * h0,)``"""
    hidden: tuple[Hidden, ...]
    last_wt: F32
    """``(G * h_last, act_dim)``, block-diagonal over the groups"""
    last_b: F32
    """``(act_dim,)``"""

    @property
    def widths(self) -> list[int]:
        """Width of one row of the hidden state after the first and each hidden layer."""
        return [self.first_wt.shape[1] // self.groups, *(h.bias.shape[1] for h in self.hidden)]


def head_layers(arrays: dict[str, np.ndarray], head: str) -> Layers:
    """The layers ``head.0``, ``head.1``, ... of a policy's arrays, weights transposed."""
    out: Layers = []
    while f"{head}.{len(out)}.w" in arrays:
        i = len(out)
        out.append((np.ascontiguousarray(arrays[f"{head}.{i}.w"].T, np.float32),
                    np.asarray(arrays[f"{head}.{i}.b"], np.float32)))
    return out


def _block_diag(blocks: list[F32]) -> F32:
    rows, cols = sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols), np.float32)
    r = c = 0
    for b in blocks:
        out[r:r + b.shape[0], c:c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


def _check_heads(lead: Layers, fol: Layers, lf: int, ff: int) -> None:
    shapes = [w.shape[1] for w, _ in lead], [w.shape[1] for w, _ in fol]
    fin = fol[0][0].shape[0] if fol else 0
    if len(lead) < 2 or shapes[0] != shapes[1] or fin != lf + ff + NUM_FOLLOWERS:
        raise PolicyFileError(f"weights: leader head widths {shapes[0]}, follower head "
                              f"{shapes[1]} on {fin} inputs; a structured actor's heads have "
                              f"the same hidden layers (at least one) and the follower head "
                              f"reads {lf + ff + NUM_FOLLOWERS}; train or export it again")


def _fold_first(lw: F32, lb: F32, fw: F32, fb: F32, lf: int, ff: int) -> tuple[F32, F32]:
    """The leader head's and the five follower inputs' first layers as one matrix."""
    h = lw.shape[1]
    wt = np.zeros((lw.shape[0], GROUPS * h), np.float32)
    wt[:, :h] = lw
    bias = [lb]
    for k in range(NUM_FOLLOWERS):
        block = wt[:, (k + 1) * h:(k + 2) * h]
        block[:lf] = fw[:lf]
        own = lf + k * ff
        block[own:own + ff] = fw[lf:lf + ff]
        bias.append(fb + fw[lf + ff + k])  # the one-hot's row for follower k
    return wt, np.concatenate(bias)


def _fold_structured(arrays: dict[str, np.ndarray], lf: int, ff: int
                     ) -> tuple[F32, F32, tuple[Hidden, ...], F32, F32]:
    lead, fol = head_layers(arrays, "leader"), head_layers(arrays, "follower")
    _check_heads(lead, fol, lf, ff)
    first_wt, first_b = _fold_first(*lead[0], *fol[0], lf, ff)
    hidden = tuple(Hidden(lw, fw, np.stack([lb, *[fb] * NUM_FOLLOWERS]))
                   for (lw, lb), (fw, fb) in zip(lead[1:-1], fol[1:-1], strict=True))
    (lw, lb), (fw, fb) = lead[-1], fol[-1]
    last_wt = _block_diag([lw, *[fw] * NUM_FOLLOWERS])
    return first_wt, first_b, hidden, last_wt, np.concatenate([lb, *[fb] * NUM_FOLLOWERS])


def _fold_mlp(arrays: dict[str, np.ndarray]) -> tuple[F32, F32, tuple[Hidden, ...], F32, F32]:
    body = head_layers(arrays, "body")
    if len(body) < 2:
        raise PolicyFileError(f"weights: an mlp actor of {len(body)} layer(s); it needs at "
                              f"least one hidden layer; train or export the policy again")
    hidden = tuple(Hidden(w, None, b[None]) for w, b in body[1:-1])
    return (*body[0], hidden, *body[-1])


def fold_actor(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> FoldedActor:
    """Fold a policy's arrays (``weights.npz``) as its metadata describes them."""
    var = np.asarray(arrays["norm.var"], np.float32)
    std = np.sqrt(var + np.float32(meta.get("norm_eps", NORM_EPS)))
    if meta["arch"] == "mlp":
        groups, parts = 1, _fold_mlp(arrays)
    else:
        groups = GROUPS
        parts = _fold_structured(arrays, int(meta["leader_features"]),
                                 int(meta["follower_features"]))
    first_wt, first_b, hidden, last_wt, last_b = parts
    return FoldedActor(groups, np.asarray(arrays["norm.mean"], np.float32)[None], std[None],
                       float(meta.get("norm_clip", NORM_CLIP)), first_wt, first_b, hidden,
                       last_wt, last_b)


def normalize(net: FoldedActor, obs: F32) -> F32:
    """Observations ``(N, obs_dim)`` normalized and clipped to +-norm_clip."""
    lim = np.float32(net.norm_clip)
    # np.clip's wrapper costs more than the two ufuncs on a single observation
    z: F32 = np.minimum(np.maximum((obs - net.mean) / net.std, -lim), lim)
    return z


def forward(net: FoldedActor, z: F32) -> F32:
    """The layers on normalized observations ``(N, obs_dim)``: ``(N, act_dim)``, unsquashed."""
    n = len(z)
    x = np.tanh(z @ net.first_wt + net.first_b).reshape(n, net.groups, net.widths[0])
    for layer in net.hidden:
        y = x[:, :1] @ layer.lead_wt
        if layer.fol_wt is not None:
            y = np.concatenate([y, x[:, 1:] @ layer.fol_wt], axis=1)
        x = np.tanh(y + layer.bias)
    out: F32 = x.reshape(n, -1) @ net.last_wt + net.last_b
    return out


CACHE_LINE_B = 64


def aligned(a: np.ndarray) -> F32:
    """A float32 copy of ``a`` that starts on a cache line (64 bytes).

    numpy's allocator aligns to 16 bytes only, so where a small buffer or matrix starts
    varies from run to run, and with it how many of the products' vector loads straddle
    two cache lines: 5-10 % of the one-observation call in a measurement.
    """
    src = np.asarray(a, np.float32)
    raw = np.empty(src.nbytes + CACHE_LINE_B, np.uint8)
    start = -raw.ctypes.data % CACHE_LINE_B
    out: F32 = raw[start:start + src.nbytes].view(np.float32).reshape(src.shape)
    out[...] = src
    return out


@dataclass(frozen=True)
class _Step:
    """One hidden layer's aligned matrices and views into the state buffers (slicing per
    call costs time)."""

    lead_wt: F32
    fol_wt: F32 | None
    bias: F32
    x_lead: F32
    x_fol: F32
    y: F32
    y_lead: F32
    y_fol: F32


class OneObservation:
    """:func:`normalize` then :func:`forward` for ONE observation, in buffers made once.

    The leader decides on one observation at a time, so here every operation writes into a
    buffer allocated at load (``out=``) and reads only precomputed views; ``np.dot`` stands
    in for ``@`` (it skips matmul's broadcasting set-up, ~0.4 us a call). The normalized
    observation and the last hidden state sit in buffers ending in a constant 1 that meets a
    bias row appended to the first and last matrices: each bias rides in its product.
    One instance per thread: the buffers are shared between calls; the returned array is not.
    """

    def __init__(self, net: FoldedActor) -> None:
        obs_dim, g, widths = net.mean.shape[1], net.groups, net.widths
        self._mean, self._std = aligned(net.mean), aligned(net.std)
        self._lo, self._hi = np.array(-net.norm_clip, np.float32), np.array(net.norm_clip,
                                                                            np.float32)
        self._z = aligned(np.ones((1, obs_dim + 1)))
        self._z_obs = self._z[:, :obs_dim]
        self._first = aligned(np.vstack([net.first_wt, net.first_b]))
        self._last = aligned(np.vstack([net.last_wt, net.last_b]))
        self._x_last = aligned(np.ones((1, g * widths[-1] + 1)))
        states = [aligned(np.zeros((g, w))) for w in widths[:-1]]
        states.append(self._x_last[:, :-1].reshape(g, widths[-1]))
        self._x0, self._x0_flat = states[0], states[0].reshape(1, -1)
        self._steps = [
            _Step(aligned(layer.lead_wt), None if layer.fol_wt is None else aligned(layer.fol_wt),
                  aligned(layer.bias), x[:1], x[1:], y, y[:1], y[1:])
            for layer, x, y in zip(net.hidden, states[:-1], states[1:], strict=True)]

    def __call__(self, obs: F32) -> F32:
        """``(1, act_dim)`` unsquashed for one observation ``(1, obs_dim)`` float32."""
        np.minimum(np.maximum((obs - self._mean) / self._std, self._lo), self._hi,
                   out=self._z_obs)
        np.dot(self._z, self._first, out=self._x0_flat)
        np.tanh(self._x0, out=self._x0)
        for s in self._steps:
            np.dot(s.x_lead, s.lead_wt, out=s.y_lead)
            if s.fol_wt is not None:
                np.dot(s.x_fol, s.fol_wt, out=s.y_fol)
            np.tanh(np.add(s.y, s.bias, out=s.y), out=s.y)
        out: F32 = np.dot(self._x_last, self._last)
        return out
