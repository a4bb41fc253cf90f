"""Vehicle backends: what physics a SITL vehicle process steps behind its firmware.

A backend owns one UAV's true state and advances it under the firmware's command
``(a_v_mps2, alpha_phi_radps2)``; the vehicle process knows only :class:`VehicleBackend`.
``kinematic`` is the env's model (``swarm_sitl.model.dynamics``); ``jsbsim`` hosts one JSBSim
``FGFDMExec`` (imported only when chosen, so the kinematic flights never load it).
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Protocol

import numpy as np

from follower_firmware.telemetry import AirData
from swarm_sitl.model.config import Scenario
from swarm_sitl.model.dynamics import ModelParams
from swarm_sitl.model.scenario import SitlEpisode

BACKENDS = ("kinematic", "jsbsim")
_MODULE_OF = {"kinematic": "swarm_sitl.backends.kinematic",
              "jsbsim": "swarm_sitl.backends.jsbsim_fdm"}


class BackendError(RuntimeError):
    """The simulated vehicle cannot go on (NaN or divergence in its physics)."""


class VehicleBackend(Protocol):
    """One UAV's physics as the vehicle process sees it."""

    params: ModelParams
    """the scenario's decision step, substeps and limits"""

    @property
    def truth(self) -> np.ndarray:
        """The planar state ``(x_m, y_m, psi_rad, phi_rad, speed_mps, w_radps)``."""
        ...

    @property
    def reported(self) -> np.ndarray:
        """The planar state ``(6,)`` as the firmware reports it to the leader: the truth on
        the kinematic model (whose speed is the commanded one); on JSBSim the truth with the
        surface loops' reference speed as its speed (``jsbsim_fdm.JsbsimBackend.reported``)."""
        ...

    @property
    def air_data(self) -> AirData | None:
        """Altitude, pitch, climb... as the airframe computes them; None for a planar model."""
        ...

    def draw(self) -> None:
        """Start a decision step (the kinematic backend draws its noise here)."""
        ...

    def advance(self, command: tuple[float, float], params: ModelParams) -> None:
        """Fly ``params.dt_s`` seconds under ``command`` (a_v_mps2, alpha_phi_radps2).

        Raises BackendError when the physics can no longer be trusted.
        """
        ...


def backend_module(name: str) -> ModuleType:
    """Import the module of backend ``name`` (ValueError if unknown).

    ModuleNotFoundError (jsbsim not installed) propagates for the caller to name the extra;
    the CLI calls this before launching so that a missing extra fails in one line.
    """
    if name not in _MODULE_OF:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    return importlib.import_module(_MODULE_OF[name])


def make_backend(name: str, sc: Scenario, episode: SitlEpisode, node: int) -> VehicleBackend:
    """The backend called ``name`` for UAV ``node``."""
    backend: VehicleBackend = backend_module(name).create(sc, episode, node)
    return backend
