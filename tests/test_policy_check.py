"""A policy that cannot fly is refused at load, in one line, by every command that would fly
or ship it (eval, sitl, fly, export), before anything flies."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from leader_brain.cli import main
from leader_brain.runtime.policy import shipped_policy_dir

Damage = Callable[[Path], None]


def _meta(d: Path, **changes: object) -> None:
    meta = json.loads((d / "policy.json").read_text())
    for key, value in changes.items():
        if value is None:
            meta.pop(key)
        else:
            meta[key] = value
    (d / "policy.json").write_text(json.dumps(meta))


def _arrays(d: Path, change: Callable[[dict[str, np.ndarray]], None]) -> None:
    with np.load(d / "weights.npz") as data:
        arrays = {k: data[k].copy() for k in data.files}
    change(arrays)
    np.savez(d / "weights.npz", **arrays)


def _nan_weight(a: dict[str, np.ndarray]) -> None:
    name = next(k for k in sorted(a) if not k.startswith("norm."))
    a[name].flat[0] = np.nan


CASES: dict[str, tuple[Damage, str]] = {
    "nan weights": (lambda d: _arrays(d, _nan_weight), "NaN or infinite"),
    "negative variance": (lambda d: _arrays(d, lambda a: a["norm.var"].__setitem__(0, -1.0)),
                          "norm.var is negative"),
    "short normaliser": (lambda d: _arrays(d, lambda a: a.update(
        {"norm.mean": a["norm.mean"][:5]})), "norm.mean has 5 entries"),
    "nan residual_scale": (lambda d: _meta(d, residual="slot", residual_scale=float("nan")),
                           "residual_scale must be a finite number"),
    "unknown residual": (lambda d: _meta(d, residual="autopilot9000"),
                         "residual 'autopilot9000' is not one of"),
    "action_scale beyond the limits": (lambda d: _meta(d, action_scale=[40.0, 9.0]),
                                       "mission's limits are"),
    "no arch": (lambda d: _meta(d, arch=None), "lacks arch"),
    "no action_scale": (lambda d: _meta(d, action_scale=None), "lacks action_scale"),
    "a JSON list": (lambda d: (d / "policy.json").write_text("[1, 2]"), "must be a JSON object"),
    "policy.json a directory": (lambda d: ((d / "policy.json").unlink(),
                                           (d / "policy.json").mkdir()), "IsADirectoryError"),
}


def _damaged(tmp_path: Path, case: str) -> Path:
    d = tmp_path / "policy"
    shutil.copytree(shipped_policy_dir("keep"), d)
    CASES[case][0](d)
    return d


def _one_line_error(capsys: pytest.CaptureFixture[str], argv: list[str], expect: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert expect in err, err


@pytest.mark.parametrize("case", sorted(CASES))
def test_eval_refuses_a_policy_that_cannot_fly(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               case: str) -> None:
    d = _damaged(tmp_path, case)
    _one_line_error(capsys, ["eval", "--policy", str(d), "--episodes", "2"], CASES[case][1])


@pytest.mark.parametrize("case", ["nan weights", "unknown residual", "short normaliser",
                                  "action_scale beyond the limits", "no arch"])
def test_sitl_refuses_it_before_anything_flies(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                               case: str) -> None:
    d = _damaged(tmp_path, case)
    _one_line_error(capsys, ["sitl", "--policy", str(d), "--log-dir", str(tmp_path / "run"),
                             "--gcs", "udpout:127.0.0.1:9"], CASES[case][1])
    assert not (tmp_path / "run" / "run.json").exists()


@pytest.mark.parametrize("case", ["nan weights", "negative variance", "no action_scale",
                                  "a JSON list"])
def test_export_refuses_it_too(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                               case: str) -> None:
    d = _damaged(tmp_path, case)
    _one_line_error(capsys, ["export", str(d), "--to", str(tmp_path / "out")], CASES[case][1])


def test_the_shipped_policies_pass_the_check() -> None:
    from leader_brain.bridge import mission_from_scenario
    from leader_brain.runtime.policy_check import load_checked_policy
    from swarm_sitl.model.config import load_scenario

    for task in ("keep",):
        load_checked_policy("default", mission_from_scenario(load_scenario(task)), task)
