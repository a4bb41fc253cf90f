"""The actor as trained, layer by layer and unfolded: the reference the runtimes must match.

This is the numpy runtime's forward pass before the layers were folded
(``leader_brain.runtime.folded``), kept for the tests: each head as its own tanh MLP, the
follower head run on (leader features, own features, one-hot) per follower.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from follower_firmware.swarm import NUM_FOLLOWERS
from leader_brain.runtime.folded import NORM_CLIP, NORM_EPS, head_layers


def _mlp(layers: list[tuple[np.ndarray, np.ndarray]], x: np.ndarray) -> np.ndarray:
    for wt, b in layers[:-1]:
        x = np.tanh(x @ wt + b)
    wt, b = layers[-1]
    return np.asarray(x @ wt + b)


def reference_act(arrays: dict[str, np.ndarray], meta: dict[str, Any], obs: np.ndarray
                  ) -> np.ndarray:
    """Normalized actions ``(N, act_dim)`` in [-1, 1], computed head by head."""
    arrays = {k: np.asarray(v, np.float32) for k, v in arrays.items()}
    std = np.sqrt(arrays["norm.var"] + np.float32(meta.get("norm_eps", NORM_EPS)))
    lim = np.float32(meta.get("norm_clip", NORM_CLIP))
    z = np.clip((np.asarray(obs, np.float32) - arrays["norm.mean"]) / std, -lim, lim)
    if meta["arch"] == "mlp":
        out = _mlp(head_layers(arrays, "body"), z)
    else:
        n, lf, ff = len(z), int(meta["leader_features"]), int(meta["follower_features"])
        inputs = np.concatenate([
            np.broadcast_to(z[:, None, :lf], (n, NUM_FOLLOWERS, lf)),
            z[:, lf:].reshape(n, NUM_FOLLOWERS, ff),
            np.broadcast_to(np.eye(NUM_FOLLOWERS, dtype=np.float32), (n, NUM_FOLLOWERS,
                                                                       NUM_FOLLOWERS))],
            axis=-1)
        fol = _mlp(head_layers(arrays, "follower"), inputs).reshape(n, 2 * NUM_FOLLOWERS)
        out = np.concatenate([_mlp(head_layers(arrays, "leader"), z), fol], axis=-1)
    if meta.get("output", "clip") == "tanh":
        out = np.tanh(out)
    return np.clip(out, -1.0, 1.0)
