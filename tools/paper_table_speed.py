"""CPU seconds per PPO update (2048 env steps collected, then the update) of ppo-exp,
ppo-exp-dec and ippo, interleaved in one process, so the ratio holds on a loaded machine.

    python tools/paper_table_speed.py --rounds 3
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from leader_brain.learning.config import PPOConfig
from leader_brain.learning.envs import FormationVectorEnv
from leader_brain.learning.mappo import MultiAgentPPO
from leader_brain.learning.multiagent import MultiAgentBatch
from leader_brain.learning.ppo import PPO
from swarm_sitl.model.config import load_scenario


def main() -> None:
    """Print the median CPU time of collect and update per learner."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    args = p.parse_args()
    torch.set_num_threads(1)
    sc = load_scenario("keep")
    agents: dict[str, PPO | MultiAgentPPO] = {
        "ppo-exp": PPO(PPOConfig(algo="ppo-exp"), FormationVectorEnv(num_envs=64, scenario=sc),
                       1),
        "ppo-exp-dec": MultiAgentPPO(PPOConfig(algo="ppo-exp-dec"), MultiAgentBatch(sc, 64), 1),
        "ippo": MultiAgentPPO(PPOConfig(algo="ippo"), MultiAgentBatch(sc, 64), 1),
    }
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in agents}
    for _ in range(args.rounds):
        for name, agent in agents.items():
            t0 = time.process_time()
            agent.collect()
            t1 = time.process_time()
            agent.update()
            times[name].append((t1 - t0, time.process_time() - t1))
    for name, rows in times.items():
        col, upd = np.median(np.asarray(rows), axis=0)
        print(f"{name:12s} collect {col:.2f} s  update {upd:.2f} s  (CPU s per 2048 env steps, "
              f"median of {args.rounds})")


if __name__ == "__main__":
    main()
