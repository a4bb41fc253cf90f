"""The decentralized rows' learner (ppo-exp-dec, ippo), its policy file and numpy runtime."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import torch

from follower_firmware.dec_actor import is_dec_policy, load_dec_policy
from leader_brain.learning.config import PPOConfig
from leader_brain.learning.dec_policy_file import save_dec_policy, torch_act
from leader_brain.learning.ma_eval import evaluate_dec
from leader_brain.learning.mappo import DecActor, MultiAgentPPO, ValueNorm
from leader_brain.learning.multiagent import MultiAgentBatch
from leader_brain.learning.ppo import adapt_eps
from leader_brain.learning.run_folder import TrainSpec, prepare_run_folder
from leader_brain.learning.training import train
from leader_brain.runtime.policy_meta import PolicyFileError
from swarm_sitl.model.config import load_scenario


def _cfg(algo: str, **kw: object) -> PPOConfig:
    return PPOConfig(algo=algo, num_envs=8, n_steps=16, epochs=2, minibatch_size=64,
                     **kw)  # type: ignore[arg-type]


@pytest.mark.parametrize("shared", [True, False])
def test_numpy_runtime_flies_the_torch_actor(tmp_path: Path, shared: bool) -> None:
    torch.manual_seed(0)
    actor = DecActor(shared, (32, 32), -1.0)
    with torch.no_grad():  # non-trivial weights and normalizer, so a wrong layer shows
        for p in actor.parameters():
            p.normal_(0.0, 0.5)
        actor.norm.mean.normal_()
        actor.norm.var.uniform_(0.5, 2.0)
    save_dec_policy(tmp_path / "p", actor, (1.5, 0.5), {"algo": "ppo-exp-dec", "task": "keep"})
    assert is_dec_policy(tmp_path / "p")
    pol = load_dec_policy(tmp_path / "p")
    batch = MultiAgentBatch(load_scenario("keep"), 16)
    obs, _ = batch.reset(seed=2)
    want = actor.act_deterministic(torch.from_numpy(obs)).numpy()
    np.testing.assert_allclose(pol.act(obs), want, atol=2e-5)
    # one vehicle's actor alone gives that vehicle's column
    np.testing.assert_allclose(pol.act_agent(4, obs[:, 4]), want[:, 4], atol=2e-5)


def test_a_centralized_policy_is_not_loaded_as_dec(tmp_path: Path) -> None:
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "policy.json").write_text('{"format_version": 1, "arch": "mlp"}')
    assert not is_dec_policy(tmp_path / "p")
    with pytest.raises(PolicyFileError, match="not a decentralized policy"):
        load_dec_policy(tmp_path / "p")


def test_central_critic_sees_the_state_local_critics_the_observations() -> None:
    """ppo-exp-dec's V is one number per env from the global state; ippo's differs by agent
    and moves with that agent's own observation."""
    sc = load_scenario("keep")
    for algo in ("ppo-exp-dec", "ippo"):
        agent = MultiAgentPPO(_cfg(algo), MultiAgentBatch(sc, 8), seed=1)
        obs, state = torch.from_numpy(agent.obs), torch.from_numpy(agent.state)
        v, _ = agent._values(obs, state)
        bent = obs.clone()
        bent[:, 3, 0] += 1.0
        v_bent, _ = agent._values(bent, state)
        if algo == "ppo-exp-dec":
            assert torch.all(v == v[:, :1])
            assert torch.equal(v, v_bent)
        else:
            assert not torch.allclose(v[:, 0], v[:, 3])
            assert not torch.allclose(v[:, 3], v_bent[:, 3])
            assert torch.equal(v[:, 0], v_bent[:, 0])


def test_value_norm_standardizes_targets() -> None:
    vn = ValueNorm(beta=0.9)
    x = torch.randn(4000) * 30.0 + 100.0
    for _ in range(200):
        vn.update(x)
    z = vn.normalize(x)
    assert abs(float(z.mean())) < 0.05 and abs(float(z.std()) - 1.0) < 0.05
    torch.testing.assert_close(vn.denormalize(z), x, atol=1e-3, rtol=1e-4)


def test_epsilon_follows_ppo_exp_rule_over_all_agents() -> None:
    agent = MultiAgentPPO(_cfg("ppo-exp-dec"), MultiAgentBatch(load_scenario("keep"), 8), 3)
    agent.collect()
    agent.update()
    s1 = float(agent.s_prev)  # type: ignore[arg-type]
    agent.collect()
    s2 = float(agent.adv_exp.mean())
    eps_before = agent.eps
    agent.update()
    assert agent.eps == adapt_eps(eps_before, s1, s2, 0.05, 0.3)


