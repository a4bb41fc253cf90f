"""Lockstep SITL without relays (comm.variant = "direct"): the protocol-free system the
paper's PPO-Exp-Pro row flies."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from leader_brain.bridge import mission_from_scenario
from leader_brain.learning.core import FormationCore
from leader_brain.runtime.brain import Act, LeaderBrain
from leader_brain.runtime.controllers import make_controller
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import load_npz_policy
from leader_brain.sitl.flight import FlightSpec, fly
from leader_brain.sitl.parity import fly_vs_env
from swarm_sitl.model.config import Scenario, load_scenario
from swarm_sitl.model.outcome import OUTCOME_NAMES

SEED = 0
"""a short flight (12 steps)"""
DIRECT = ["comm.variant=direct"]


def _env_outcome(seed: int) -> str:
    sc = load_scenario("keep", DIRECT)
    core = FormationCore(sc, 1)
    core.reset(seed=seed)
    ctl = make_controller("slot", core.mission)
    for _ in range(sc.max_steps):
        res = core.step(ctl(core.view()))
        if res.terminated[0] or res.truncated[0]:
            break
    return OUTCOME_NAMES[int(res.outcome[0])]


def test_followers_out_of_direct_range_get_nothing(tmp_path: Path) -> None:
    """Followers 2 and 4 start 40 m from the leader (d_com 30 m): without relays no
    setpoint reaches them while they are out of its range (the leader addresses them from
    the flight plan, as the env does, so one that flies into range gets what it is sent
    from then on), no follower relays anything, and the flight ends as the env's."""
    # the env's rule for a split swarm (SITL's default flies on and heals)
    sc = load_scenario("keep", DIRECT)
    spec = FlightSpec(scenario=sc, seed=SEED, controller="slot",
                      gcs_url="udpout:127.0.0.1:9", log_dir=tmp_path, end_on="comm_failure")
    flight = fly(spec)
    assert flight.result.ok, flight.result.message
    vehicles = flight.summary["vehicles"]
    tracks = np.load(tmp_path / "tracks.npy")  # (steps, 6, state): x_m, y_m first
    for k in ("2", "4"):
        i = int(k)
        dist_m = np.hypot(tracks[:, i, 0] - tracks[:, 0, 0], tracks[:, i, 1] - tracks[:, 0, 1])
        assert vehicles[k]["setpoints_applied"] <= int(np.sum(dist_m < sc.comm.d_com_m)), k
    assert vehicles["1"]["setpoints_applied"] > 0
    for k in ("1", "2", "3", "4", "5"):
        assert vehicles[k]["relayed_up"] == 0 and vehicles[k]["relayed_down"] == 0
    assert flight.summary["outcome"] == _env_outcome(SEED)


PRO_POLICY = Path(__file__).parent / "data" / "pro-policy"
"""a small PPO-Exp-pro policy: ``swarm train --algo ppo-exp --set comm.variant=direct
--steps 30000 --seed 1``"""
PRO_SEEDS = (0, 7)
"""a few seeds in CI (``tools/sitl_parity.py`` flies ten); on seed 7 a follower out of the
leader's range from the start hears nothing for longer than ``fs_long_s``: it must fly wings
level at the speed held all along, as the env flies it, not its failsafe loiter"""


def test_pro_policy_in_sitl_ends_as_the_env(tmp_path: Path) -> None:
    """A policy trained without relays flies lockstep SITL to the env's outcome at the env's
    step: the leader starts from the flight plan's formation, as the env's leader view does
    at reset, so followers out of its direct range are where the env's leader believes them
    before it hears them, and a follower no setpoint has reached yet flies wings level at the
    speed held, however long that lasts, as in the env."""
    sc = load_scenario("keep", DIRECT)
    for seed in PRO_SEEDS:
        r = fly_vs_env(PRO_POLICY, sc, seed, tmp_path / f"seed{seed}")
        assert r["sitl_outcome"] == r["env_outcome"], seed
        assert r["sitl_steps"] == r["env_steps"] >= 5, seed


def _mirrored_views_differ(sc: Scenario, seed: int, pilot: Act) -> tuple[int, float]:
    """The env flies ``pilot`` on ``seed`` while a :class:`LeaderBrain` is handed what its
    leader process would be (its own state every step, each follower's as the env delivers
    it, the flight plan's formation for the rest; stamped 1 s on, as after the SITL's
    warm-up); returns the first step whose views differ by more than 1e-9 and by how much,
    or ``(-1, 0.0)``."""
    core = FormationCore(sc, 1)
    core.reset(seed=seed)
    held: list[np.ndarray] = []
    brain = LeaderBrain(core.mission, core.target[0], core.obstacle[0],
                        float(core.ref_heading[0]), lambda _: held[-1], core.state[0, 1:])
    for k in range(sc.max_steps):
        t = 1.0 + k * sc.model.dt_s
        brain.on_state(1, core.state[0, 0], t)
        fresh = core.downlink[0, 1:] if k == 0 else core.age_s[0] == 0.0
        for i in np.flatnonzero(fresh):
            brain.on_state(i + 2, core.delivered[0, i], t)
        env = core.view()
        gap = max(float(np.abs(np.asarray(a, float) - np.asarray(b, float)).max())
                  for a, b in zip(env, brain.view(), strict=True))
        if gap > 1e-9:
            return k, gap
        held.append(pilot(env))
        brain.decide()
        res = core.step(held[-1])
        if res.terminated[0] or res.truncated[0]:
            return -1, 0.0
    return -1, 0.0


def test_the_leader_process_predicts_followers_never_heard_as_the_env() -> None:
    """A follower never heard (out of direct range from the start) is predicted from the
    flight plan's state, older each step, ``MAX_PREDICTION_S`` at most under the setpoints
    the leader remembers: the leader process remembers as many decisions as the env's
    leader (``view.kept_decisions``). It used to keep 22, so from step 7 (3.5 s) on its
    prediction flew the setpoints of the first two decisions where the env's, already
    overwritten, flew wings level: 0.26 m apart on seed 0, and the pro policy's decisions
    departed from the env's there. A follower heard, then silent for longer than that, is
    flown from its own stamp, not from the oldest setpoint remembered (which the brain did
    once its ring had wrapped: the slot controller's seed 3, 0.81 m at step 24). The
    mirrored brain's views are the env's to 1e-9."""
    sc = load_scenario("keep", DIRECT)
    mission = mission_from_scenario(sc)
    pro = make_policy_pilot(load_npz_policy(PRO_POLICY), mission)
    for seed in PRO_SEEDS:
        assert _mirrored_views_differ(sc, seed, pro) == (-1, 0.0), seed
    slot = make_controller("slot", mission)
    for seed in (0, 3):
        assert _mirrored_views_differ(sc, seed, slot) == (-1, 0.0), seed
