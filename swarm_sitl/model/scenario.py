"""Episode set-up drawn from a Scenario: start poses, target, obstacle and the air.

RNG order contract (the env and the SITL vehicles both rely on it for parity):
``rng = np.random.default_rng(seed)``; ``setup = sample_episode(rng, scenario, n)`` (which
draws the turbulence field's start last); then, with ``gust = setup.noise.gust0``, once per
decision step before stepping, ``eta, gust = draw_noise(rng, setup.noise, gust)``. So the
wind every backend flies is a function of the reset seed alone.
A SITL flight's episode is derived once, by :func:`sitl_episode`, and every process receives
it with the generator's state (:class:`SitlEpisode`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from follower_firmware.params import FirmwareParams
from follower_firmware.swarm import NUM_UAVS
from swarm_sitl.model import turbulence
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.dynamics import PHI, PSI, STATE_DIM, NoiseParams, V, W, X, Y


class EpisodeSetup(NamedTuple):
    """Everything that is fixed for one episode, batched over ``num_envs``."""

    state: np.ndarray
    """``(N, 6, 6)`` initial UAV states"""
    target: np.ndarray
    """``(N, 3)`` target ``(x_m, y_m, radius_m)``"""
    obstacle: np.ndarray
    """``(N, 3)`` obstacle ``(x_m, y_m, radius_m)``; radius 0 means none"""
    noise: NoiseParams
    ref_heading_rad: np.ndarray
    """``(N,)`` the initial heading: slot bearings in the world frame are measured from it"""


def slot_offsets(heading_rad: np.ndarray, bearing_deg: tuple[float, ...],
                 length_m: tuple[float, ...]) -> np.ndarray:
    """World offsets ``(N, 5, 2)`` of slots from the leader for headings ``(N,)``."""
    ang = heading_rad[:, None] + np.radians(np.asarray(bearing_deg))[None, :]
    offs: np.ndarray = (np.stack([np.cos(ang), np.sin(ang)], axis=-1)
                        * np.asarray(length_m)[None, :, None])
    return offs


def mean_separation_m(sc: Scenario) -> float:
    """The mean distance between two UAVs of the formation in its slots."""
    f = sc.formation
    pos = np.concatenate([np.zeros((1, 2)), slot_offsets(
        np.zeros(1), f.slot_bearing_deg, f.slot_length_m)[0]])
    d = np.linalg.norm(pos[:, None] - pos[None, :], axis=-1)
    return float(d[np.triu_indices(len(pos), 1)].mean())


def sample_episode(rng: np.random.Generator, sc: Scenario, num_envs: int) -> EpisodeSetup:
    """Draw ``num_envs`` episode set-ups (no draws at all when randomization is disabled)."""
    n, f, r = num_envs, sc.formation, sc.randomization
    leader = np.tile([f.leader_x_m, f.leader_y_m], (n, 1)).astype(float)
    heading = np.full(n, math.radians(f.heading_deg))
    jitter = np.zeros((n, NUM_UAVS - 1, 2))
    target = np.tile([sc.target.x_m, sc.target.y_m, sc.target.radius_m], (n, 1)).astype(float)
    air = sc.disturbance
    sigma = np.full(n, air.turbulence_sigma_mps)
    wind = np.tile([air.wind_x_mps, air.wind_y_mps], (n, 1)).astype(float)
    if r.enabled:
        leader += rng.uniform(-1, 1, (n, 2)) * r.start_xy_m
        heading += rng.uniform(-1, 1, n) * math.radians(r.start_heading_deg)
        jitter = rng.uniform(-1, 1, (n, NUM_UAVS - 1, 2)) * r.follower_jitter_m
        target[:, :2] += rng.uniform(-1, 1, (n, 2)) * r.target_xy_m
        level = rng.uniform(0, 1, n)
        wind_speed = rng.uniform(0, 1, n) * r.wind_max_mps
        wind_dir = rng.uniform(-np.pi, np.pi, n)
        if r.sigma_xy_min_mps >= 0:
            sigma = r.sigma_xy_min_mps + level * (r.sigma_xy_max_mps - r.sigma_xy_min_mps)
        wind += wind_speed[:, None] * np.stack([np.cos(wind_dir), np.sin(wind_dir)], axis=-1)

    state = np.zeros((n, NUM_UAVS, STATE_DIM))
    state[:, 0, X:Y + 1] = leader
    state[:, 1:, X:Y + 1] = (leader[:, None, :]
                             + slot_offsets(heading, f.slot_bearing_deg, f.slot_length_m) + jitter)
    state[:, :, PSI] = heading[:, None]
    state[:, :, PHI] = 0.0
    state[:, :, V] = f.speed_mps
    state[:, :, W] = 0.0
    obstacle = np.tile([sc.obstacle.x_m, sc.obstacle.y_m, sc.obstacle.radius_m], (n, 1))
    gust0 = np.zeros((n, NUM_UAVS + 1, turbulence.GUST_DIM))
    if (sigma > 0).any():
        gust0 = turbulence.initial_gusts(rng.standard_normal(gust0.shape), sigma)
    noise = NoiseParams(
        mean_x_mps=wind[:, 0].copy(), mean_y_mps=wind[:, 1].copy(), sigma_xy_mps=sigma,
        sigma_psi_radps=np.full(n, air.sigma_psi_radps),
        sigma_phi_radps=np.full(n, air.sigma_phi_radps),
        # Taylor's frozen field, flown through at the formation's cruise airspeed.
        tau_s=np.full(n, air.length_uv_m / f.speed_mps),
        step_s=np.full(n, sc.model.dt_s),
        rho=np.full(n, turbulence.shared_fraction(mean_separation_m(sc), air.length_uv_m)),
        gust0=gust0,
    )
    dtype = np.dtype(sc.model.dtype)
    return EpisodeSetup(state.astype(dtype), target, obstacle.astype(float), noise, heading)


class SitlEpisode(NamedTuple):
    """One SITL flight's episode, derived once by :func:`sitl_episode` and handed to every
    process of the run (``RunConfig.episode``), so none re-derives it from the seed."""

    setup: EpisodeSetup
    """a batch of one"""
    noise_rng_state: Mapping[str, Any]
    """the generator's state after sampling: each vehicle draws the swarm's noise from here
    (the env's RNG order contract, above), steps the whole swarm's field and keeps its own
    row"""


def sitl_episode(sc: Scenario, seed: int) -> SitlEpisode:
    """The episode a SITL flight with ``seed`` flies: the env's first episode for that seed."""
    rng = np.random.default_rng(seed)
    setup = sample_episode(rng, sc, 1)
    return SitlEpisode(setup, rng.bit_generator.state)


def episode_to_dict(ep: SitlEpisode) -> dict[str, Any]:
    """A JSON-ready mapping of an episode (floats round-trip exactly through JSON)."""
    s = ep.setup
    return {"state": s.state.tolist(), "dtype": str(s.state.dtype), "target": s.target.tolist(),
            "obstacle": s.obstacle.tolist(), "noise": {k: v.tolist()
                                                         for k, v in s.noise._asdict().items()},
            "ref_heading_rad": s.ref_heading_rad.tolist(), "noise_rng_state": ep.noise_rng_state}


def episode_from_dict(data: dict[str, Any]) -> SitlEpisode:
    """Inverse of :func:`episode_to_dict`."""
    noise = NoiseParams(**{k: np.asarray(v, dtype=float) for k, v in data["noise"].items()})
    setup = EpisodeSetup(np.asarray(data["state"], dtype=np.dtype(data["dtype"])),
                         np.asarray(data["target"], dtype=float),
                         np.asarray(data["obstacle"], dtype=float), noise,
                         np.asarray(data["ref_heading_rad"], dtype=float))
    return SitlEpisode(setup, data["noise_rng_state"])


def noise_generator(ep: SitlEpisode) -> np.random.Generator:
    """A generator positioned where the env's is after sampling ``ep``."""
    rng = np.random.default_rng()
    rng.bit_generator.state = ep.noise_rng_state
    return rng


def firmware_params(sc: Scenario) -> FirmwareParams:
    """The firmware parameters that a scenario implies (limits, range, decision step)."""
    m = sc.model
    return FirmwareParams.for_swarm(
        limits=m.limits, d_com_m=sc.comm.d_com_m, dt_s=m.dt_s,
        v_cruise_mps=sc.formation.speed_mps, substep_s=m.dt_s / m.substeps)
