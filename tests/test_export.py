"""``swarm export``: the ONNX graph holds the whole actor, its metadata travels and is checked."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import onnx
import pytest
from float32_bound import physical_bound
from random_policy import random_policy_dir

from leader_brain.bridge import mission_from_scenario
from leader_brain.cli import main
from leader_brain.learning.onnx_export import export_onnx
from leader_brain.learning.parity import (
    TOLERANCE,
    parity,
    random_observations,
    recorded_observations,
    torch_physical,
    worst,
)
from leader_brain.runtime.observation import OBS_DIM, build_observation
from leader_brain.runtime.onnx_policy import META_KEY
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import (
    PolicyFileError,
    check_fits,
    load_npz_policy,
    load_policy,
    read_meta,
    shipped_policy_dir,
)
from leader_brain.runtime.view import LeaderView
from swarm_sitl.model.config import load_scenario


@pytest.mark.parity
@pytest.mark.parametrize(("arch", "output"), [("mlp", "clip"), ("structured", "clip"),
                                              ("structured", "tanh")])
def test_numpy_onnxruntime_and_torch_agree_on_random_and_recorded(
        tmp_path: Path, arch: str, output: str, monkeypatch: pytest.MonkeyPatch) -> None:
    policy = load_npz_policy(random_policy_dir(tmp_path, arch, output))
    onnx_path = export_onnx(policy, tmp_path / "p.onnx")
    recorded = recorded_observations(policy)  # flown once: the flight is most of the time
    monkeypatch.setattr("leader_brain.learning.parity.recorded_observations",
                        lambda p: recorded)
    result = parity(policy, onnx_path)
    onnx_policy = load_policy(onnx_path)
    for name, obs in (("random", random_observations()), ("recorded", recorded)):
        assert result[name]["observations"] == len(obs) >= 800
        want = policy.act_physical(obs)
        # each runtime sums in its own order, by CPU: within the float32 bound of every action
        bound = physical_bound(policy.arrays, policy.meta, obs)
        for runtime, got in (("onnxruntime", onnx_policy.act_physical(obs)),
                             ("torch", torch_physical(policy, obs))):
            assert got is not None and np.all(np.abs(got - want) <= bound), runtime
            assert result[name][runtime] == float(np.max(np.abs(got - want)))  # what it reports
    # the clip inside the graph is exercised, not only the linear part
    unit = onnx_policy.act(random_observations())
    assert np.any(np.abs(unit) < 1.0)
    assert np.any(np.abs(unit) == 1.0) == (output == "clip")


@pytest.mark.parity
@pytest.mark.parametrize("task", ["keep", "obstacle"])
def test_shipped_policies_export_with_parity(tmp_path: Path, task: str) -> None:
    # What a user relies on: `swarm export` accepts the shipped policies (its check is
    # TOLERANCE, 1e-5). They differ by ~3e-7 across runtimes and kernels, 30 times less.
    policy = load_npz_policy(shipped_policy_dir(task))
    assert worst(parity(policy, export_onnx(policy, tmp_path / f"{task}.onnx"))) <= TOLERANCE


def test_metadata_travels_inside_the_onnx_file(tmp_path: Path) -> None:
    path = export_onnx(load_npz_policy(random_policy_dir(tmp_path, "structured", "clip")),
                       tmp_path / "p.onnx")
    props = {p.key: p.value for p in onnx.load(str(path)).metadata_props}
    meta = json.loads(props[META_KEY])
    for key in ("task", "comm_variant", "obs_layout", "action_scale", "config_hash",
                "format_version", "obs_dim", "norm_clip"):
        assert key in meta, key
    assert json.loads(props["task"]) == "keep" and json.loads(props["action_scale"]) == [1.5, 0.5]
    assert read_meta(path)["config_hash"] == "0123456789abcdef"
    with pytest.raises(PolicyFileError, match="trained for task 'keep'"):
        check_fits(read_meta(path), "change", "protocol")


def _rewrite_meta(src: Path, dest: Path, **change: object) -> Path:
    model = onnx.load(str(src))
    for prop in model.metadata_props:
        if prop.key == META_KEY:
            prop.value = json.dumps({**json.loads(prop.value), **change})
    onnx.save(model, str(dest))
    return dest


def test_a_mismatched_or_foreign_onnx_file_is_refused_in_one_line(tmp_path: Path) -> None:
    good = export_onnx(load_npz_policy(random_policy_dir(tmp_path, "mlp", "clip")),
                       tmp_path / "p.onnx")
    cases = {
        "format": (_rewrite_meta(good, tmp_path / "f.onnx", format_version=99), "format 99"),
        "layout": (_rewrite_meta(good, tmp_path / "l.onnx", follower_features=11),
                   "follower_features 11 (this build: 10)"),
    }
    bare = onnx.load(str(good))
    del bare.metadata_props[:]
    onnx.save(bare, str(tmp_path / "bare.onnx"))
    cases["bare"] = (tmp_path / "bare.onnx", "without swarm policy metadata")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    cases["junk"] = (tmp_path / "junk.onnx", "not a loadable ONNX model")
    cases["absent"] = (tmp_path / "absent.onnx", "no such ONNX file")
    for path, needle in cases.values():
        with pytest.raises(PolicyFileError, match=needle.replace("(", r"\(").replace(")", r"\)")
                           ) as err:
            load_policy(path)
        assert "\n" not in str(err.value)


@pytest.mark.parity
def test_a_residual_export_keeps_its_controller_outside_the_graph(tmp_path: Path) -> None:
    npz = load_npz_policy(shipped_policy_dir("obstacle"))
    onnx_policy = load_policy(export_onnx(npz, tmp_path / "obstacle.onnx"))
    assert onnx_policy.meta["residual"] == "slot" and onnx_policy.meta["residual_scale"] == 0.3
    mission = mission_from_scenario(load_scenario("obstacle"))
    rng = np.random.default_rng(3)
    own = np.array([[200.0, -300.0, np.pi / 2, 0.05, 15.0, 0.0]])
    view = LeaderView(own, own[:, None, :] + rng.normal(0, 8, (1, 5, 6)) * [1, 1, 0, 0, 0, 0],
                      np.zeros((1, 5)), np.array([np.pi / 2]), np.array([[200.0, 400.0, 40.0]]),
                      np.array([[200.0, 0.0, 30.0]]), np.array([[1.0, -2.0]]))
    a = make_policy_pilot(npz, mission)(view)
    b = make_policy_pilot(onnx_policy, mission)(view)
    # the same float64 controller in both; the graph's correction, scaled by residual_scale,
    # within the float32 bound (the clip to the limits is 1-Lipschitz)
    bound = 0.3 * physical_bound(npz.arrays, npz.meta, build_observation(view, mission))
    assert np.all(np.abs(b - a) <= bound + 1e-12)
    # the graph alone is the correction, not the flown action
    assert np.max(np.abs(onnx_policy.act_physical(
        np.zeros((1, OBS_DIM), np.float32)))) <= 1.5


def test_export_command_prints_parity_and_refuses_bad_destinations(tmp_path: Path, capsys
                                                                   ) -> None:
    src = random_policy_dir(tmp_path, "mlp", "clip")
    assert main(["export", str(src), "--to", str(tmp_path / "out.onnx")]) == 0
    out = capsys.readouterr().out
    assert "onnx; task keep, comm protocol, config 0123456789abcdef" in out
    assert "random   (2000 obs): onnxruntime" in out and "torch" in out
    assert main(["export", str(src), "--to", str(tmp_path / "dir"), "--format", "onnx"]) == 2
    assert "one file ending in .onnx" in capsys.readouterr().err
    assert main(["export", str(src), "--to", str(tmp_path / "npz")]) == 0
    meta = json.loads((tmp_path / "npz" / "policy.json").read_text())
    assert meta["norm_clip"] == 10.0 and meta["norm_eps"] == 1e-8  # baked into the file


def test_without_onnxruntime_an_onnx_policy_says_which_extra(tmp_path: Path) -> None:
    path = export_onnx(load_npz_policy(random_policy_dir(tmp_path, "mlp", "clip")),
                       tmp_path / "p.onnx")
    code = ("import sys; sys.modules['onnxruntime'] = None\n"
            "from leader_brain.runtime.policy import load_policy, PolicyFileError\n"
            f"try:\n    load_policy({str(path)!r})\n"
            "except PolicyFileError as e:\n    print(e)\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "needs onnxruntime (the [deploy] extra)" in res.stdout, res.stdout + res.stderr


def test_bench_leader_times_every_phase_for_both_runtimes(capsys) -> None:
    assert main(["bench", "leader", "--passes", "1", "--inference-calls", "200", "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    for runtime in ("numpy", "onnxruntime"):
        assert r[runtime]["decisions"] == r["steps"] > 50
        for phase in ("gather", "observation", "inference", "send", "total", "inference_alone"):
            f = r[runtime][phase]
            assert 0 < f["p50_us"] <= f["p99_us"] <= f["p999_us"] <= f["max_us"]
        # the decision loop leaves no garbage for the cyclic collector (the leader freezes its
        # start-up heap); a leak of ~10 containers a decision would cost a collection per 70
        assert r[runtime]["gc_collections"] <= 1
    assert r["ratio_onnx_over_numpy"]["inference"] > 0
    assert main(["bench", "leader", "--passes", "0"]) == 2
