"""The radio model: what one air transmission suffers on its way, as pure seeded numpy.

One module serves both the SITL radio medium (``swarm_sitl.processes.medium.Medium``, one
packet at a time) and the training env (``leader_brain.learning.core``, batched over envs
and hops), so a policy meets in training the radio it meets in flight. Every function takes
its random numbers from a generator it is given; nothing here holds state between calls
except :class:`LinkStates`, the Gilbert-Elliott state of each directed link.

Effects, with the parameter names of ``[comm]`` (``swarm_sitl.model.config.CommConfig``):

* **Loss** per (transmission, receiver):

  * ``loss_model = "bernoulli"``: each is lost with ``loss_prob``, independently.
  * ``loss_model = "gilbert_elliott"``: each directed link (sender -> receiver) is in a good
    or a bad state, a two-state Markov chain in continuous *simulation* time with mean
    sojourns ``ge_good_mean_s`` and ``ge_bad_mean_s``; a packet is lost with
    ``ge_good_loss_prob`` or ``ge_bad_loss_prob`` by the state at its instant. Losses come
    in bursts: at the same mean loss, runs of losses are longer than Bernoulli's. The
    stationary mean loss is :func:`mean_loss_prob`. Because the chain runs on time, not on
    packet counts, sampling it more often (the SITL radio sees every overheard packet) or
    less often (the env, once per decision step) samples the same process.

* **Delay** per transmission: ``latency_s`` plus a jitter uniform in ``+-jitter_s`` (so the
  delay lies in ``[latency_s - jitter_s, latency_s + jitter_s]``; ``jitter_s <= latency_s``).
  Every receiver of one transmission hears it at the same instant (one air time); a relay
  is a new transmission with its own delay, so a state relayed over h hops arrives after
  the sum of h draws.

* **Duplication**: a delivered packet is delivered a second time with ``duplicate_prob``,
  one more delay draw after the first copy.

* **Reordering** is not a parameter of its own: it arises from the jitter (two packets sent
  less than ``2 * jitter_s`` apart may swap) and from duplicates (the late copy arrives after
  newer packets). The firmware and the leader keep the newest sample by its timestamp, so an
  older or repeated state or setpoint never replaces a newer one.

Timing of a decision step with delays (the lockstep clock and the env alike): the leader
decides at the decision instants ``t_k``; followers report their state :func:`report_lead_s`
before each (twice the longest one-hop delay, on the physics substep grid, so a state
relayed over two hops is in by the decision; 0 without delay, as before); the leader
decides on the newest state of each follower that has *arrived* by ``t_k`` and plans with
its age (``leader_brain.runtime.view.predict``: the state flown forward under the setpoints
it sent, each assumed to arrive :func:`expected_command_delay_s` after its decision, to that
far past ``t_k``, when the new setpoint takes effect, and placed relative to the leader at
that instant); a setpoint takes effect from the first physics substep boundary at or after
its arrival and its targets (speed and roll rate at the end of the period) are steered to
for one decision period after its arrival, then the follower levels its wings at the speed
held (``follower_firmware.setpoint``) until a newer one comes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LOSS_MODELS = ("bernoulli", "gilbert_elliott")


@dataclass(frozen=True)
class RadioParams:
    """The radio's parameters (``[comm]`` fields of the same names), checked by CommConfig."""

    loss_model: str = "bernoulli"
    loss_prob: float = 0.0
    ge_good_loss_prob: float = 0.0
    ge_bad_loss_prob: float = 1.0
    ge_good_mean_s: float = 10.0
    ge_bad_mean_s: float = 1.0
    latency_s: float = 0.0
    jitter_s: float = 0.0
    duplicate_prob: float = 0.0

    @property
    def delayed(self) -> bool:
        """Whether packets take simulation time (else they arrive at the instant sent)."""
        return self.latency_s > 0 or self.jitter_s > 0

    @property
    def lossy(self) -> bool:
        """Whether any packet can be lost."""
        if self.loss_model == "bernoulli":
            return self.loss_prob > 0
        return self.ge_good_loss_prob > 0 or self.ge_bad_loss_prob > 0

    @property
    def max_delay_s(self) -> float:
        """The longest one transmission can take."""
        return self.latency_s + self.jitter_s


def report_lead_s(p: RadioParams, dt_s: float, substeps: int) -> float:
    """How long before each decision the followers report: ``2 * max_delay_s`` rounded up
    to the substep grid, at most one substep short of a decision step; 0 without delay."""
    if not p.delayed:
        return 0.0
    h = dt_s / substeps
    return min(substeps - 1, int(np.ceil(2.0 * p.max_delay_s / h - 1e-9))) * h


MEAN_HOPS = 1.5
"""a setpoint's typical hop count in the default formation (followers 1, 3, 5 one hop from
the leader, 2 and 4 two): what the leader assumes for its delay"""


