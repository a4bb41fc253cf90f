"""Training over scenario variants: each share of the envs flies its own variant, the
batch reads as one env, and ``swarm train --variant`` records and checks them."""

from __future__ import annotations

import tomllib
from pathlib import Path

import numpy as np
import pytest

from leader_brain.cli import main
from leader_brain.learning.envs.mixture import MixtureVectorEnv, split_sizes
from leader_brain.learning.run_folder import load_spec
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.outcome import Outcome

TINY = ["--num-envs", "8", "--n-steps", "32", "--minibatch-size", "128", "--epochs", "2",
        "--val-episodes", "16", "--no-progress"]


def test_split_sizes_are_even_and_refuse_more_shares_than_envs() -> None:
    assert split_sizes(10, 3) == [4, 3, 3]
    with pytest.raises(ValueError, match="variants"):
        split_sizes(2, 3)


def test_each_share_flies_its_variant_and_infos_line_up() -> None:
    # Zero actions on a range of 12 m: the formation's 20 m links break at once there,
    # while the nominal share flies on, so ends and outcomes must land in the right rows.
    env = MixtureVectorEnv(6, load_scenario("keep"), [(), ("comm.d_com_m=12.0",)],
                           residual="slot")
    assert [p.scenario.comm.d_com_m for p in env.parts] == [30.0, 12.0]
    obs, _ = env.reset(seed=4)
    assert obs.shape == (6, env.single_observation_space.shape[0])
    obs, reward, term, trunc, info = env.step(np.zeros((6, 12)))
    assert obs.shape[0] == reward.shape[0] == term.shape[0] == 6
    assert not term[:3].any() and term[3:].all()
    assert (info["outcome"][3:] == Outcome.COMM_FAILURE).all()
    assert info["_final_obs"].tolist() == [False] * 3 + [True] * 3
    assert info["final_obs"].shape == obs.shape and not info["final_obs"][:3].any()


def test_train_records_variants_and_resume_reads_them(tmp_path: Path) -> None:
    out = tmp_path / "r"
    assert main(["train", "--out", str(out), "--steps", "256", *TINY,
                 "--variant", "comm.loss_prob=0.1; comm.d_com_m=28", "--variant", ""]) == 0
    recorded = tomllib.loads((out / "config.toml").read_text())["train"]["variants"]
    assert recorded == [["comm.loss_prob=0.1", "comm.d_com_m=28"], []]
    spec = load_spec(out, None, progress=False)
    assert spec.variants == (("comm.loss_prob=0.1", "comm.d_com_m=28"), ())
    assert main(["train", "--resume", "--out", str(out), "--steps", "512",
                 "--no-progress"]) == 0


def test_bad_variant_is_a_one_line_error_before_training(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "r"
    assert main(["train", "--out", str(out), "--steps", "256", *TINY,
                 "--variant", "comm.loss_prob=1.5"]) == 2
    err = capsys.readouterr().err.strip()
    assert "comm.loss_prob" in err and len(err.splitlines()) == 1
    assert not (out / "metrics.csv").exists()
