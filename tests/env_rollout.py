"""The env core flying the slot controller on what its leader sees, as a SITL flight of the
same seed should: the reference the lockstep parity tests compare against."""

from __future__ import annotations

import numpy as np

from leader_brain.learning.core import FormationCore
from leader_brain.runtime.controllers import make_controller
from swarm_sitl.model.config import load_scenario
from swarm_sitl.model.outcome import OUTCOME_NAMES


def env_rollout(seed: int, overrides: tuple[str, ...] = ()) -> tuple[np.ndarray, str]:
    """Tracks (steps + 1, 6, 6) and the outcome's name of the keep task's episode ``seed``."""
    sc = load_scenario("keep", list(overrides))
    core = FormationCore(sc, 1)
    core.reset(seed=seed)
    return slot_rollout(core, sc.max_steps)


def slot_rollout(core: FormationCore, max_steps: int) -> tuple[np.ndarray, str]:
    """The slot controller flying a reset one-env ``core`` (either backend) to its episode's
    end: tracks (steps + 1, 6, 6) and the outcome's name."""
    ctl = make_controller("slot", core.mission)
    tracks = [core.state[0].copy()]
    for _ in range(max_steps):
        res = core.step(ctl(core.view()))
        tracks.append(core.state[0].copy())
        if res.terminated[0] or res.truncated[0]:
            break
    return np.stack(tracks), OUTCOME_NAMES[int(res.outcome[0])]
