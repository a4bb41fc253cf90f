"""``swarm train``: smoke runs for every algo, bad input, resume equivalence, signals."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from leader_brain.cli import main
from leader_brain.errors import UserError
from leader_brain.learning.ppo import PPOConfig
from leader_brain.learning.run_folder import TrainSpec, prepare_run_folder
from leader_brain.learning.training import train
from leader_brain.runtime.policy import load_policy
from swarm_sitl.model.config import load_scenario

TINY_PPO = ["--num-envs", "8", "--n-steps", "32", "--minibatch-size", "128", "--epochs", "2",
            "--val-episodes", "16"]
TINY_SB3 = ["--sb3-num-envs", "4", "--sb3-learning-starts", "64", "--sb3-log-every", "64",
            "--sb3-buffer-size", "2000", "--sb3-batch-size", "32", "--sb3-gradient-steps", "1"]


@pytest.mark.parametrize("algo", ["ppo-exp", "ppo-clip", "ppo-kl", "td3", "ddpg"])
def test_train_smoke_every_algo(tmp_path: Path, algo: str) -> None:
    out = tmp_path / algo
    extra = TINY_SB3 + ["--steps", "256"] if algo in ("td3", "ddpg") else TINY_PPO + [
        "--steps", "512"]
    assert main(["train", "--algo", algo, "--task", "keep", "--seed", "1", "--out", str(out),
                 "--no-progress", *extra]) == 0
    with open(out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) >= 2 and int(rows[-1]["env_steps"]) >= 256
    assert (out / "config.toml").exists() and any((out / "tb").iterdir())
    policy = load_policy(out)
    assert policy.meta["algo"] == algo and policy.meta["seed"] == 1
    if algo.startswith("ppo"):  # the kept policy is the validated best; the last is beside it
        assert 0.0 <= policy.meta["val_success"] <= 1.0
        assert load_policy(out / "policy_last").meta["env_steps"] >= 512
    a = policy.act(np.zeros((3, policy.obs_dim), np.float32))
    assert a.shape == (3, 12) and np.all(np.abs(a) <= 1)
    assert main(["eval", "--policy", str(out), "--episodes", "4", "--json"]) == 0



def test_train_sb3_without_an_sb3_table_flies_the_defaults(tmp_path: Path) -> None:
    # TrainSpec.sb3 defaults to None and train_sb3 then takes SB3Config(); its logger
    # callback once read spec.sb3.log_every and died on the first step.
    spec = TrainSpec(algo="td3", task="keep", steps=16, seed=1, out=tmp_path / "td3",
                     scenario=load_scenario("keep"), progress=False)
    prepare_run_folder(spec, force=False)
    assert train(spec, resume=False) == 0
    with open(spec.out / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 1 and int(rows[0]["env_steps"]) >= 16


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--algo", "sac", "--steps", "10"], "--algo must be one of"),
        (["--task", "loop", "--steps", "10"], "--task must be one of"),
        (["--steps", "0"], "--steps must be a positive"),
        (["--steps", "10", "--set", "noise.sigma_xy_mps=-1"], "noise.sigma_xy_mps"),
        (["--steps", "10", "--minibatch-size", "100000"], "minibatch_size"),
    ],
)
def test_bad_input_is_one_line_error(tmp_path: Path, capsys: pytest.CaptureFixture,
                                     argv: list[str], message: str) -> None:
    assert main(["train", "--out", str(tmp_path / "r"), "--no-progress", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_existing_out_needs_resume_and_corrupt_checkpoint_is_caught(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "r"
    args = ["train", "--out", str(out), "--steps", "256", "--no-progress", *TINY_PPO]
    assert main(args) == 0
    assert main(args) == 2
    assert "already exists" in capsys.readouterr().err
    (out / "checkpoints" / "latest.pt").write_bytes(b"\x00not a checkpoint")
    assert main(["train", "--resume", "--out", str(out), "--steps", "512", "--no-progress"]) == 2
    assert "corrupt checkpoint" in capsys.readouterr().err
    assert main(["train", "--resume", "--out", str(tmp_path / "nope"), "--no-progress"]) == 2


class _Killed(Exception):
    pass


def _spec(out: Path, steps: int, **ppo: Any) -> TrainSpec:
    cfg = PPOConfig(algo="ppo-exp", num_envs=8, n_steps=32, epochs=2, minibatch_size=128,
                    **ppo)
    return TrainSpec(algo="ppo-exp", task="keep", steps=steps, seed=5, out=out,
                     scenario=load_scenario("keep"), ppo=cfg, checkpoint_every=2,
                     progress=False)


@pytest.mark.parametrize(
    ("ppo", "kill_after", "air"),
    [({}, 5, [1.0] * 6),  # after the checkpoint at update 4: update 5 is lost
     # the disturbance curriculum: killed in calm air (0.5 at the checkpoint of update 2)
     ({"curriculum_start": 0.0, "curriculum_steps": 1024}, 3, [0.0, 0.25, 0.5, 0.75, 1.0, 1.0])],
    ids=["defaults", "curriculum"])
def test_killed_and_resumed_run_matches_uninterrupted(
        tmp_path: Path, ppo: dict[str, Any], kill_after: int, air: list[float]) -> None:
    steps = 6 * 256
    full = _spec(tmp_path / "full", steps, **ppo)
    prepare_run_folder(full, force=False)
    assert train(full, resume=False) == 0

    cut = _spec(tmp_path / "cut", steps, **ppo)
    prepare_run_folder(cut, force=False)

    def die(agent, row) -> None:
        if agent.updates == kill_after:
            raise _Killed

    with pytest.raises(_Killed):
        train(cut, resume=False, on_update=die)
    assert not (cut.out / "policy").exists()
    assert train(cut, resume=True) == 0

    a, b = load_policy(full.out), load_policy(cut.out)
    for key in a._arrays:
        np.testing.assert_array_equal(a._arrays[key], b._arrays[key], err_msg=key)
    rows = [list(csv.DictReader(open(r.out / "metrics.csv"))) for r in (full, cut)]
    assert [r["update"] for r in rows[1]] == [str(i) for i in range(1, 7)]
    assert [float(r["disturbance"]) for r in rows[1]] == pytest.approx(air)
    for ra, rb in zip(*rows, strict=True):
        for k in ("return_mean", "eps", "policy_loss", "approx_kl", "disturbance"):
            assert ra[k] == rb[k], k


def test_resume_keeps_the_thread_count_the_run_started_with(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import torch

    run = _spec(tmp_path / "r", 3 * 256)
    prepare_run_folder(run, force=False)
    seen: list[int] = []

    def die(agent, row) -> None:
        seen.append(torch.get_num_threads())
        if agent.updates == 3:  # after the checkpoint at update 2: update 3 is lost
            raise _Killed

    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    with pytest.raises(_Killed):
        train(run, resume=False, on_update=die)
    # Resumed where the user asks for two threads: the run's sums keep their one-thread order.
    monkeypatch.setenv("OMP_NUM_THREADS", "2")
    assert train(run, resume=True, on_update=lambda agent, row: seen.append(
        torch.get_num_threads())) == 0
    assert seen == [1, 1, 1, 1]


def test_sigint_checkpoints_and_exits_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "r"
    cmd = [sys.executable, "-m", "leader_brain.cli", "train", "--out", str(out), "--steps",
           "100000000", "--no-progress", "--checkpoint-every", "1000", *TINY_PPO]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    metrics = out / "metrics.csv"
    while time.monotonic() < deadline:
        if metrics.exists() and len(metrics.read_text().splitlines()) >= 3:
            break
        time.sleep(0.2)
    os.kill(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "--resume" in stdout
    assert (out / "checkpoints" / "latest.pt").exists()
    assert main(["train", "--resume", "--out", str(out), "--steps", "256", "--no-progress"]) == 0
    assert load_policy(out).meta["algo"] == "ppo-exp"


def test_user_error_is_the_cli_error_type() -> None:
    with pytest.raises(UserError):
        _spec(Path("x"), 0)


def test_plot_curves_from_runs(tmp_path: Path) -> None:
    runs = []
    for seed in (1, 2):
        out = tmp_path / f"s{seed}"
        assert main(["train", "--out", str(out), "--seed", str(seed), "--steps", "768",
                     "--no-progress", *TINY_PPO]) == 0
        runs.append(str(out))
    png = tmp_path / "curves.png"
    assert main(["plot", "curves", *runs, "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000
    assert main(["plot", "curves", str(tmp_path / "missing"), "--out", str(png)]) == 2
