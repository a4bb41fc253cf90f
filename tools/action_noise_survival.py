"""How long i.i.d. Gaussian actions keep the keep formation together, at a share of the air.

    python tools/action_noise_survival.py --scale 0 --std 0.37

flies ``--episodes`` episodes of zero-mean Gaussian actions (``--std`` of the action limits)
in 64 envs whose turbulence and white noise are ``--scale`` of the scenario's (the training
curriculum's knob, ``FormationVectorEnv.set_disturbance_scale``) and prints the mean episode
time and the outcomes (docs/learning.md, "A disturbance curriculum").
"""

from __future__ import annotations

import argparse

import numpy as np

from leader_brain.learning.envs.vector import FormationVectorEnv
from swarm_sitl.model.outcome import OUTCOME_NAMES


def survival(scale: float, std: float, episodes: int, overrides: list[str],
             seed: int) -> tuple[float, dict[str, float]]:
    """(mean episode time in s, outcome shares) of ``episodes`` noise-driven episodes."""
    env = FormationVectorEnv(num_envs=64, task="keep", overrides=overrides)
    env.set_disturbance_scale(scale)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    lengths: list[float] = []
    outcomes: list[int] = []
    while len(lengths) < episodes:
        _, _, term, trunc, info = env.step(rng.normal(0.0, std, (64, 12)))
        done = term | trunc
        if done.any():
            lengths += (info["episode_length"][done] * env.core.params.dt_s).tolist()
            outcomes += info["final_info"]["outcome"][done].astype(int).tolist()
    counts = np.bincount(np.asarray(outcomes), minlength=len(OUTCOME_NAMES)) / len(outcomes)
    return float(np.mean(lengths)), {n: float(counts[i]) for i, n in enumerate(OUTCOME_NAMES)
                                     if counts[i] > 0}


def main() -> None:
    """Parse the options and print one line."""
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scale", type=float, default=1.0, help="share of the air (default 1)")
    p.add_argument("--std", type=float, default=0.37, help="action noise (default 0.37)")
    p.add_argument("--episodes", type=int, default=300, help="episodes (default 300)")
    p.add_argument("--seed", type=int, default=5, help="seed (default 5)")
    p.add_argument("--set", dest="overrides", action="append", default=[],
                   metavar="SECTION.FIELD=VALUE", help="scenario override (repeatable)")
    a = p.parse_args()
    mean_s, shares = survival(a.scale, a.std, a.episodes, a.overrides, a.seed)
    print(f"scale {a.scale} std {a.std}: mean episode {mean_s:.1f} s, "
          + ", ".join(f"{k} {v:.1%}" for k, v in shares.items()))


if __name__ == "__main__":
    main()
