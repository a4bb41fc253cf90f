"""Gymnasium registration of the formation tasks.

``gymnasium.make("swarm/FormationKeeping-v0")`` gives the single env and
``gymnasium.make_vec(id, num_envs=1024, vectorization_mode="vector_entry_point")`` the
native batched one, with Gymnasium's default ``autoreset_mode`` (NEXT_STEP; pass
``autoreset_mode=AutoresetMode.SAME_STEP`` for the trainers' mode). Extra keyword arguments
(``overrides=["disturbance.sigma_uv_mps=1.5"]``, ``scenario=...``, ``render_mode="rgb_array"``) are
passed to both.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

from leader_brain.learning.envs.single import FormationEnv
from leader_brain.learning.envs.vector import FormationVectorEnv

ENV_IDS = {
    "keep": "swarm/FormationKeeping-v0",
    "change": "swarm/FormationChange-v0",
    "obstacle": "swarm/ObstacleAvoidance-v0",
}

for _task, _env_id in ENV_IDS.items():
    if _env_id not in registry:
        register(
            id=_env_id,
            entry_point="leader_brain.learning.envs.single:FormationEnv",
            vector_entry_point="leader_brain.learning.envs.vector:make_vector_env",
            max_episode_steps=None,
            kwargs={"task": _task},
        )

__all__ = ["ENV_IDS", "FormationEnv", "FormationVectorEnv"]
