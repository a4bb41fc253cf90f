"""The folded actor (``leader_brain.runtime.folded``) computes what the unfolded layers do.

Both runtimes fold the layers at load and run a single observation on a path of its own
(buffers made once in numpy, an IOBinding in onnxruntime); each path is checked here against
the unfolded reference (``tests/reference_actor.py``) on random weights, for both archs.
Folding changes only the order of float32 sums, so each agrees to the float32 bound of
``tests/float32_bound.py``, whatever the CPU's kernels.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from float32_bound import act_bound, physical_bound
from random_policy import random_policy_dir
from reference_actor import reference_act

from leader_brain.learning.onnx_export import export_onnx
from leader_brain.learning.parity import random_observations
from leader_brain.runtime.observation import OBS_DIM
from leader_brain.runtime.policy import (
    NumpyPolicy,
    PolicyFileError,
    load_npz_policy,
    load_policy,
)

PRE_FOLD = Path(__file__).parent / "data" / "pre-fold-export"
"""a structured (16, 16) policy and its .onnx written by the exporter before the fold"""
CASES = [("mlp", (32, 16), "clip"), ("structured", (32, 16), "clip"),
         ("structured", (24,), "clip"), ("structured", (16, 16, 8), "tanh"),
         ("mlp", (8,), "tanh")]


def _one_at_a_time(policy: object, obs: np.ndarray) -> np.ndarray:
    act = policy.act_physical  # type: ignore[attr-defined]
    return np.concatenate([act(o[None]) for o in obs])


@pytest.mark.parity
@pytest.mark.parametrize(("arch", "hidden", "output"), CASES)
def test_folded_numpy_matches_the_unfolded_layers_in_batches_and_one_by_one(
        tmp_path: Path, arch: str, hidden: tuple[int, ...], output: str) -> None:
    policy = load_npz_policy(random_policy_dir(tmp_path, arch, output, hidden))
    obs = random_observations(600, seed=3)
    want = reference_act(policy.arrays, policy.meta, obs)
    assert np.all(np.abs(policy.act(obs) - want) <= act_bound(policy.arrays, policy.meta, obs))
    single = _one_at_a_time(policy, obs)
    bound = physical_bound(policy.arrays, policy.meta, obs)
    assert np.all(np.abs(single - want.reshape(-1, 6, 2) * [1.5, 0.5]) <= bound)
    # the single-observation path and the batch agree too, to the order of float32 sums
    assert np.all(np.abs(single - policy.act_physical(obs)) <= bound)
    assert np.any(np.abs(want) == 1.0) == (output == "clip")  # the clip is exercised


@pytest.mark.parity
@pytest.mark.parametrize(("arch", "hidden", "output"), CASES[:2] + CASES[3:4])
def test_folded_onnx_graph_matches_the_unfolded_layers_one_by_one(
        tmp_path: Path, arch: str, hidden: tuple[int, ...], output: str) -> None:
    policy = load_npz_policy(random_policy_dir(tmp_path, arch, output, hidden, seed=1))
    onnx_policy = load_policy(export_onnx(policy, tmp_path / "p.onnx"))
    obs = random_observations(300, seed=4)
    want = reference_act(policy.arrays, policy.meta, obs).reshape(-1, 6, 2) * [1.5, 0.5]
    bound = physical_bound(policy.arrays, policy.meta, obs)
    assert np.all(np.abs(_one_at_a_time(onnx_policy, obs) - want) <= bound)
    assert np.all(np.abs(onnx_policy.act_physical(obs) - want) <= bound)


def test_a_returned_action_is_not_overwritten_by_the_next_call(tmp_path: Path) -> None:
    path = random_policy_dir(tmp_path, "structured", "clip", (16, 16))
    obs = random_observations(2, seed=5)
    for policy in (load_npz_policy(path), load_policy(export_onnx(load_npz_policy(path),
                                                                  tmp_path / "p.onnx"))):
        first = policy.act_physical(obs[:1])
        kept = first.copy()
        second = policy.act_physical(obs[1:])
        np.testing.assert_array_equal(first, kept)
        assert not np.array_equal(first, second)


@pytest.mark.parity
def test_an_onnx_file_exported_before_the_fold_still_loads_and_agrees() -> None:
    old = load_policy(PRE_FOLD / "policy.onnx")
    policy = load_npz_policy(PRE_FOLD)
    obs = random_observations(300, seed=6)
    want = reference_act(policy.arrays, policy.meta, obs).reshape(-1, 6, 2) * [1.5, 0.5]
    bound = physical_bound(policy.arrays, policy.meta, obs)
    assert np.all(np.abs(old.act_physical(obs) - want) <= bound)
    assert np.all(np.abs(_one_at_a_time(old, obs) - want) <= bound)


def test_heads_that_cannot_fold_are_refused_in_one_line(tmp_path: Path) -> None:
    arrays = load_npz_policy(PRE_FOLD).arrays
    meta = load_npz_policy(PRE_FOLD).meta
    for change, needle in (({"follower.1.w": np.zeros((8, 16), np.float32),
                             "follower.1.b": np.zeros(8, np.float32)}, "follower head"),
                           ({"follower.0.w": np.zeros((16, 23), np.float32)}, "on 23 inputs")):
        with pytest.raises(PolicyFileError, match=needle) as err:
            NumpyPolicy({**arrays, **change}, meta)
        assert "\n" not in str(err.value)
    body = {"norm.mean": arrays["norm.mean"], "norm.var": arrays["norm.var"],
            "body.0.w": np.zeros((12, OBS_DIM), np.float32), "body.0.b": np.zeros(12, np.float32)}
    with pytest.raises(PolicyFileError, match="at least one hidden layer"):
        NumpyPolicy(body, {**meta, "arch": "mlp"})
