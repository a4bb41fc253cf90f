"""The world's steady wind, as a vehicle reports it to its ground station (WIND)."""

from __future__ import annotations

from swarm_sitl.model.scenario import SitlEpisode


def steady_wind_xy_mps(episode: SitlEpisode) -> tuple[float, float]:
    """The episode's steady wind (x east, y north, m/s): the mean of its drift noise, the
    same for all six vehicles (the noise varies about it each step)."""
    noise = episode.setup.noise
    return float(noise.mean_x_mps[0]), float(noise.mean_y_mps[0])
