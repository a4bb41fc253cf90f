"""Decentralized residual policies (``--algo ppo-exp-dec/ippo --residual slot``): each UAV
corrects a slot command it computes itself from its own table (the followers' on board,
``tests/test_slot_tracking.py``; the leader's with its slot controller)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from random_views import random_views

from follower_firmware.dec_actor import load_dec_policy
from follower_firmware.policy_file import PolicyFileError
from follower_firmware.residual import combine_residual, residual_scales
from leader_brain.bridge import mission_from_scenario
from leader_brain.commands.eval import controller_act_fn
from leader_brain.learning.config import PPOConfig
from leader_brain.learning.evaluate import evaluate
from leader_brain.learning.ma_eval import evaluate_dec
from leader_brain.learning.mappo import MultiAgentPPO
from leader_brain.learning.multiagent import MultiAgentBatch
from leader_brain.learning.run_folder import TrainSpec, prepare_run_folder
from leader_brain.learning.training import train
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.dec_baseline import DecSlotBaseline, table_view
from swarm_sitl.model.config import load_scenario

DEC_RESIDUAL = Path(__file__).parent / "data" / "dec-residual-policy"
"""``swarm train --algo ppo-exp-dec --residual slot --steps 8192 --seed 1`` (its
policy.json records the command)"""


@pytest.mark.parametrize(("task", "frame"), [("keep", "world"), ("keep", "leader"),
                                             ("obstacle", "world")])
def test_on_true_tables_each_uavs_command_is_the_slot_controllers_row(task: str,
                                                                      frame: str) -> None:
    """Every table equal to the true states: the six per-UAV commands are the task's slot
    controller's six rows on the true-state view, to the bit."""
    m = mission_from_scenario(load_scenario(task, [f"formation.slot_frame={frame}"]))
    for seed in range(3):
        v = random_views(seed)
        states = np.concatenate([v.own[:, None], v.followers], axis=1)
        known = np.repeat(states[:, None], 6, axis=1)
        view = table_view(states, np.zeros((256, 6)), v.ref_heading_rad, v.target, v.obstacle,
                          v.own_drift_mps, m)
        want = make_controller("slot", m)(view)
        np.testing.assert_array_equal(DecSlotBaseline(m)(view, known, v.ref_heading_rad), want)


@pytest.mark.parametrize("leader", [True, False])
def test_a_residual_batch_flies_each_action_on_its_slot_command(leader: bool) -> None:
    """The flown action is clip(base + scale * action * max, +-max), base from the tables the
    observations were built from; with residual_leader false the leader flies its base."""
    sc = load_scenario("keep")
    res = MultiAgentBatch(sc, 4, residual="slot", residual_scale=0.4, residual_leader=leader)
    plain = MultiAgentBatch(sc, 4)
    res.reset(seed=9)
    plain.reset(seed=9)
    rng = np.random.default_rng(1)
    amax = res.core.params.action_max
    for _ in range(60):
        a = rng.normal(0.0, 1.0, (4, 6, 2))
        want = combine_residual(res.baseline_actions(), np.clip(a, -1, 1) * amax,
                                residual_scales(0.4, leader), amax)
        r1, r2 = res.step(a), plain.step_physical(want)
        np.testing.assert_array_equal(res.core.state, plain.core.state)
        np.testing.assert_array_equal(r1.obs, r2.obs)


@pytest.mark.parametrize("task", ["keep", "obstacle"])
def test_a_zero_residual_flies_the_slot_controller(task: str) -> None:
    """On the ideal radio every UAV knows the leader's state now: a dec residual policy that
    adds nothing flies the centralized slot controller's episodes."""
    sc = load_scenario(task)
    dec = evaluate_dec(lambda obs: np.zeros(obs.shape[:2] + (2,)), sc, 32, 20000,
                       residual="slot")
    cen = evaluate(controller_act_fn("slot", sc)[0], sc, 32, 20000)
    assert dec["outcome"] == cen.outcome.tolist()
    np.testing.assert_allclose(dec["returns"], cen.returns, rtol=0, atol=1e-9)
    assert dec["success_rate"] > 0.9


