"""The leader process: torch-free deployable runtime, and its view of the swarm."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from leader_brain.bridge import mission_from_scenario
from leader_brain.learning.core import FormationCore
from leader_brain.learning.policy_file import save_policy_arrays
from leader_brain.runtime.brain import UNHEARD_AGE_S, LeaderBrain
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.leader_process import LeaderConfig, make_act
from leader_brain.runtime.observation import OBS_DIM, build_observation
from leader_brain.runtime.policy import load_policy
from swarm_sitl.model.config import load_scenario


def test_leader_process_imports_neither_torch_nor_swarm_sitl() -> None:
    code = ("import sys, leader_brain.runtime.leader_process as lp, leader_brain.runtime.policy, "
            "leader_brain.runtime.controllers; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'swarm_sitl'));"
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


def _brain() -> LeaderBrain:
    mission = mission_from_scenario(load_scenario("keep"))
    return LeaderBrain(mission, (200.0, 400.0, 40.0), (0.0, 0.0, 0.0), np.pi / 2,
                       make_controller("slot", mission))


def test_leader_commands_only_heard_uavs_and_keeps_flying_a_lost_one() -> None:
    brain = _brain()
    state = np.array([200.0, -400.0, np.pi / 2, 0.0, 15.0, 0.0])
    assert brain.decide() == []  # no own state yet: nothing to decide on
    brain.on_state(1, state, 10.0)
    brain.on_state(2, state + [-17.0, 10.0, 0, 0, 0, 0], 10.0)
    sent = {sysid for sysid, _ in brain.decide()}
    assert sent == {1, 2}
    view = brain.view()
    assert view.age_s[0, 0] == 0.0 and np.all(view.age_s[0, 1:] == UNHEARD_AGE_S)
    brain.on_state(1, state, 12.0)  # follower 2 not heard for 2 s: still commanded
    assert {sysid for sysid, _ in brain.decide()} == {1, 2}
    assert brain.view().age_s[0, 0] == 2.0


def test_older_or_broken_states_are_ignored() -> None:
    brain = _brain()
    state = np.array([200.0, -400.0, np.pi / 2, 0.0, 15.0, 0.0])
    brain.on_state(1, state, 5.0)
    brain.on_state(1, state + 1.0, 4.0)
    brain.on_state(1, state * np.nan, 6.0)
    brain.on_state(9, state, 6.0)
    assert np.array_equal(brain.states[0], state) and brain.stamp_s[0] == 5.0


def test_policy_pilot_gives_physical_actions_within_limits(tmp_path) -> None:
    rng = np.random.default_rng(0)
    obs_dim, hidden = OBS_DIM, 8
    arrays = {"body.0.w": rng.normal(size=(hidden, obs_dim)), "body.0.b": np.zeros(hidden),
              "body.1.w": rng.normal(size=(12, hidden)) * 3, "body.1.b": np.zeros(12),
              "norm.mean": np.zeros(obs_dim), "norm.var": np.ones(obs_dim)}
    mission = mission_from_scenario(load_scenario("keep"))
    path = save_policy_arrays(tmp_path / "pol", arrays, "mlp", "clip",
                              (mission.limits.a_v_max_mps2, mission.limits.alpha_phi_max_radps2),
                              {"algo": "test", "task": "keep"})
    cfg = LeaderConfig(mission={}, target=(200.0, 400.0, 40.0), obstacle=(0.0, 0.0, 0.0),
                       ref_heading_rad=np.pi / 2, companion_url="udpout:127.0.0.1:9",
                       policy=str(path))
    act = make_act(cfg, mission)
    brain = LeaderBrain(mission, cfg.target, cfg.obstacle, cfg.ref_heading_rad, act)
    state = np.array([200.0, -400.0, np.pi / 2, 0.0, 15.0, 0.0])
    for sysid in range(1, 7):
        brain.on_state(sysid, state + [3.0 * sysid, 0, 0, 0, 0, 0], 1.0)
    out = act(brain.view())
    assert out.shape == (1, 6, 2)
    assert np.all(np.abs(out[..., 0]) <= mission.limits.a_v_max_mps2 + 1e-9)
    assert np.all(np.abs(out[..., 1]) <= mission.limits.alpha_phi_max_radps2 + 1e-9)
    expected = load_policy(path).act_physical(build_observation(brain.view(), mission))
    assert np.array_equal(out, expected)


def test_simulator_processes_import_neither_torch_nor_leader_brain() -> None:
    code = ("import sys, swarm_sitl.processes.radio, swarm_sitl.processes.vehicle, "
            "swarm_sitl.processes.launcher; "
            "bad = sorted(m for m in sys.modules "
            "if m.split('.')[0] in ('torch', 'leader_brain', 'gymnasium')); "
            "print(bad); sys.exit(1 if bad else 0)")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr


STATE_L = np.array([200.0, -400.0, np.pi / 2, 0.0, 15.0, 0.0])


def test_leader_rejects_non_finite_out_of_envelope_and_future_states() -> None:
    brain = _brain()
    brain.on_state(1, STATE_L, 10.0)
    brain.on_state(4, STATE_L + [0, 20.0, 0, 0, 0, 0], 1e6)  # stamped far in the future
    brain.on_state(4, np.where(np.arange(6) == 0, np.nan, STATE_L), 10.0)
    brain.on_state(4, STATE_L * [1, 1, 1, 1, 100.0, 1], 10.0)  # 1500 m/s
    brain.on_state(4, STATE_L * [1, 1, 1, 1, 1, 1] + [0, 0, 0, 3.0, 0, 0], 10.0)  # 170 deg
    brain.on_state(4, STATE_L + [1e7, 0, 0, 0, 0, 0], 10.0)
    brain.on_state(9, STATE_L, 10.0)
    assert brain.rejected == {"unknown_sysid": 1, "non_finite": 1, "out_of_envelope": 3,
                              "future": 1}
    assert np.isnan(brain.stamp_s[3])
    brain.on_state(4, STATE_L + [0, 20.0, 0, 0, 0, 0], 10.0)  # the real one still gets in
    assert brain.stamp_s[3] == 10.0


def test_a_future_state_held_before_the_leaders_own_is_dropped_when_it_comes() -> None:
    brain = _brain()
    brain.on_state(4, STATE_L, 1e6)
    brain.on_state(1, STATE_L, 10.0)
    assert np.isnan(brain.stamp_s[3]) and brain.rejected["future"] == 1


def test_a_warm_up_report_that_misses_the_first_decision_is_as_old_as_the_flight() -> None:
    """In lockstep SITL the physics holds the initial states through the warm-up, and on
    some seeds a follower's last warm-up report misses the first decision (its route is
    still settling: seed 0 of ``keep`` loses sysids 2 and 4's reports at t = 1 s). Its state
    from t = 0.5 s is its initial one, which the env's leader knows at reset with age 0: the
    first view and observation are the env's (they were 0.5 s old, which a residual policy
    that corrects the leader turned into a different first leader command)."""
    sc = load_scenario("keep")
    core = FormationCore(sc, 1)
    core.reset(seed=0)
    start = core.state[0]
    mission = core.mission
    brain = LeaderBrain(mission, core.target[0], core.obstacle[0], float(core.ref_heading[0]),
                        make_controller("slot", mission), start[1:])
    for t in (0.0, 0.5):
        for sysid in range(1, 7):
            brain.on_state(sysid, start[sysid - 1], t)
    for sysid in (1, 3, 5, 6):  # the flight's first decision is at t = 1 s
        brain.on_state(sysid, start[sysid - 1], 1.0)
    view, env = brain.view(), core.view()
    assert np.array_equal(view.age_s, env.age_s)  # all 0
    for mine, theirs in zip(view, env, strict=True):
        assert np.allclose(mine, theirs, rtol=0.0, atol=1e-9)
    assert np.array_equal(build_observation(view, mission), build_observation(env, mission))
    brain.decide()
    brain.on_state(1, start[0], 1.5)  # a step later, nothing heard: as old as the step
    assert np.allclose(brain.view().age_s, mission.dt_s)
