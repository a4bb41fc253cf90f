"""``render_mode="rgb_array"``: the frames show the formation where it is."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from leader_brain.learning.envs import FormationEnv, FormationVectorEnv
from leader_brain.learning.envs.render import BACKGROUND, FOLLOWER, LEADER, viewport_for


def _pixel(frame: np.ndarray, state: np.ndarray, k: int) -> tuple[int, ...]:
    row, col = viewport_for(state).to_pixel(state[k, 0], state[k, 1])
    return tuple(int(v) for v in frame[int(round(float(row))), int(round(float(col)))])


@pytest.fixture(scope="module")
def env() -> FormationEnv:
    made = gym.make("swarm/FormationKeeping-v0", render_mode="rgb_array")
    assert isinstance(made.unwrapped, FormationEnv)
    return made.unwrapped


def test_the_frame_shows_each_uav_at_its_position(env: FormationEnv) -> None:
    env.reset(seed=2)
    for _ in range(4):
        env.step(np.zeros(12, dtype=np.float32))
    frame = env.render()
    assert frame is not None and frame.shape == (256, 256, 3) and frame.dtype == np.uint8
    state = env.core.state[0]
    assert _pixel(frame, state, 0) == LEADER
    for k in range(1, 6):
        assert _pixel(frame, state, k) == FOLLOWER, k
    assert tuple(frame[0, 0]) == BACKGROUND  # the corner: nothing there
    # North is up and east is right: the drawn leader is where the projection says.
    rows, cols = np.nonzero((frame == LEADER).all(axis=-1))
    assert abs(rows.mean() - 128) < 3 and abs(cols.mean() - 128) < 3


def test_moving_a_uav_moves_it_in_the_frame(env: FormationEnv) -> None:
    env.reset(seed=2)
    before = env.render()
    state = env.core.state[0].copy()
    env.core.state[0, 3, 0] += 20.0  # follower 3, 20 m east
    env.core.state[0, 3, 1] -= 10.0  # and 10 m south
    after = env.render()
    assert before is not None and after is not None
    moved = env.core.state[0]
    assert _pixel(after, moved, 3) == FOLLOWER and _pixel(before, moved, 3) != FOLLOWER
    assert _pixel(after, state, 3) != FOLLOWER
    view = viewport_for(moved)
    row, col = view.to_pixel(moved[3, 0], moved[3, 1])
    row0, col0 = view.to_pixel(state[3, 0], state[3, 1])
    assert col - col0 == pytest.approx(20.0 / view.m_per_px)  # east: right
    assert row - row0 == pytest.approx(10.0 / view.m_per_px)  # south: down


def test_the_vector_env_renders_one_frame_per_sub_env(env: FormationEnv) -> None:
    vec = gym.make_vec("swarm/FormationKeeping-v0", num_envs=3,
                       vectorization_mode="vector_entry_point", render_mode="rgb_array")
    vec.reset(seed=[4, 5, 6])
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 3
    for i, seed in enumerate((4, 5, 6)):
        env.reset(seed=seed)
        assert np.array_equal(frames[i], env.render())  # sub-env i is drawn, not another
    assert not np.array_equal(frames[0], frames[1])


def test_render_mode_none_renders_nothing_and_an_unknown_mode_is_refused() -> None:
    assert FormationVectorEnv.metadata["render_modes"] == ["rgb_array"]
    with pytest.raises(ValueError, match="render_mode: 'human' is not offered"):
        FormationEnv(render_mode="human")
    with pytest.raises(ValueError, match="render_mode: 'human' is not offered"):
        FormationVectorEnv(num_envs=1, render_mode="human")
    quiet = FormationEnv(render_mode=None)
    quiet.reset(seed=0)
    assert quiet.render() is None
