"""The robustness grid: its file is validated with one-line errors, the intervals are the
Wilson ones, and ``swarm eval --robustness`` puts pilots side by side."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from leader_brain.cli import main
from leader_brain.learning.robustness import (
    default_grid_path,
    format_grid,
    load_grid,
    verdict,
    wilson_interval,
)
from swarm_sitl.model.config import TASKS, ConfigError

GOOD = '''task = "keep"
episodes = 20
seed = 777001
[axes]
"noise.wind_x_mps" = [-2.0, 2.0]
"comm.d_com_m" = [28.0, 32.0]
[corners]
fields = ["noise.wind_x_mps", "comm.d_com_m"]
[[combination]]
name = "both"
set = ["noise.wind_x_mps=1.0", "comm.loss_prob=0.05"]
'''


def test_wilson_interval_against_published_values() -> None:
    # Newcombe (1998), Statistics in Medicine 17:857, Table I: 81/263 -> 0.2553 to 0.3662.
    lo, hi = wilson_interval(81, 263)
    assert (round(lo, 4), round(hi, 4)) == (0.2553, 0.3662)
    assert wilson_interval(0, 100)[0] == 0.0 and wilson_interval(100, 100)[1] == 1.0
    assert wilson_interval(100, 100)[0] == pytest.approx(0.963, abs=5e-4)


def test_grid_points_nominal_axes_corners_and_combinations(tmp_path) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD)
    grid = load_grid(path)
    labels = [p.label for p in grid.points]
    assert labels[0] == "nominal" and len(labels) == 1 + 4 + 4 + 1
    assert "corner wind_x_mps=-2.0 d_com_m=32.0" in labels
    assert grid.points[-1].overrides == ("noise.wind_x_mps=1.0", "comm.loss_prob=0.05")
    path.write_text(GOOD.replace('fields = ["noise.wind_x_mps", "comm.d_com_m"]', "fields = []"))
    assert [p.label for p in load_grid(path).points] == [labels[0], *labels[1:5], labels[-1]]


@pytest.mark.parametrize(("change", "named"), [
    (("[axes]", "[axes]\n\"noise.bogus\" = [1.0]"), "noise.bogus"),
    (("\"comm.d_com_m\" = [28.0, 32.0]", "\"comm.d_com_m\" = []"), "axes.comm.d_com_m"),
    (("\"comm.d_com_m\" = [28.0, 32.0]", "\"comm.d_com_m\" = [2.0]"), "comm.d_com_m"),
    (("episodes = 20", "episodes = 0"), "episodes"),
    (("seed = 777001", "seed = 777001\nmystery = 1"), "mystery"),
    (("[axes]", "[axes]\n\"comm.latency_s\" = [1.5]"), "comm.latency_s"),
    (("fields = [\"noise.wind_x_mps\", \"comm.d_com_m\"]", "fields = [\"noise.sigma_xy_mps\"]"),
     "corners.fields"),
])
def test_a_bad_grid_is_refused_naming_what(tmp_path, change, named) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD.replace(*change))
    with pytest.raises(ConfigError) as err:
        load_grid(path)
    assert named in str(err.value) and "\n" not in str(err.value)


def test_shipped_grids_load() -> None:
    for task in TASKS:
        if default_grid_path(task).exists():
            assert load_grid(default_grid_path(task)).task == task
    assert default_grid_path("keep").exists()


def test_eval_robustness_json_pilots_side_by_side(tmp_path, capsys) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD)
    assert main(["eval", "--robustness", str(path), "--pilot", "slot", "--pilot", "none",
                 "--episodes", "10", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["pilots"] == ["slot", "none"] and len(out["points"]) == 10
    nominal = out["points"][0]
    assert nominal["slot"]["success_rate"] > nominal["none"]["success_rate"]
    lo, hi = nominal["slot"]["success_ci95"]
    assert lo <= nominal["slot"]["success_rate"] <= hi
    # no control breaks up: significantly below slot wherever slot flies
    assert nominal["point"] in out["against_slot"]["none"]["below"]
    assert out["against_slot"]["none"]["above"] == []


def _cell(successes: int, n: int = 300) -> dict:
    return {"success_rate": successes / n, "success_ci95": list(wilson_interval(successes, n))}


@pytest.mark.parametrize(("pilot", "slot", "expected"), [
    (299, 300, "below"),   # one failure where slot has none: [98.1, 99.9] ends under 100
    (290, 272, "above"),   # 96.7 [94.0, 98.2] starts over 90.7
    (290, 297, "below"),   # 96.7 [94.0, 98.2] ends under 99.0
    (296, 297, "level"),   # 98.7 [96.6, 99.5] holds 99.0
])
def test_a_pilot_is_judged_against_slot_by_its_interval(pilot, slot, expected) -> None:
    assert verdict(_cell(pilot), _cell(slot)) == expected
    rows = [{"point": "p", "slot": {**_cell(slot), **RATES0}, "x": {**_cell(pilot), **RATES0}}]
    text = format_grid(rows, ["x", "slot"], 300)
    assert f"above at {int(expected == 'above')}" in text
    assert f"below at {int(expected == 'below')} of 1 points" in text


RATES0 = {"collision_rate": 0.0, "comm_failure_rate": 0.0, "obstacle_hit_rate": 0.0,
          "timeout_rate": 0.0, "formation_error_mean_m": 1.0}


def test_eval_robustness_bad_grid_is_one_line_exit_2(tmp_path) -> None:
    path = tmp_path / "g.toml"
    path.write_text(GOOD.replace("[axes]", "[axes]\n\"noise.bogus\" = [1.0]"))
    proc = subprocess.run([sys.executable, "-m", "leader_brain.cli", "eval", "--robustness",
                           str(path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1
