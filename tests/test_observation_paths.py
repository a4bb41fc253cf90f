"""One env's observation (the leader's, in floats) has the bits of the arrays' path.

The env builds observations of many envs on arrays; the leader process builds one per
decision through ``build_observation``'s one-env path. The lockstep SITL flight matches the
env only if both give the same float32 bits, so these tests compare bits, not closeness.
Which math library numpy calls depends on the CPU (its AVX-512 loops for tan, exp or arctan2
differ from libm in the last bit), so these run in ``make test``'s parity reruns too.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from follower_firmware.swarm import wrap_angle
from leader_brain.bridge import mission_from_scenario
from leader_brain.runtime.mission import Mission
from leader_brain.runtime.observation import OBS_CLIP, OBS_DIM, build_observation
from leader_brain.runtime.view import LeaderView
from swarm_sitl.model.config import load_scenario

pytestmark = pytest.mark.parity


def _views(rng: np.random.Generator, count: int) -> LeaderView:
    """``count`` random views: close and far formations, tight and wide turns, headings
    beyond +-pi, fresh and unheard followers, with and without an obstacle."""
    scale = rng.choice([1.0, 30.0, 400.0, 5000.0], (count, 1))
    own = np.stack([rng.uniform(-1, 1, count) * scale[:, 0], rng.uniform(-1, 1, count)
                    * scale[:, 0], rng.uniform(-9, 9, count), rng.uniform(-1, 1, count),
                    rng.uniform(5, 30, count), rng.uniform(-1, 1, count)], axis=-1)
    fol = np.concatenate([own[:, None, :2] + rng.uniform(-1, 1, (count, 5, 2)) * scale[:, None],
                          rng.uniform(-9, 9, (count, 5, 1)), rng.uniform(-1, 1, (count, 5, 1)),
                          rng.uniform(5, 30, (count, 5, 1)), rng.uniform(-1, 1, (count, 5, 1))],
                         axis=-1)
    age = rng.choice([0.0, 0.5, 3.0, 1000.0], (count, 5)) * rng.uniform(0.5, 1.0, (count, 5))
    target = np.stack([rng.uniform(-900, 900, count), rng.uniform(-900, 900, count),
                       rng.uniform(0, 60, count)], axis=-1)
    radius = np.where(rng.random(count) < 0.5, 0.0, rng.uniform(1, 100, count))
    obstacle = np.stack([rng.uniform(-900, 900, count), rng.uniform(-900, 900, count), radius],
                        axis=-1)
    drift = rng.normal(0.0, 2.0, (count, 2))  # not observed; the view carries it
    return LeaderView(own, fol, age, rng.uniform(-7, 7, count), target, obstacle, drift)


def _row(view: LeaderView, i: int) -> LeaderView:
    return LeaderView(*(a[i:i + 1] for a in view))


@pytest.mark.parametrize("task", ["keep", "change", "obstacle"])
def test_one_env_gives_the_bits_of_the_batch(task: str) -> None:
    mission: Mission = mission_from_scenario(load_scenario(task, []))
    views = _views(np.random.default_rng(len(task)), 2000)
    batch = build_observation(views, mission)  # arrays: more than one env
    one = np.concatenate([build_observation(_row(views, i), mission) for i in range(2000)])
    assert one.dtype == batch.dtype == np.float32 and one.shape == (2000, OBS_DIM)
    assert np.array_equal(one.view(np.int32), batch.view(np.int32))
    # the draw reaches the clip and both obstacle cases, so those paths were compared
    assert (np.abs(batch) == OBS_CLIP).any() and (batch[:, 6] == 0).any()
    assert (batch[:, 6] != 0).any()


def test_wrap_angle_of_a_float_has_the_bits_of_the_array_path() -> None:
    rng = np.random.default_rng(3)
    angles = np.concatenate([rng.uniform(-20, 20, 20000), rng.uniform(-1e6, 1e6, 2000),
                             [0.0, -0.0, math.pi, -math.pi, 3 * math.pi, -2 * math.pi,
                              math.nextafter(math.pi, 0), math.nextafter(-math.pi, 0)]])
    floats = np.array([wrap_angle(a) for a in angles.tolist()])
    assert np.array_equal(floats.view(np.int64), wrap_angle(angles).view(np.int64))
    assert all(-math.pi <= a < math.pi for a in floats.tolist())
