"""Lockstep SITL without relays (comm.variant = "direct"): the protocol-free system the
paper's PPO-Exp-Pro row flies."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from leader_brain.learning.core import FormationCore
from leader_brain.runtime.controllers import make_controller
from leader_brain.sitl.flight import FlightSpec, fly
from leader_brain.sitl.parity import fly_vs_env
from swarm_sitl.model.config import load_scenario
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
