"""The ``swarm`` CLI as a user runs it: JSON keys, tables, plots and one-line errors."""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest

from leader_brain.cli import main
from swarm_sitl.model.config import load_scenario

EVAL_KEYS = {"episodes", "success_rate", "collision_rate", "comm_failure_rate",
             "obstacle_hit_rate", "timeout_rate", "return_mean", "return_std",
             "formation_error_mean_m", "transmissions_per_step", "episode_time_s_mean"}


def test_eval_json_has_the_documented_keys(capsys) -> None:
    assert main(["eval", "--controller", "slot", "--episodes", "5", "--seed", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert EVAL_KEYS <= set(out)
    assert out["episodes"] == 5
    # every episode ends one way: the outcome rates are counts of 5 and add up to one
    rates = [out[k] for k in ("success_rate", "collision_rate", "comm_failure_rate",
                              "obstacle_hit_rate", "timeout_rate")]
    assert all(r * 5 == round(r * 5) for r in rates) and sum(rates) == pytest.approx(1.0)
    assert out["formation_error_mean_m"] >= 0.0 and out["return_std"] >= 0.0
    keep = load_scenario("keep")
    assert 0.0 < out["episode_time_s_mean"] <= keep.max_steps * keep.model.dt_s


def test_eval_table_and_plot(tmp_path, capsys) -> None:
    png = tmp_path / "tracks.png"
    assert main(["eval", "--controller", "greedy", "--episodes", "3", "--task", "obstacle",
                 "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "success" in text and "comm failure" in text
    assert png.stat().st_size > 10_000


def test_eval_plots_states_against_time(tmp_path) -> None:
    png = tmp_path / "states.png"
    assert main(["eval", "--controller", "slot", "--task", "change", "--episodes", "2",
                 "--plot-states", str(png)]) == 0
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


def test_bench_env_json_prints_both_figures(capsys) -> None:
    assert main(["bench", "env", "--num-envs", "16", "--steps", "5", "--peer-steps", "2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["num_envs"] == 16 and out["task"] == "keep"
    native, sync = out["native_env_steps_per_s"], out["sync_env_steps_per_s"]
    assert 0 < native < float("inf") and 0 < sync < float("inf")
    # the derived figures are those of the two measured rates
    assert out["ratio"] == pytest.approx(native / sync)
    assert out["native_uav_steps_per_s"] == pytest.approx(6 * native)


def test_bench_env_figures_from_known_timings(monkeypatch, capsys) -> None:
    import leader_brain.bench.env as bench_env

    # native: 16 envs x 5 steps in 0.5 s = 160/s, the dynamics alone in 0.25 s = 320/s;
    # SyncVectorEnv: 16 x 2 in 2.0 s = 16/s
    timings = iter([[0.5, 0.25], [2.0]])
    monkeypatch.setattr(bench_env, "_interleaved", lambda steppers, steps: next(timings))
    assert main(["bench", "env", "--num-envs", "16", "--steps", "5", "--peer-steps", "2",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["native_env_steps_per_s"] == pytest.approx(160.0)
    assert out["sync_env_steps_per_s"] == pytest.approx(16.0)
    assert out["ratio"] == pytest.approx(10.0)
    assert out["native_uav_steps_per_s"] == pytest.approx(960.0)
    assert out["dynamics_uav_steps_per_s"] == pytest.approx(1920.0)
    assert out["ceiling_ratio"] == pytest.approx(0.5)


def test_a_command_whose_extra_is_missing_says_which_to_install(tmp_path) -> None:
    # torch absent, as in the core install: None in sys.modules makes its import fail.
    code = ("import sys\nsys.modules['torch'] = None\nfrom leader_brain.cli import main\n"
            f"sys.exit(main(['train', '--steps', '64', '--out', {str(tmp_path / 'r')!r}]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "swarm train: error: this command needs the [train] extra (torch is not installed): "
        "pip install 'swarm-sitl[train]'"]


def _run_cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "leader_brain.cli", *argv],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(("extra", "named"), [
    (["--task", "change"], ["'keep'", "'change'"]),
    (["--set", "comm.variant=flooding"], ["'protocol'", "'flooding'"]),
])
def test_a_policy_of_another_task_or_variant_is_refused_naming_both(extra, named) -> None:
    from leader_brain.runtime.policy import shipped_policy_dir

    keep_policy = str(shipped_policy_dir("keep"))
    for command in (["eval", "--episodes", "2"], ["sitl", "--gcs", "udpout:127.0.0.1:9"]):
        proc = _run_cli(*command, "--policy", keep_policy, *extra)
        assert proc.returncode == 2, proc.stderr
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "--force" in lines[0]
        assert all(n in lines[0] for n in named), lines[0]


def test_force_flies_a_policy_of_another_variant(capsys) -> None:
    assert main(["eval", "--policy", "default", "--episodes", "2", "--json", "--force",
                 "--set", "comm.variant=flooding"]) == 0
    assert json.loads(capsys.readouterr().out)["comm_variant"] == "flooding"


def test_default_policy_of_a_task_without_one_says_what_to_do(monkeypatch, tmp_path,
                                                              capsys) -> None:
    # Every task ships a policy now; an empty shipped folder stands for a task without one.
    monkeypatch.setattr("leader_brain.runtime.policy.SHIPPED_DIR", tmp_path)
    assert main(["eval", "--policy", "default", "--task", "change", "--episodes", "2"]) == 2
    assert "no policy is shipped for task 'change'" in capsys.readouterr().err


@pytest.mark.parametrize(("argv", "says"), [
    (["sitl", "--seed", "-1"], "--seed must be a non-negative integer"),
    (["demo", "--seed", "-1"], "--seed must be a non-negative integer"),
    (["eval", "--seed", "-1"], "--seed must be a non-negative integer"),
    (["sitl", "--log-dir", "README.md"], "exists and is not a directory"),
    (["sitl", "--summary", "no/such/dir/s.json"], "no such directory"),
    (["sitl", "--clock", "realtime", "--speedup", "1e9"], "--speedup must be in (0, 50]"),
])
def test_sitl_bad_input_fails_at_once_in_one_line(argv, says) -> None:
    proc = _run_cli(*argv)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and says in lines[0], lines


def test_a_damaged_policy_file_is_refused_before_any_process_starts(tmp_path) -> None:
    import shutil

    from leader_brain.runtime.policy import shipped_policy_dir

    bad = tmp_path / "pol"
    shutil.copytree(shipped_policy_dir("keep"), bad)
    (bad / "weights.npz").write_bytes(b"\x80not an archive" * 10)
    for command in (["sitl", "--log-dir", str(tmp_path / "run")], ["eval", "--episodes", "2"]):
        proc = _run_cli(*command, "--policy", str(bad))
        assert proc.returncode == 2 and "not a readable .npz archive" in proc.stderr
        assert len(proc.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_sitl_says_which_endpoint_port_is_taken(capsys) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        base = port - 10  # vehicle 2's endpoint is the taken one
        assert main(["sitl", "--gcs-tcp", str(base), "--gcs-udp", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"--gcs-tcp {base}: port {port} is taken" in err[0], err
