"""An exported ``.onnx`` policy run by onnxruntime (the ``[deploy]`` extra).

The graph (written by ``leader_brain.learning.onnx_export``) holds the whole deterministic
actor: observation normalization and its clip, the network, the output squashing, the clip to
[-1, 1] and the scaling to physical units. Its input ``obs`` is ``(N, OBS_DIM)`` float32; its
outputs are ``action`` ``(N, 12)`` in m/s^2 and rad/s^2 and ``action_norm`` ``(N, 12)`` in
[-1, 1]. The file's ``metadata_props`` carry the policy's metadata as JSON under
:data:`META_KEY` (the same fields as a folder's ``policy.json``), checked here at load.

A residual policy's graph gives its own action only: the scripted controller it corrects is
numpy code (``leader_brain.runtime.controllers``) and stays outside the graph; the pilot adds
them (``leader_brain.runtime.pilot``) from the metadata's ``residual`` and ``residual_scale``.

onnxruntime is imported here only, when an ONNX policy is loaded: the numpy runtime and
``swarm fly`` with an ``.npz`` policy never need it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from leader_brain.runtime.policy_meta import PolicyFileError, check_format, check_layout

META_KEY = "swarm.policy"
"""the metadata_props key holding the policy's metadata as JSON"""
INPUT = "obs"
OUTPUT = "action"
OUTPUT_NORM = "action_norm"
_DEPLOY_HINT = ("an .onnx policy needs onnxruntime (the [deploy] extra): "
                "pip install 'swarm-sitl[deploy]', or fly the .npz policy folder")


def _session(path: Path) -> Any:
    try:
        import onnxruntime as ort
    except ModuleNotFoundError as exc:
        raise PolicyFileError(f"{path}: {_DEPLOY_HINT}") from exc
    opts = ort.SessionOptions()
    # One decision is a few small matrix products: threads cost more than they save, and
    # the leader's companion shares its cores with the link.
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    # (the default level, said aloud: it fuses each Gemm with its Tanh)
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.log_severity_level = 3
    if not path.is_file():
        raise PolicyFileError(f"{path}: no such ONNX file")
    try:
        return ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    except Exception as exc:  # onnxruntime raises its own untyped errors for a bad file
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise PolicyFileError(f"{path}: not a loadable ONNX model ({first[:160]})") from exc


def _meta_of(session: Any, path: Path) -> dict[str, Any]:
    props = session.get_modelmeta().custom_metadata_map
    if META_KEY not in props:
        raise PolicyFileError(f"{path}: an ONNX model without swarm policy metadata "
                              f"({META_KEY!r}); export it with swarm export --format onnx")
    try:
        meta: dict[str, Any] = json.loads(props[META_KEY])
    except json.JSONDecodeError as exc:
        raise PolicyFileError(f"{path}: its {META_KEY!r} metadata is not JSON ({exc})") from exc
    check_format(meta, path)
    check_layout(meta, path)
    return meta


def read_onnx_meta(path: Path) -> dict[str, Any]:
    """The checked metadata of an ONNX policy file."""
    return _meta_of(_session(path), path)


class _OneObservation:
    """One observation per call through an IOBinding made once (the leader's hot path).

    ``session.run`` converts its input dict and output list on every call (~2.5 us of a
    ~10 us call); here the input and the physical action are bound once to numpy buffers
    that onnxruntime reads and writes in place, and a call is a copy in, the run and a copy
    out. One instance per thread: the buffers are shared between calls.
    """

    def __init__(self, session: Any, obs_dim: int, act_dim: int) -> None:
        import onnxruntime as ort  # present: the session was made by it
        self._session = session
        self._obs = np.zeros((1, obs_dim), np.float32)
        self._action = np.zeros((1, act_dim), np.float32)
        self._binding = session.io_binding()
        self._binding.bind_ortvalue_input(INPUT, ort.OrtValue.ortvalue_from_numpy(self._obs))
        self._binding.bind_ortvalue_output(OUTPUT,
                                           ort.OrtValue.ortvalue_from_numpy(self._action))
        self._per_uav = self._action.reshape(1, -1, 2)  # the shape returned, made once

    def __call__(self, obs: np.ndarray) -> NDArray[np.float64]:
        """Physical actions ``(1, 6, 2)`` float64 for one observation ``(1, obs_dim)``."""
        # (item assignment and np.array: the same casts as np.copyto and astype, ~0.15 us
        # less of a ~10 us call)
        self._obs[...] = obs  # casts to float32 as it copies
        self._session.run_with_iobinding(self._binding)
        return np.array(self._per_uav, dtype=np.float64)


class OnnxPolicy:
    """A deterministic actor in an onnxruntime session; same interface as ``NumpyPolicy``.

    Any swarm ``.onnx`` file runs here, the folded graphs of this version
    (``leader_brain.learning.onnx_export``) and the unfolded ones exported before, which
    compute the same actions, only slower.
    """

    def __init__(self, session: Any, meta: dict[str, Any]) -> None:
        self.meta = meta
        self.obs_dim = int(meta["obs_dim"])
        self._one_shape = (1, self.obs_dim)
        self._session = session
        inputs = [i.name for i in session.get_inputs()]
        outputs = [o.name for o in session.get_outputs()]
        if inputs != [INPUT] or OUTPUT not in outputs or OUTPUT_NORM not in outputs:
            raise PolicyFileError(f"the ONNX graph has inputs {inputs} and outputs {outputs}; "
                                  f"a swarm policy has {[INPUT]} and {[OUTPUT, OUTPUT_NORM]}")
        self._one = _OneObservation(session, self.obs_dim, int(meta["act_dim"]))

    @property
    def action_scale(self) -> NDArray[np.float64]:
        """Physical bound per UAV component ``(a_v_max_mps2, alpha_phi_max_radps2)``."""
        return np.asarray(self.meta["action_scale"], dtype=np.float64)

    def _checked(self, obs: np.ndarray) -> NDArray[np.float32]:
        obs = np.ascontiguousarray(obs, dtype=np.float32)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation must be (N, {self.obs_dim}), got {obs.shape}")
        return obs

    def _run(self, name: str, obs: np.ndarray) -> NDArray[np.float32]:
        out: NDArray[np.float32] = self._session.run([name], {INPUT: self._checked(obs)})[0]
        return out

    def act(self, obs: np.ndarray) -> NDArray[np.float32]:
        """Normalized actions ``(N, 12)`` in [-1, 1]."""
        return self._run(OUTPUT_NORM, obs)

    def act_physical(self, obs: np.ndarray) -> NDArray[np.float64]:
        """Physical actions ``(N, 6, 2)``, scaled inside the graph."""
        obs = np.asarray(obs)
        if obs.shape == self._one_shape:
            return self._one(obs)
        obs = self._checked(obs)
        out: NDArray[np.float32] = self._session.run([OUTPUT], {INPUT: obs})[0]
        return out.astype(np.float64).reshape(out.shape[0], -1, 2)


def load_onnx_policy(path: Path) -> OnnxPolicy:
    """Load and check an ``.onnx`` policy file (PolicyFileError with one line if unfit)."""
    session = _session(path)
    return OnnxPolicy(session, _meta_of(session, path))
