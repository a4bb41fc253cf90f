"""Learning: rewards, the batched simulation core, gymnasium envs, the PPO family, SB3
baselines, policy files, evaluation, presets and training run folders.

Torch, gymnasium and SB3 come with the ``[train]`` extra; the modules that need them import
them at the top, and the CLI imports those modules only inside the subcommands that need them.
"""