def _spec(out: Path, algo: str, steps: int) -> TrainSpec:
    return TrainSpec(algo=algo, task="keep", steps=steps, seed=5, out=out,
                     scenario=load_scenario("keep"), ppo=_cfg(algo), checkpoint_every=2,
                     val_every=2, val_episodes=8, progress=False)


class _Killed(Exception):
    pass


def test_dec_run_resumes_exactly_and_saves_a_dec_policy(tmp_path: Path) -> None:
    steps = 4 * 128
    full = _spec(tmp_path / "full", "ppo-exp-dec", steps)
    prepare_run_folder(full, force=False)
    assert train(full, resume=False) == 0
    cut = _spec(tmp_path / "cut", "ppo-exp-dec", steps)
    prepare_run_folder(cut, force=False)

    def die(agent: object, row: object) -> None:
        if agent.updates == 3:  # after the checkpoint at update 2
            raise _Killed

    with pytest.raises(_Killed):
        train(cut, resume=False, on_update=die)
    assert train(cut, resume=True) == 0
    a, b = load_dec_policy(full.out / "policy_last"), load_dec_policy(cut.out / "policy_last")
    for la, lb in zip(a.layers[0], b.layers[0], strict=True):
        np.testing.assert_array_equal(la[0], lb[0])
    rows = [list(csv.DictReader(open(r.out / "metrics.csv"))) for r in (full, cut)]
    assert [r["eps"] for r in rows[0]] == [r["eps"] for r in rows[1]]
    assert load_dec_policy(full.out).meta["algo"] == "ppo-exp-dec"
    stats = evaluate_dec(a.act, load_scenario("keep"), 8, 20000)
    assert stats["episodes"] == 8 and len(stats["outcome"]) == 8


def test_dec_evaluation_pairs_with_the_centralized_episodes() -> None:
    """evaluate_dec draws the same episodes swarm eval draws for a seed: with every UAV
    flying zero, its outcomes are the centralized 'none' controller's."""
    from leader_brain.learning.evaluate import evaluate

    sc = load_scenario("keep")
    dec = evaluate_dec(lambda obs: np.zeros(obs.shape[:2] + (2,)), sc, 32, 20000)
    cen = evaluate(lambda view, core: np.zeros((core.num_envs, 6, 2)), sc, 32, 20000)
    assert dec["outcome"] == cen.outcome.tolist()
    np.testing.assert_allclose(dec["returns"], cen.returns)


def test_torch_act_is_deterministic() -> None:
    actor = DecActor(True, (16,), -1.0)
    obs = np.random.default_rng(0).normal(size=(3, 6, 62)).astype(np.float32)
    np.testing.assert_array_equal(torch_act(actor)(obs), torch_act(actor)(obs))


def _dec_run(tmp_path: Path) -> Path:
    actor = DecActor(True, (16, 16), -1.0)
    return save_dec_policy(tmp_path / "run" / "policy", actor, (1.5, 0.5),
                           {"algo": "ppo-exp-dec", "task": "keep", "comm_variant": "protocol"})


def test_export_eval_and_sitl_of_a_dec_policy(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """swarm export copies a dec policy and checks it against torch; swarm eval flies it
    on each UAV's own observation; swarm sitl flies it with each follower's actor in its
    vehicle, and refuses in one line what it cannot fly it with."""
    import json

    from leader_brain.cli import main

    _dec_run(tmp_path)
    dest = tmp_path / "exported"
    assert main(["export", str(tmp_path / "run"), "--to", str(dest), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "dec" and out["parity_torch"] < 1e-5
    assert load_dec_policy(dest).meta["kind"] == "dec"
    assert main(["export", str(tmp_path / "run"), "--to", str(tmp_path / "p.onnx")]) == 2
    assert "npz folder only" in capsys.readouterr().err
    assert main(["eval", "--policy", str(dest), "--episodes", "4", "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["episodes"] == 4 and "unreached_share" in stats
    assert main(["sitl", "--policy", str(dest), "--seed", "0", "--duration", "2",
                 "--log-dir", str(tmp_path / "flight"), "--gcs", "udpout:127.0.0.1:9"]) == 0
    capsys.readouterr()
    summary = json.loads((tmp_path / "flight" / "summary.json").read_text())
    assert summary["leader"]["decisions"] > 0
    assert all(summary["vehicles"][k]["dec_decisions"] == summary["leader"]["decisions"]
               for k in ("1", "2", "3", "4", "5"))
    for bad, why in ((["--autopilot", "arduplane"], "--autopilot native only"),
                     (["--set", "comm.loss_prob=0.1"], "ideal radio only")):
        assert main(["sitl", "--policy", str(dest), "--seed", "0", *bad]) == 2
        err = capsys.readouterr().err
        assert why in err and len(err.strip().splitlines()) == 1, err
