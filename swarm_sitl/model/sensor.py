"""Sensor noise: what the leader's view sees of the followers, apart from the air they fly.

The air (:mod:`swarm_sitl.model.turbulence`) moves the UAVs; sensor noise moves nothing. It
is the error of the states each follower reports up the radio: every decision step, each
follower's reported position (east and north), heading and airspeed carry independent
zero-mean Gaussian errors of the ``[sensor]`` section's standard deviations, drawn afresh
each step (white at the 0.5 s decision step, as a GNSS fix and an attitude estimate are at
that rate to a first approximation). The true state still flies: the airframe, the
follower's own loops and the world's rules never see the error; only the leader's view does.

RNG contract (the env and the SITL followers both rely on it): a stream of its own,
``generator(seed)``, so it never shifts the air's or the radio's draws; once per decision
step, after that step's physics and only when some standard deviation is above 0,
``errors(rng, n)`` draws ``(n, 5, 4)`` standard normals, a row per follower. The env takes
every env's rows; a SITL follower draws the same array for its one episode and keeps its
own row. A scenario without sensor noise draws nothing and flies exactly as before.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from follower_firmware.swarm import NUM_UAVS, wrap_angle
from swarm_sitl.model.config_domains import ConfigError

SENSOR_STREAM = 0x5E4503
"""the second word of the sensor stream's seed, ``default_rng([seed, SENSOR_STREAM])``"""
ERROR_DIM = 4
"""per follower and step: east, north, heading, airspeed"""


@dataclass(frozen=True)
class SensorConfig:
    """The ``[sensor]`` section: the standard deviations of the followers' reported states
    (0 everywhere by default: the leader hears the true states)."""

    pos_sigma_m: float = 0.0
    """position error, each of east and north"""
    heading_sigma_rad: float = 0.0
    """heading error"""
    speed_sigma_mps: float = 0.0
    """airspeed error"""

    def __post_init__(self) -> None:
        for name in ("pos_sigma_m", "heading_sigma_rad", "speed_sigma_mps"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"sensor.{name}: must be >= 0, got {getattr(self, name)}")

    @property
    def enabled(self) -> bool:
        """Whether any report carries an error (and the stream is drawn at all)."""
        return max(self.pos_sigma_m, self.heading_sigma_rad, self.speed_sigma_mps) > 0


def generator(seed: int | None) -> np.random.Generator:
    """The sensor stream of the episode(s) reset with ``seed``."""
    return np.random.default_rng(None if seed is None else [seed, SENSOR_STREAM])


def errors(rng: np.random.Generator, num_envs: int) -> np.ndarray:
    """One decision step's standard normals ``(num_envs, 5, 4)``, a row per follower."""
    z: np.ndarray = rng.standard_normal((num_envs, NUM_UAVS - 1, ERROR_DIM))
    return z


def measured(state: np.ndarray, z: np.ndarray, cfg: SensorConfig) -> np.ndarray:
    """The states ``(..., 6)`` as reported, from the true ones and standard normals
    ``z`` ``(..., 4)`` (pure: a new array; the heading wrapped to ``[-pi, pi)``)."""
    out = np.array(state, copy=True)
    dtype = out.dtype.type
    out[..., 0] += dtype(cfg.pos_sigma_m) * z[..., 0]
    out[..., 1] += dtype(cfg.pos_sigma_m) * z[..., 1]
    out[..., 2] = wrap_angle(out[..., 2] + dtype(cfg.heading_sigma_rad) * z[..., 2])
    out[..., 4] += dtype(cfg.speed_sigma_mps) * z[..., 3]
    return out


class FollowerSensor:
    """One SITL follower's sensors: every decision step it draws the whole swarm's errors
    (so the stream stays the env's) and measures its own state with its row."""

    def __init__(self, cfg: SensorConfig, seed: int, node: int) -> None:
        if not 1 <= node < NUM_UAVS:
            raise ValueError(f"a follower's node index is 1..{NUM_UAVS - 1}, got {node}")
        self.cfg = cfg
        self.rng = generator(seed)
        self.node = node
        self._z = np.zeros(ERROR_DIM)

    def draw(self) -> None:
        """This decision step's errors (drawn only when the section asks for any)."""
        if self.cfg.enabled:
            self._z = errors(self.rng, 1)[0, self.node - 1]

    def measure(self, state: np.ndarray) -> np.ndarray:
        """The true state ``(6,)`` as this step's report carries it."""
        return measured(state, self._z, self.cfg)
