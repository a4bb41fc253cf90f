"""Policy folders: round trip, numpy/torch parity, and the torch-free runtime."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from float32_bound import act_bound

from leader_brain.learning.networks import GaussianActor
from leader_brain.learning.policy_file import save_policy, save_policy_arrays
from leader_brain.runtime.observation import OBS_DIM
from leader_brain.runtime.policy import PolicyFileError, load_policy

INFO = {"algo": "ppo-exp", "task": "keep", "seed": 7, "config_hash": "abc", "command": "x"}


def _trained_looking_actor(arch: str) -> GaussianActor:
    torch.manual_seed(0)
    actor = GaussianActor(arch, (32, 16), -0.5)
    with torch.no_grad():  # non-trivial weights and normalizer, as after training
        for p in actor.parameters():
            p.add_(0.3 * torch.randn_like(p))
    actor.norm.update(np.random.default_rng(0).normal(0.5, 2.0, (500, OBS_DIM)))
    return actor


def _obs(n: int = 256) -> np.ndarray:
    return np.random.default_rng(1).normal(0.0, 2.0, (n, OBS_DIM)).astype(np.float32)


@pytest.mark.parity
@pytest.mark.parametrize("arch", ["mlp", "structured"])
def test_numpy_runtime_matches_torch_actor(tmp_path: Path, arch: str) -> None:
    actor = _trained_looking_actor(arch)
    save_policy(tmp_path / "pol", actor, (1.5, 0.5), INFO)
    policy = load_policy(tmp_path / "pol")
    obs = _obs()
    want = actor.act_deterministic(torch.from_numpy(obs)).numpy()
    got = policy.act(obs)
    assert got.shape == (len(obs), 12) and got.dtype == np.float32
    # numpy's BLAS and torch's sum in orders of their own, chosen by CPU: the float32 bound
    # (tests/float32_bound.py), not a figure measured on one CPU (1e-6 failed on an AVX2 EPYC)
    assert np.all(np.abs(got - want) <= act_bound(policy.arrays, policy.meta, obs))
    assert np.all(np.abs(got) <= 1.0)
    assert np.any(np.abs(got) == 1.0) and np.any(np.abs(got) < 1.0)  # clip exercised
    np.testing.assert_allclose(policy.act_physical(obs), got.reshape(-1, 6, 2) * [1.5, 0.5],
                               rtol=1e-6)


def test_round_trip_keeps_metadata_and_weights(tmp_path: Path) -> None:
    actor = _trained_looking_actor("structured")
    save_policy(tmp_path / "pol", actor, (1.5, 0.5), INFO)
    save_policy(tmp_path / "pol", actor, (1.5, 0.5), INFO)  # overwriting works
    meta = json.loads((tmp_path / "pol" / "policy.json").read_text())
    assert {k: meta[k] for k in INFO} == INFO
    assert meta["obs_dim"] == OBS_DIM and meta["act_dim"] == 12
    assert meta["action_scale"] == [1.5, 0.5]
    pol = load_policy(tmp_path / "pol")
    np.testing.assert_array_equal(pol.act(_obs()), load_policy(tmp_path / "pol").act(_obs()))
    np.testing.assert_allclose(pol.folded.mean[0], actor.norm.mean.float().numpy())


@pytest.mark.parity
def test_tanh_output_actor(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    arrays = {"norm.mean": np.zeros(OBS_DIM, np.float32), "norm.var": np.ones(OBS_DIM, np.float32),
              "body.0.w": rng.normal(size=(8, OBS_DIM)).astype(np.float32),
              "body.0.b": rng.normal(size=8).astype(np.float32),
              "body.1.w": rng.normal(size=(12, 8)).astype(np.float32),
              "body.1.b": rng.normal(size=12).astype(np.float32)}
    save_policy_arrays(tmp_path / "p", arrays, "mlp", "tanh", (1.5, 0.5), INFO)
    obs = _obs(4)
    z = obs / np.sqrt(np.float32(1 + 1e-8))
    want = np.tanh(np.tanh(z @ arrays["body.0.w"].T + arrays["body.0.b"]) @ arrays["body.1.w"].T
                   + arrays["body.1.b"])
    policy = load_policy(tmp_path / "p")
    # the folded product and this one sum in different orders (and BLAS kernels)
    assert np.all(np.abs(policy.act(obs) - want) <= act_bound(arrays, policy.meta, obs))


def test_bad_policy_folders_raise_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(PolicyFileError, match="not a policy folder"):
        load_policy(tmp_path)
    actor = _trained_looking_actor("mlp")
    save_policy(tmp_path / "pol", actor, (1.5, 0.5), INFO)
    (tmp_path / "pol" / "weights.npz").write_bytes(b"garbage")
    with pytest.raises(PolicyFileError, match="not a readable .npz archive"):
        load_policy(tmp_path / "pol")
    meta = tmp_path / "pol" / "policy.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "format_version": 99}))
    with pytest.raises(PolicyFileError, match="format"):
        load_policy(tmp_path / "pol")
    with pytest.raises(ValueError, match="observation must be"):
        save_policy(tmp_path / "ok", actor, (1.5, 0.5), INFO)
        load_policy(tmp_path / "ok").act(np.zeros((3, 5), np.float32))


def test_runtime_does_not_import_torch(tmp_path: Path) -> None:
    save_policy(tmp_path / "pol", _trained_looking_actor("structured"), (1.5, 0.5), INFO)
    code = (
        "import sys, numpy as np\n"
        "from leader_brain.runtime.policy import load_policy\n"
        f"p = load_policy({str(tmp_path / 'pol')!r})\n"
        f"print(p.act(np.zeros((2, {OBS_DIM}), np.float32)).shape)\n"
        "assert 'torch' not in sys.modules and 'swarm_sitl' not in sys.modules\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(2, 12)"
