"""Export a policy folder as one self-contained ``.onnx`` file, and check it against its peers.

The graph is built directly with ``onnx.helper`` from the folder's arrays (no torch exporter),
folded as the numpy runtime folds them (``leader_brain.runtime.folded``), so that a single
observation crosses few nodes (each costs ~0.3-1 us in onnxruntime):

    obs (N, 59) -> BatchNormalization (mean, sqrt(var + eps)) -> Clip +-norm_clip  (normalization)
      mlp:        Gemm/Tanh layers -> (N, 12)
      structured: leader row: Gemm/Tanh layers on z -> last Gemm to (N, 12) (its 2 slots);
                  follower rows: first Gemm on z to (N, 5 * h) -> Reshape (N * 5, h) ->
                  Gemm/Tanh layers (one shared head) -> Reshape (N, 5 * h) -> last Gemm
                  (block-diagonal) adding the leader's (N, 12)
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
import numpy.typing as npt
import onnx
from onnx import TensorProto, helper, numpy_helper

from leader_brain.runtime.folded import FoldedActor, fold_actor
from leader_brain.runtime.onnx_policy import INPUT, META_KEY, OUTPUT, OUTPUT_NORM
from leader_brain.runtime.policy import NORM_EPS, NumpyPolicy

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

    def const(self, name: str, value: npt.ArrayLike) -> str:
        self.inits.append(numpy_helper.from_array(np.asarray(value, np.float32), name))
        return name

    def ints(self, name: str, value: list[int]) -> str:
        self.inits.append(numpy_helper.from_array(np.asarray(value, np.int64), name))
        return name

    def op(self, kind: str, *inputs: str, out: str | None = None, **attrs: Any) -> str:
        self._n += 1
        name = out if out is not None else f"{kind.lower()}_{self._n}"
        self.nodes.append(helper.make_node(kind, list(inputs), [name], name=f"n{self._n}",
                                           **attrs))
        return name


def _gemm(g: _Graph, x: str, name: str, wt: np.ndarray, c: np.ndarray | str, tanh: bool
          ) -> str:
    """``x @ wt + c`` (a bias array, or another node's output), then tanh if asked."""
    bias = c if isinstance(c, str) else g.const(f"{name}.b", c)
    y = g.op("Gemm", x, g.const(f"{name}.wt", wt), bias)
    return g.op("Tanh", y) if tanh else y


def _layers(g: _Graph, net: FoldedActor, z: str) -> str:
    """The folded layers (``leader_brain.runtime.folded``) as Gemm nodes: ``(N, act_dim)``.

    The leader row and the follower rows run as separate Gemms, the followers' as ONE over
    ``(N * 5, h)`` (they share a head): onnxruntime's batched MatMul over the stacked groups
    costs more than the two plain products, and Gemm carries its bias (and, for the last
    layer, the leader's output) inside the node.
    """
    h0 = net.widths[0]
    lead = _gemm(g, z, "lead.0", net.first_wt[:, :h0], net.first_b[:h0], tanh=True)
    fol = None
    if net.groups > 1:
        fol = g.op("Reshape", _gemm(g, z, "fol.0", net.first_wt[:, h0:], net.first_b[h0:],
                                    tanh=True), g.ints("rows.shape", [-1, h0]))
    for i, layer in enumerate(net.hidden, start=1):
        lead = _gemm(g, lead, f"lead.{i}", layer.lead_wt, layer.bias[0], tanh=True)
        if fol is not None and layer.fol_wt is not None:
            fol = _gemm(g, fol, f"fol.{i}", layer.fol_wt, layer.bias[1], tanh=True)
    h = net.widths[-1]
    out = _gemm(g, lead, "lead.last", net.last_wt[:h], net.last_b, tanh=False)
    if fol is not None:
        flat = g.op("Reshape", fol, g.ints("fol.flat", [-1, (net.groups - 1) * h]))
        out = _gemm(g, flat, "fol.last", net.last_wt[h:], out, tanh=False)
    return out


def build_model(arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> onnx.ModelProto:
    """The whole deterministic actor of a policy folder as an ONNX model."""
    net = fold_actor({k: np.asarray(v, dtype=np.float32) for k, v in arrays.items()}, meta)
    obs_dim, act_dim = int(meta["obs_dim"]), int(meta["act_dim"])
    g = _Graph()
    # (obs - mean) / std as ONE node: BatchNormalization in inference form with unit scale,
    # zero bias and var = std^2 (epsilon 0) is that affine map, ~0.2 us cheaper per call
    # than a Sub and a Div; sqrt(std^2) is std to within a float32 ulp.
    ones = np.ones(obs_dim, np.float32)
    z = g.op("BatchNormalization", INPUT, g.const("norm.scale", ones),
             g.const("norm.bias", np.zeros_like(ones)), g.const("norm.mean", net.mean[0]),
             g.const("norm.var", np.square(net.std[0].astype(np.float64)).astype(np.float32)),
             epsilon=0.0)
    z = g.op("Clip", z, g.const("norm.lo", np.float32(-net.norm_clip)),
             g.const("norm.hi", np.float32(net.norm_clip)))
    out = _layers(g, net, z)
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
    full = {**meta, "norm_clip": net.norm_clip,
            "norm_eps": float(meta.get("norm_eps", NORM_EPS))}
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