def expected_command_delay_s(p: RadioParams) -> float:
    """The leader's estimate of a setpoint's delay to its follower: ``MEAN_HOPS`` latencies."""
    return MEAN_HOPS * p.latency_s


def mean_loss_prob(p: RadioParams) -> float:
    """The long-run fraction of packets lost on one link."""
    if p.loss_model == "bernoulli":
        return p.loss_prob
    bad = p.ge_bad_mean_s / (p.ge_good_mean_s + p.ge_bad_mean_s)
    return (1.0 - bad) * p.ge_good_loss_prob + bad * p.ge_bad_loss_prob


def delays_s(rng: np.random.Generator, shape: tuple[int, ...], p: RadioParams) -> np.ndarray:
    """Transmission delays ``shape`` in seconds: ``latency_s`` plus uniform ``+-jitter_s``."""
    if p.jitter_s <= 0:
        return np.full(shape, p.latency_s)
    out: np.ndarray = p.latency_s + rng.uniform(-p.jitter_s, p.jitter_s, shape)
    return out


def duplicated(rng: np.random.Generator, shape: tuple[int, ...], p: RadioParams) -> np.ndarray:
    """Which delivered packets ``shape`` are delivered a second time."""
    if p.duplicate_prob <= 0:
        return np.zeros(shape, dtype=bool)
    out: np.ndarray = rng.random(shape) < p.duplicate_prob
    return out


def ge_advance(rng: np.random.Generator, bad: np.ndarray, elapsed_s: np.ndarray,
               p: RadioParams) -> np.ndarray:
    """Gilbert-Elliott link states after ``elapsed_s`` (broadcast with ``bad``).

    The exact transition of the continuous-time chain: with rates ``a = 1 / ge_good_mean_s``
    (good to bad) and ``b = 1 / ge_bad_mean_s``, the probability of being bad after ``t`` is
    ``pi + (s - pi) exp(-(a + b) t)``, ``pi = a / (a + b)``, ``s`` = 1 if bad now.
    """
    a, b = 1.0 / p.ge_good_mean_s, 1.0 / p.ge_bad_mean_s
    pi = a / (a + b)
    now = np.asarray(bad, dtype=float)
    p_bad = pi + (now - pi) * np.exp(-(a + b) * np.maximum(np.asarray(elapsed_s), 0.0))
    out: np.ndarray = rng.random(p_bad.shape) < p_bad
    return out


def ge_stationary(rng: np.random.Generator, shape: tuple[int, ...], p: RadioParams) -> np.ndarray:
    """Link states drawn from the chain's stationary distribution (a fresh start)."""
    pi = p.ge_bad_mean_s / (p.ge_good_mean_s + p.ge_bad_mean_s)
    out: np.ndarray = rng.random(shape) < pi
    return out


def lost(rng: np.random.Generator, bad: np.ndarray | None, shape: tuple[int, ...],
         p: RadioParams) -> np.ndarray:
    """Which packets ``shape`` are lost; ``bad`` is their links' state (Gilbert-Elliott)."""
    if not p.lossy:
        return np.zeros(shape, dtype=bool)
    if p.loss_model == "bernoulli":
        prob: np.ndarray | float = p.loss_prob
    else:
        if bad is None:
            raise ValueError("the gilbert_elliott loss model needs the links' states")
        prob = np.where(bad, p.ge_bad_loss_prob, p.ge_good_loss_prob)
    out: np.ndarray = rng.random(shape) < prob
    return out


class LinkStates:
    """The Gilbert-Elliott state of every directed link of ``(..., n, n)`` links.

    :meth:`at` advances the links asked about to time ``now_s`` (each by the time since it
    was last asked) and returns their states; links never asked start from the stationary
    distribution. Under the Bernoulli model it holds nothing and returns None.
    """

    def __init__(self, p: RadioParams, shape: tuple[int, ...]) -> None:
        self.p = p
        self.shape = shape
        self.bad = np.zeros(shape, dtype=bool)
        self.time_s = np.full(shape, -np.inf)

    @property
    def active(self) -> bool:
        """Whether the links have a state at all."""
        return self.p.loss_model == "gilbert_elliott"

    def restart(self, index: np.ndarray | slice | tuple[int, ...]) -> None:
        """Forget the selected links' history (a new episode)."""
        self.time_s[index] = -np.inf

    def at(self, rng: np.random.Generator, index: tuple[np.ndarray | int, ...] | slice,
           now_s: np.ndarray | float) -> np.ndarray | None:
        """States of the links ``index`` at ``now_s`` (advanced there); None if Bernoulli."""
        if not self.active:
            return None
        last = self.time_s[index]
        fresh = np.isinf(last)
        elapsed = np.where(fresh, 0.0, np.asarray(now_s) - np.where(fresh, 0.0, last))
        state = ge_advance(rng, self.bad[index], elapsed, self.p)
        if np.any(fresh):
            state = np.where(fresh, ge_stationary(rng, np.shape(fresh), self.p), state)
        self.bad[index] = state
        self.time_s[index] = now_s
        return state
