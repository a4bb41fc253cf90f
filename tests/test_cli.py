"""The ``swarm`` CLI as a user runs it: JSON keys, tables, plots and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from leader_brain.cli import main

EVAL_KEYS = {"episodes", "success_rate", "collision_rate", "comm_failure_rate",
             "obstacle_hit_rate", "timeout_rate", "return_mean", "return_std",
             "formation_error_mean_m", "transmissions_per_step", "episode_time_s_mean"}


def test_eval_json_has_the_documented_keys(capsys) -> None:
    assert main(["eval", "--controller", "slot", "--episodes", "5", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert EVAL_KEYS <= set(out)
    assert out["episodes"] == 5


def test_eval_table_and_plot(tmp_path, capsys) -> None:
    png = tmp_path / "tracks.png"
    assert main(["eval", "--controller", "greedy", "--episodes", "3", "--task", "obstacle",
                 "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "success" in text and "comm failure" in text
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize("argv", [
    ["eval", "--controller", "slot", "--set", "model.v_min_mps=40"],
    ["eval", "--controller", "slot", "--set", "nosuch.key=1"],
    ["eval", "--controller", "slot", "--episodes", "0"],
])
def test_bad_input_is_one_line_and_exit_2(argv) -> None:
    proc = subprocess.run([sys.executable, "-m", "leader_brain.cli", *argv],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


def test_bench_env_json_prints_both_figures_and_ratio(capsys) -> None:
    assert main(["bench", "env", "--num-envs", "16", "--steps", "5", "--peer-steps", "2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["native_env_steps_per_s"] > 0 and out["sync_env_steps_per_s"] > 0
    assert out["ratio"] == pytest.approx(out["native_env_steps_per_s"]
                                         / out["sync_env_steps_per_s"])
