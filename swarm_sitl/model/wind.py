"""The world's steady wind, as a vehicle reports it to its ground station (WIND)."""

from __future__ import annotations

from swarm_sitl.model.scenario import SitlEpisode


def steady_wind_xy_mps(episode: SitlEpisode) -> tuple[float, float]:
    """The episode's steady wind (x east, y north, m/s), the same for all six vehicles: the
    mean the turbulence (``swarm_sitl.model.turbulence``) gusts about."""
    noise = episode.setup.noise
    return float(noise.mean_x_mps[0]), float(noise.mean_y_mps[0])
