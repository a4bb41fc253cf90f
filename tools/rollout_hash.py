"""A SHA-256 of kinematic rollouts: what the leader sees, what the followers report, the
states, rewards and outcomes, step by step, with autoresets.

    python tools/rollout_hash.py

Slot and the shipped policy on ``FormationCore`` (the env's core) in four scenarios of the
keep task: nominal, 150 ms latency with 10 % loss (the radio model's substep feed), sensor
noise, and the short-range moderate corner with a 4 m/s crosswind. A change that must leave
the kinematic flights alone leaves the last line unchanged (the speed-report change:
``2f0d2d6f...`` before and after). Prints one line per scenario and pilot, then the hash.
"""

from __future__ import annotations

import argparse
import hashlib
import sys

import numpy as np

from leader_brain.commands.eval import pilot_factory
from leader_brain.learning.core import FormationCore
from swarm_sitl.model.config import load_scenario

SCENARIOS = ([], ["comm.latency_s=0.15", "comm.loss_prob=0.1"],
             ["sensor.speed_sigma_mps=0.3", "sensor.pos_sigma_m=1.0"],
             ['disturbance.turbulence="moderate"', "comm.d_com_m=26.0",
              "disturbance.wind_x_mps=-4.0"])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=4242)
    ap.add_argument("--envs", type=int, default=8)
    ap.add_argument("--steps", type=int, default=120)
    args = ap.parse_args()
    h = hashlib.sha256()

    def feed(*arrays: np.ndarray) -> None:
        for a in arrays:
            h.update(np.ascontiguousarray(a).tobytes())

    for overrides in SCENARIOS:
        sc = load_scenario("keep", overrides)
        for pilot in ("slot", "default"):
            core = FormationCore(sc, args.envs)
            core.reset(seed=args.seed)
            act = pilot_factory(pilot, False)(sc)
            for _ in range(args.steps):
                view = core.view()
                feed(*view)
                res = core.step(act(view, core))
                feed(core.state, core.delivered, core.age_s, res.reward, res.outcome,
                     res.terminated)
                done = res.terminated | res.truncated
                if done.any():
                    core.reset(mask=done)
            print(overrides, pilot, h.hexdigest()[:16], flush=True)
    print(h.hexdigest())
    return 0


if __name__ == "__main__":
    sys.exit(main())
