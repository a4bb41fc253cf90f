"""A policy flown in lockstep SITL against the env on the same seed, and its decision times.

:func:`fly_vs_env` flies one seed of a centralized policy (the leader process decides for
all six) or a decentralized one (each follower's actor in its own vehicle process, the
leader's in the leader process) with the env's end-on rule, and rolls the env out on the
same episode: the core for a centralized policy, the multi-agent batch for a dec one. Same
outcome and step count are the parity claim; the largest position gap shows how close the
tracks stay (float32 on the MAVLink wire is the one difference by design, with the firmware's
steering to a setpoint's end targets where a limit stops a follower within a step:
docs/sitl.md, "What the leader process knows").

:func:`deployed_times` reads the decision times every host wrote (``times_*.json``: per
decision its time, the CPU seconds of the whole decision and of the forward pass alone) and
gives T per 200-step episode three ways: all decisions' compute summed over hosts, the
latency of a step as deployed (the slowest host of that step: the leader alone for a
centralized policy, the slowest of six for a dec one), and the forward passes alone.
``tools/sitl_parity.py`` prints both for many seeds.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from follower_firmware.dec_actor import is_dec_policy, load_dec_policy
from leader_brain.learning.core import FormationCore
from leader_brain.learning.multiagent import MultiAgentBatch
from leader_brain.runtime.pilot import make_policy_pilot
from leader_brain.runtime.policy import load_npz_policy
from leader_brain.sitl.flight import FlightSpec, fly
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.outcome import OUTCOME_NAMES

EPISODE_STEPS = 200
"""T is given per episode of this many decisions, as the paper's"""


def env_rollout(policy_dir: str | Path, sc: Scenario, seed: int) -> tuple[np.ndarray, str]:
    """The env flying the policy on ``seed``'s first episode: tracks ``(steps + 1, 6, 6)``
    and the outcome's name."""
    if is_dec_policy(policy_dir):
        dec = load_dec_policy(policy_dir)
        batch = MultiAgentBatch(sc, 1, autoreset=False, **dec.residual_settings())
        obs, _ = batch.reset(seed=seed)
        core = batch.core
        tracks = [core.state[0].copy()]
        for _ in range(sc.max_steps):
            res = batch.step(dec.act(obs))
            obs = res.obs
            tracks.append(core.state[0].copy())
            if res.terminated[0] or res.truncated[0]:
                return np.stack(tracks), OUTCOME_NAMES[int(res.info["outcome"][0])]
        raise RuntimeError("the batch ran past max_steps without truncating")
    core = FormationCore(sc, 1)
    core.reset(seed=seed)
    pilot = make_policy_pilot(load_npz_policy(policy_dir), core.mission)
    tracks = [core.state[0].copy()]
    for _ in range(sc.max_steps):
        step = core.step(pilot(core.view()))
        tracks.append(core.state[0].copy())
        if step.terminated[0] or step.truncated[0]:
            return np.stack(tracks), OUTCOME_NAMES[int(step.outcome[0])]
    raise RuntimeError("the core ran past max_steps without truncating")


def deployed_times(log_dir: Path) -> dict[str, float]:
    """T per 200-step episode, in CPU ms, from the hosts' ``times_*.json`` (module doc)."""
    per_step: dict[int, list[tuple[float, float]]] = {}
    hosts = 0
    for path in sorted(Path(log_dir).glob("times_*.json")):
        hosts += 1
        for ms, decide_s, infer_s in json.loads(path.read_text()):
            per_step.setdefault(int(ms), []).append((decide_s, infer_s))
    if not per_step:
        return {}
    steps = len(per_step)
    scale = EPISODE_STEPS / steps * 1e3
    total = sum(d for rows in per_step.values() for d, _ in rows)
    latency = sum(max(d for d, _ in rows) for rows in per_step.values())
    infer = sum(i for rows in per_step.values() for _, i in rows)
    return {"hosts": float(hosts), "steps_timed": float(steps),
            "all_decisions_ms": total * scale, "latency_ms": latency * scale,
            "inference_ms": infer * scale}


def fly_vs_env(policy_dir: str | Path, sc: Scenario, seed: int, log_dir: Path,
               reply_timeout_s: float = 60.0) -> dict[str, Any]:
    """One lockstep SITL flight of the policy beside the env's rollout of the same seed."""
    env_tracks, env_outcome = env_rollout(policy_dir, sc, seed)
    # the env's end-on rule; a patient lockstep so a loaded machine does not count as hung
    spec = FlightSpec(scenario=sc, seed=seed, policy=str(policy_dir),
                      gcs_url="udpout:127.0.0.1:9", log_dir=log_dir, end_on="comm_failure",
                      reply_timeout_s=reply_timeout_s)
    flight = fly(spec)
    if not flight.result.ok:
        raise RuntimeError(f"seed {seed}: the SITL flight failed: {flight.result.message}")
    if flight.summary is None:
        raise RuntimeError(f"seed {seed}: the SITL flight left no summary")
    sitl = np.load(flight.tracks_path)
    n = min(len(sitl), len(env_tracks))
    gap = float(np.abs(sitl[:n, :, :2] - env_tracks[:n, :, :2]).max())
    return {"seed": seed, "env_outcome": env_outcome, "sitl_outcome": flight.summary["outcome"],
            "env_steps": len(env_tracks) - 1, "sitl_steps": int(flight.summary["steps"]),
            "max_position_gap_m": gap, "summary": flight.summary,
            **deployed_times(log_dir)}
