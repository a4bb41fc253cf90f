"""Where one inference call's time goes: numpy op by op, onnxruntime node by node.

    python tools/inference_breakdown.py [--task keep] [--calls 5000] [--rounds 15]

A diagnostic beside ``swarm bench leader`` (which gives the figures): each numpy operation of
the single-observation path (``leader_brain.runtime.folded.OneObservation``) timed alone on
its own buffers, and the exported graph cut after each node, each cut run through a bound
IOBinding, so a node's cost is the step from the previous cut (a cut's outputs are all its
leaves, so nothing is pruned). Times are the best of
``--rounds`` rounds of ``--calls`` calls (us per call), the rounds interleaved so a busy
machine slows all rows alike.
"""

from __future__ import annotations

import argparse
import timeit
from collections.abc import Callable

import numpy as np
import onnx
import onnxruntime as ort
from onnx import helper

from leader_brain.learning.onnx_export import build_model
from leader_brain.learning.parity import random_observations
from leader_brain.runtime.folded import OneObservation
from leader_brain.runtime.onnx_policy import INPUT
from leader_brain.runtime.policy import NumpyPolicy, load_npz_policy, shipped_policy_dir


def best_us(fns: dict[str, Callable[[], object]], calls: int, rounds: int) -> dict[str, float]:
    """The best time per call of each function, over interleaved rounds."""
    best = dict.fromkeys(fns, float("inf"))
    for _ in range(rounds):
        for name, fn in fns.items():
            best[name] = min(best[name], timeit.timeit(fn, number=calls) / calls * 1e6)
    return best


def numpy_ops(policy: NumpyPolicy, obs: np.ndarray) -> dict[str, Callable[[], object]]:
    """Each operation of the numpy single-observation path, on its own buffers."""
    one: OneObservation = policy._one  # a diagnostic looks inside
    s = one._steps[0] if one._steps else None
    ops: dict[str, Callable[[], object]] = {
        "whole act_physical": lambda: policy.act_physical(obs),
        "sub mean": lambda: obs - one._mean,
        "div std": lambda: obs / one._std,
        "max -clip": lambda: np.maximum(obs, one._lo),
        "min +clip (out=)": lambda: np.minimum(obs, one._hi, out=one._z_obs),
        "dot first (out=)": lambda: np.dot(one._z, one._first, out=one._x0_flat),
        "tanh first (out=)": lambda: np.tanh(one._x0, out=one._x0),
        "dot last": lambda: np.dot(one._x_last, one._last),
    }
    if s is not None:
        ops["dot hidden leader (out=)"] = lambda: np.dot(s.x_lead, s.lead_wt, out=s.y_lead)
        if s.fol_wt is not None:
            wt = s.fol_wt
            ops["dot hidden followers (out=)"] = lambda: np.dot(s.x_fol, wt, out=s.y_fol)
        ops["add hidden bias (out=)"] = lambda: np.add(s.y, s.bias, out=s.y)
        ops["tanh hidden (out=)"] = lambda: np.tanh(s.y, out=s.y)
    u, scale = policy.act(obs), policy._scale
    lo, hi = np.array(-1.0, np.float32), np.array(1.0, np.float32)
    ops["clip [-1, 1] (max, min)"] = lambda: np.minimum(np.maximum(u, lo), hi)

    def widen_and_scale() -> np.ndarray:
        a = u.astype(np.float64)
        a *= scale
        return a

    ops["to float64, scale in place"] = widen_and_scale
    return ops


def _session(model: onnx.ModelProto) -> ort.InferenceSession:
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(model.SerializeToString(), opts,
                                providers=["CPUExecutionProvider"])


def onnx_cuts(model: onnx.ModelProto, obs: np.ndarray) -> dict[str, Callable[[], object]]:
    """The graph cut after each node, each run through a bound IOBinding."""
    g = model.graph
    cuts: dict[str, Callable[[], object]] = {}
    # cut 0, one Identity node: what any run costs, whatever its graph
    for k, nodes in enumerate([[helper.make_node("Identity", [INPUT], ["copy"])],
                               *(list(g.node[:k + 1]) for k in range(len(g.node)))]):
        # every output no later node of the cut reads, so onnxruntime prunes nothing
        used = {i for n in nodes for i in n.input}
        leaves = [o for n in nodes for o in n.output if o not in used]
        cut = helper.make_model(
            helper.make_graph(nodes, "cut", list(g.input),
                              [helper.make_empty_tensor_value_info(o) for o in leaves],
                              [t for t in g.initializer if t.name in used]),
            opset_imports=list(model.opset_import), ir_version=model.ir_version)
        sess = _session(cut)
        binding = sess.io_binding()
        binding.bind_ortvalue_input(INPUT, ort.OrtValue.ortvalue_from_numpy(obs))
        for o, result in zip(leaves, sess.run(leaves, {INPUT: obs}), strict=True):
            binding.bind_ortvalue_output(o, ort.OrtValue.ortvalue_from_numpy(result))
        cuts[f"{k:2d} {nodes[-1].op_type} -> {nodes[-1].output[0]}"] = (
            lambda s=sess, b=binding: s.run_with_iobinding(b))
    return cuts


def main() -> None:
    """Print both breakdowns."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="keep")
    ap.add_argument("--calls", type=int, default=5000)
    ap.add_argument("--rounds", type=int, default=15)
    args = ap.parse_args()
    policy = load_npz_policy(shipped_policy_dir(args.task))
    obs = np.ascontiguousarray(random_observations(1, seed=0))
    print(f"numpy, one observation ({args.task} policy, {policy.arch}), us per call:")
    for name, us in best_us(numpy_ops(policy, obs), args.calls, args.rounds).items():
        print(f"  {name:<32}{us:7.2f}")
    print("onnxruntime, the exported graph cut after each node (bound IOBinding), us per run:")
    prev = 0.0
    for name, us in best_us(onnx_cuts(build_model(policy.arrays, policy.meta), obs),
                            args.calls, args.rounds).items():
        print(f"  {name:<40}{us:7.2f}  (+{us - prev:5.2f})")
        prev = us


if __name__ == "__main__":
    main()