def test_what_a_dec_residual_cannot_fly_is_refused_at_construction() -> None:
    with pytest.raises(ValueError, match=r"residual must be '' or one of \('slot',\)"):
        PPOConfig(algo="ippo", residual="greedy")
    assert PPOConfig(algo="ppo-exp-dec", residual="slot").residual == "slot"
    with pytest.raises(ValueError, match="column merge moves every slot"):
        MultiAgentBatch(load_scenario("change"), 2, residual="slot")
    with pytest.raises(ValueError, match="use residual '' or one of"):
        MultiAgentBatch(load_scenario("keep"), 2, residual="none")
    cfg = PPOConfig(algo="ppo-exp-dec", residual="slot", num_envs=2, n_steps=8,
                    minibatch_size=8)
    for batch in (MultiAgentBatch(load_scenario("keep"), 2),
                  MultiAgentBatch(load_scenario("keep"), 2, residual="slot",
                                  residual_scale=0.5)):
        with pytest.raises(ValueError, match="build the MultiAgentBatch with the config's"):
            MultiAgentPPO(cfg, batch, 0)


def test_the_policy_file_records_the_residual_and_the_runtime_puts_actions_on_it(
        tmp_path: Path) -> None:
    pol = load_dec_policy(DEC_RESIDUAL)
    assert pol.residual_settings() == {"residual": "slot", "residual_scale": 0.3,
                                       "residual_leader": True}
    base, a = np.array([[1.0, -0.2]]), np.array([[1.0, 0.5]], np.float32)
    np.testing.assert_allclose(pol.on_baseline(2, a, base), [[1.45, -0.125]])
    with pytest.raises(ValueError, match="a baseline command is needed"):
        pol.on_baseline(2, a)
    meta = {k: v for k, v in pol.meta.items() if not k.startswith("residual")}
    for bad, why in (({"residual": "greedy"}, "one of"), ({"residual_scale": 2.0}, r"\(0, 1\]"),
                     ({"residual_leader": "no"}, "true or false")):
        d = tmp_path / next(iter(bad))
        shutil.copytree(DEC_RESIDUAL, d)
        (d / "policy.json").write_text(json.dumps({**pol.meta, **bad}))
        with pytest.raises(PolicyFileError, match=why):
            load_dec_policy(d)
    d = tmp_path / "alone"
    shutil.copytree(DEC_RESIDUAL, d)
    (d / "policy.json").write_text(json.dumps(meta))
    alone_pol = load_dec_policy(d)
    assert alone_pol.residual == ""
    np.testing.assert_allclose(alone_pol.on_baseline(0, a), [[1.5, 0.25]])


def test_a_dec_residual_run_trains_validates_and_saves_on_its_slot_commands(
        tmp_path: Path) -> None:
    """Two updates: the learner's batch flies the residual, validation too (a policy that
    barely moved flies about as slot does), and policy.json records the settings."""
    cfg = PPOConfig(algo="ippo", residual="slot", residual_scale=0.2, residual_leader=False,
                    num_envs=8, n_steps=16, epochs=1, minibatch_size=64)
    spec = TrainSpec(algo="ippo", task="keep", steps=256, seed=3, out=tmp_path / "run",
                     scenario=load_scenario("keep"), ppo=cfg, checkpoint_every=2,
                     val_every=2, val_episodes=16, progress=False)
    prepare_run_folder(spec, force=False)
    assert train(spec, resume=False) == 0
    pol = load_dec_policy(spec.out)
    assert pol.residual_settings() == {"residual": "slot", "residual_scale": 0.2,
                                       "residual_leader": False}
    assert pol.meta["val_success"] > 0.9


def test_eval_export_and_the_table_fly_a_dec_residual_policy_on_its_slot_commands(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import importlib.util

    from leader_brain.cli import main

    sc = load_scenario("keep")
    pol = load_dec_policy(DEC_RESIDUAL)
    want = evaluate_dec(pol.act, sc, 16, 20000, **pol.residual_settings())
    assert main(["eval", "--policy", str(DEC_RESIDUAL), "--episodes", "16", "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["success_rate"] == want["success_rate"] > 0.9
    assert stats["return_mean"] == want["return_mean"]
    assert main(["export", str(DEC_RESIDUAL), "--to", str(tmp_path / "x"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["residual"], out["residual_scale"], out["residual_leader"]) == ("slot", 0.3,
                                                                                True)
    assert load_dec_policy(tmp_path / "x").residual == "slot"

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("paper_table",
                                                  root / "tools" / "paper_table.py")
    assert spec is not None and spec.loader is not None
    tool = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tool)
    row = tool.eval_pilot(pol, sc, 16, 20000)
    assert row["outcome"] == want["outcome"]
    t = tool.timing(pol, sc, 1, 20000)
    assert t["steps_timed"] > 50  # flown on the slot commands: not a crash within 50 steps
    assert t["all_decisions_ms"] > t["latency_ms"] > 0
    assert t["all_decisions_ms"] > t["inference_ms"] > 0
