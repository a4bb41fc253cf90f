"""Export a policy folder as one self-contained ``.onnx`` file, and check it against its peers.

The graph is built directly with ``onnx.helper`` from the folder's arrays (no torch exporter):

    obs (N, 59) -> Sub mean -> Div sqrt(var + eps) -> Clip +-norm_clip      (normalization)
      mlp:        MatMul/Add/Tanh layers -> (N, 12)
      structured: leader head on z -> (N, 2); follower head on (leader features, own
                  features, one-hot) per follower, the first layer split so the leader part
                  broadcasts over the five followers -> (N, 5, 2) -> (N, 10); Concat
    [Tanh for TD3/DDPG actors] -> Clip [-1, 1] = action_norm -> Mul action scale = action

so normalization, clipping and action scaling are all inside the file (SB3's own export guide
leaves the normalizer out: the classic trap). The policy's metadata travels in
``metadata_props`` and is checked at load (``leader_brain.runtime.onnx_policy``). A residual
policy's graph is its own action only; the controller it corrects stays numpy code outside.

``leader_brain.learning.parity`` compares the numpy runtime, onnxruntime and the torch actor
on the same observations.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from follower_firmware.swarm import NUM_FOLLOWERS
from leader_brain.runtime.onnx_policy import INPUT, META_KEY, OUTPUT, OUTPUT_NORM
from leader_brain.runtime.policy import NORM_CLIP, NORM_EPS, NumpyPolicy

OPSET = 17
IR_VERSION = 8
"""what onnxruntime releases of the last years all read"""
META_FIELDS = ("task", "comm_variant", "algo", "obs_layout", "action_scale", "config_hash",
               "format_version", "residual", "residual_scale")
"""also stored as plain metadata_props keys, for tools that show them (Netron)"""


class _Graph:
    """Nodes and initializers under construction, with unique names."""

    def __init__(self) -> None:
        self.nodes: list[onnx.NodeProto] = []
        self.inits: list[onnx.TensorProto] = []
        self._n = 0

    def const(self, name: str, value: np.ndarray) -> str:
        self.inits.append(numpy_helper.from_array(np.asarray(value, np.float32), name))
        return name

    def ints(self, name: str, value: list[int]) -> str:
        self.inits.append(numpy_helper.from_array(np.asarray(value, np.int64), name))
        return name

    def op(self, kind: str, *inputs: str, out: str | None = None) -> str:
        self._n += 1
        name = out if out is not None else f"{kind.lower()}_{self._n}"
        self.nodes.append(helper.make_node(kind, list(inputs), [name], name=f"n{self._n}"))
        return name


def _layers(arrays: dict[str, np.ndarray], head: str) -> int:
    n = 0
    while f"{head}.{n}.w" in arrays:
        n += 1
    return n


def _mlp(g: _Graph, arrays: dict[str, np.ndarray], head: str, x: str, start: int = 0) -> str:
    """Layers ``start..`` of a tanh MLP (no activation after the last)."""
    n = _layers(arrays, head)
    for i in range(start, n):
        w = g.const(f"{head}.{i}.wt", arrays[f"{head}.{i}.w"].T)
        x = g.op("Add", g.op("MatMul", x, w), g.const(f"{head}.{i}.b", arrays[f"{head}.{i}.b"]))
        if i < n - 1:
            x = g.op("Tanh", x)
    return x


def _followers(g: _Graph, arrays: dict[str, np.ndarray], z: str, lf: int, ff: int) -> str:
    """The shared follower head over all five followers: ``(N, 10)``."""
    w0, b0 = arrays["follower.0.w"], arrays["follower.0.b"]
    w_lead, w_own, w_hot = w0[:, :lf], w0[:, lf:lf + ff], w0[:, lf + ff:]
    lead = g.op("Slice", z, g.ints("lead.start", [0]), g.ints("lead.end", [lf]),
                g.ints("axis1", [1]))
    own = g.op("Slice", z, g.ints("own.start", [lf]), g.ints("own.end", [lf + NUM_FOLLOWERS * ff]),
               "axis1")
    own = g.op("Reshape", own, g.ints("own.shape", [-1, NUM_FOLLOWERS, ff]))
    lead_h = g.op("Unsqueeze", g.op("MatMul", lead, g.const("follower.0.wlead", w_lead.T)),
                  "axis1")  # (N, 1, h): the same leader term for every follower
    own_h = g.op("MatMul", own, g.const("follower.0.wown", w_own.T))  # (N, 5, h)
    # the one-hot index and the bias are constants: (5, h), broadcast over the batch
    hot_h = g.const("follower.0.hot", np.eye(NUM_FOLLOWERS, dtype=np.float32) @ w_hot.T + b0)
    x = g.op("Add", g.op("Add", own_h, lead_h), hot_h)
    if _layers(arrays, "follower") > 1:
        x = _mlp(g, arrays, "follower", g.op("Tanh", x), start=1)
    return g.op("Reshape", x, g.ints("fol.shape", [-1, 2 * NUM_FOLLOWERS]))


def build_model(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> onnx.ModelProto:
    """The whole deterministic actor of a policy folder as an ONNX model."""
    arrays = {k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}
    obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    norm_clip = float(meta.get("norm_clip", NORM_CLIP))
    std = np.sqrt(arrays["norm.var"] + np.float32(meta.get("norm_eps", NORM_EPS)))
    g = _Graph()
    z = g.op("Div", g.op("Sub", INPUT, g.const("norm.mean", arrays["norm.mean"])),
             g.const("norm.std", std))
    z = g.op("Clip", z, g.const("norm.lo", np.float32(-norm_clip)),
             g.const("norm.hi", np.float32(norm_clip)))
    if meta["arch"] == "mlp":
        out = _mlp(g, arrays, "body", z)
    else:
        lead = _mlp(g, arrays, "leader", z)
        fol = _followers(g, arrays, z, int(meta["leader_features"]),
                         int(meta["follower_features"]))
        out = g.op("Concat", lead, fol)
        g.nodes[-1].attribute.append(helper.make_attribute("axis", -1))
    if meta.get("output", "clip") == "tanh":
        out = g.op("Tanh", out)
    unit = g.op("Clip", out, g.const("act.lo", np.float32(-1.0)),
                g.const("act.hi", np.float32(1.0)), out=OUTPUT_NORM)
    scale = np.tile(np.asarray(meta["action_scale"], np.float32), act_dim // 2)
    g.op("Mul", unit, g.const("act.scale", scale), out=OUTPUT)
    graph = helper.make_graph(
        g.nodes, "swarm_policy",
        [helper.make_tensor_value_info(INPUT, TensorProto.FLOAT, ["N", obs_dim])],
        [helper.make_tensor_value_info(OUTPUT, TensorProto.FLOAT, ["N", act_dim]),
         helper.make_tensor_value_info(OUTPUT_NORM, TensorProto.FLOAT, ["N", act_dim])],
        g.inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", OPSET)],
                              producer_name="swarm-sitl", ir_version=IR_VERSION)
    full = {**meta, "norm_clip": norm_clip, "norm_eps": float(meta.get("norm_eps", NORM_EPS))}
    props = {META_KEY: json.dumps(full, sort_keys=True)}
    props.update({k: json.dumps(full[k]) for k in META_FIELDS if k in full})
    helper.set_model_props(model, props)
    onnx.checker.check_model(model, full_check=True)
    return model


def export_onnx(policy: NumpyPolicy, path: Path) -> Path:
    """Write ``policy`` as one ``.onnx`` file at ``path`` (replaced atomically)."""
    model = build_model(policy.arrays, policy.meta)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(model.SerializeToString())
    tmp.replace(path)
    return path
