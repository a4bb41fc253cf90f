"""The classical baselines of the change and obstacle tasks: the column-merge plan keeps
every path apart and the chain in range, and both baselines fly their task."""

from __future__ import annotations

import numpy as np
import pytest

from follower_firmware import protocol
from leader_brain.bridge import mission_from_scenario
from leader_brain.commands.eval import controller_act_fn
from leader_brain.learning.core import FormationCore
from leader_brain.learning.evaluate import evaluate, outcome_names
from leader_brain.runtime.controllers import ColumnMergeController
from swarm_sitl.model.config import load_scenario

HELD_OUT = 31_337


def _planned_offsets(steps: int) -> np.ndarray:
    """The merge plan's slot offsets ``(steps, 5, 2)`` from the nominal start."""
    sc = load_scenario("change", ["randomization.enabled=false"])
    core = FormationCore(sc, 1)
    core.reset(seed=0)
    ctl = ColumnMergeController(mission_from_scenario(sc))
    out = []
    for _ in range(steps):
        offsets, _ = ctl.plan(core.view())
        out.append(offsets[0])
        assert ctl._steps is not None
        ctl._steps += 1
    return np.stack(out)


def _segments_cross(p: np.ndarray, q: np.ndarray) -> bool:
    """Whether polylines ``p`` and ``q`` ``(T, 2)`` intersect anywhere."""
    def orient(a, b, c):
        return np.sign((b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1])
                       - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0]))
    a, b = p[:-1, None], p[1:, None]
    c, d = q[None, :-1], q[None, 1:]
    hit = (orient(a, b, c) * orient(a, b, d) < 0) & (orient(c, d, a) * orient(c, d, b) < 0)
    return bool(hit.any())


def test_merge_plan_never_crosses_two_followers_paths() -> None:
    plan = _planned_offsets(100)  # 50 s: past the 40 s merge
    for i in range(5):
        for j in range(i + 1, 5):
            assert not _segments_cross(plan[:, i], plan[:, j]), (i + 1, j + 1)


def test_merge_plan_keeps_uavs_apart_and_the_chain_inside_radio_range() -> None:
    plan = _planned_offsets(100)
    pos = np.concatenate([np.zeros((len(plan), 1, 2)), plan], axis=1)  # leader at the origin
    pair = protocol.pair_distances(pos[..., 0], pos[..., 1])
    assert pair.min() > 10.5  # the crash distance is 3 m; noise needs the rest
    # Even with the radio range cut to 25 m the planned formation stays one component.
    codes = protocol.graph_codes(pair, 25.0)
    assert np.all(protocol.num_components(protocol.adjacency_from_codes(codes)) == 1)
    # It ends in the column: every follower on the centre line at its goal distance.
    np.testing.assert_allclose(plan[-1], [[-36, 0], [-72, 0], [-54, 0], [-90, 0], [-18, 0]],
                               atol=1e-9)


def test_the_merge_plan_refuses_exponents_it_cannot_fly() -> None:
    mission = mission_from_scenario(load_scenario("change"))
    with pytest.raises(ValueError, match="lateral_exponent must be 5 exponents >= 1"):
        ColumnMergeController(mission, lateral_exponent=(0.5, 2.0, 3.0, 2.0, 1.0))
    with pytest.raises(ValueError, match="along_exponent must be 5 exponents"):
        ColumnMergeController(mission, along_exponent=(1.0, 1.3))


def _min_separation_m(tracks: np.ndarray) -> np.ndarray:
    """Each episode's closest approach of any two UAVs ``(N,)`` over tracks ``(T, N, 6, 6)``."""
    pos = tracks[..., :2]
    d = np.linalg.norm(pos[:, :, :, None] - pos[:, :, None, :], axis=-1)
    d[..., np.arange(6), np.arange(6)] = np.inf
    out: np.ndarray = d.min(axis=(0, 2, 3))
    return out


