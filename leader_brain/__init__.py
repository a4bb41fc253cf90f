"""The leader's brain: observation, rewards, envs, learning, evaluation and the leader process."""