def test_the_merge_flies_where_the_old_plan_failed() -> None:
    # Under the old plan (one lateral exponent, 1.5, for every follower) a wing passed the
    # follower behind it with about 8 m planned between them and tracking errors closed the
    # rest (collisions), or a follower fell back ahead of the column, out of radio range
    # (comm failures). Which episodes of ``swarm eval --task change --seed 777001 --episodes
    # 2000`` those are depends on the air drawn, so they are found, not listed; in the
    # turbulence (gusts shared across the formation) the old plan's failures are comm
    # failures, its collisions came with the former per-step displacement noise.
    sc = load_scenario("change")
    runs = {}
    for name, ctl_args in (("old", {"lateral_exponent": (1.5,) * 5,
                                    "along_exponent": (1.0,) * 5}), ("new", {})):
        ctl = ColumnMergeController(mission_from_scenario(sc), **ctl_args)
        runs[name] = evaluate(lambda view, _core, c=ctl: c(view), sc, 2000, 777_001,
                              record_tracks=True)
    old, new = runs["old"], runs["new"]
    old_names = outcome_names(old.outcome)
    formerly = np.array([i for i, name in enumerate(old_names)
                         if name in ("collision", "comm_failure")])
    assert len(formerly) > 0
    assert outcome_names(new.outcome[formerly]) == ["success"] * len(formerly)
    assert _min_separation_m(new.tracks[:, formerly]).min() > 5.0
    assert new.stats["collision_rate"] == 0.0 and new.stats["comm_failure_rate"] == 0.0


@pytest.mark.parametrize(("task", "checks"), [
    ("change", {"success_rate": (0.95, 1.0), "collision_rate": (0.0, 0.0),
                "delta_x_m": (0.0, 10.0)}),
    ("obstacle", {"success_rate": (0.95, 1.0), "obstacle_hit_rate": (0.0, 0.0),
                  "collision_rate": (0.0, 0.01), "comm_failure_rate": (0.0, 0.01)}),
])
def test_the_task_baseline_flies_its_task(task: str, checks: dict) -> None:
    sc = load_scenario(task)
    act, _ = controller_act_fn("slot", sc)
    stats = evaluate(act, sc, 200, HELD_OUT).stats
    for key, (low, high) in checks.items():
        assert low <= stats[key] <= high, (key, stats[key])


def test_a_zero_residual_flies_exactly_the_baseline_and_autoreset_restarts_its_plan() -> None:
    from leader_brain.learning.envs import FormationVectorEnv

    sc = load_scenario("change")
    env = FormationVectorEnv(num_envs=8, scenario=sc, residual="slot", residual_scale=0.3)
    env.reset(seed=5)
    core = FormationCore(sc, 8)
    core.reset(seed=5)
    ctl = ColumnMergeController(mission_from_scenario(sc))
    for _ in range(30):  # well before any episode ends
        _, _, term, trunc, _ = env.step(np.zeros((8, 12), np.float32))
        core.step(ctl(core.view()))
        assert not (term.any() or trunc.any())
        np.testing.assert_array_equal(env.core.state, core.state)
    assert isinstance(env.baseline, ColumnMergeController)
    assert env.baseline._steps is not None
    env.baseline.reset(np.arange(8) == 3)
    env.step(np.zeros((8, 12), np.float32))
    assert env.baseline._steps[3] == 1 and env.baseline._steps[0] == 31


def test_a_followers_only_residual_leaves_the_leader_to_its_controller() -> None:
    from follower_firmware.residual import combine_residual, residual_scales

    base = np.zeros((2, 6, 2))
    residual = np.full((2, 6, 2), 0.5)
    limits = np.array([1.5, 0.5])
    both = combine_residual(base, residual, residual_scales(0.6, leader=True), limits)
    followers = combine_residual(base, residual, residual_scales(0.6, leader=False), limits)
    np.testing.assert_allclose(both[:, 0], 0.3)
    np.testing.assert_array_equal(followers[:, 0], 0.0)
    np.testing.assert_array_equal(followers[:, 1:], both[:, 1:])
