"""The autopilot's roll response, identified online from what it reports.

An adapter's lead and gain are written for the autopilot's time constants (ArduPlane
``RLL2SRV_TCONST``, PX4's rate-controller gains); an autopilot tuned otherwise answers more
slowly or faster than the adapter assumes, and the kinematic model the leader predicts the
follower by, which the firmware's command comes from, is then flown late (or early). A
roll response twice as slow as assumed made the formation's heading loop oscillate with a
growing amplitude until a link broke.

So each adapter does not trust its constants but measures the response they stand for,
as a self-tuning regulator does (Astrom & Wittenmark, *Adaptive Control*, ch. 2-3: recursive
least squares with exponential forgetting, a dead zone where the signal is too small to
learn from, estimates projected into a known region, and the control computed from the
estimate, certainty equivalence). Over one setpoint hold ``T`` the roll rate answers the
input ``u`` the adapter gave for that hold as a first-order lag::

    w[k+1] = a w[k] + b u[k]

``a = exp(-T / lag_s)`` is how much of the old rate is left after the hold and
``b / (1 - a)`` the rate it settles at per unit of input:

* ArduPlane: ``u`` is the roll error the target left, ``roll_cmd - phi`` (its middle over
  the hold). ``AP_RollController`` (``libraries/APM_Control/AP_RollController.cpp``) demands
  the rate ``error / TCONST`` and its rate loop flies it with a lag, so
  ``b / (1 - a) = 1 / RLL2SRV_TCONST`` and ``lag_s`` is the rate loop's.
* PX4: ``u`` is the body roll rate sent. The rate controller
  (``src/modules/fw_rate_control/FixedwingRateControl.cpp``: feed-forward ``FW_RR_FF`` plus
  PI on the rate error, scaled by airspeed) settles at ``b / (1 - a)`` of it (1 when its
  feed-forward matches the airframe) with the lag its gains give.

The prior is the adapter's constants (``AdapterConfig``); the estimate starts there and
moves only on holds of the nominal period where the input or the rate changed enough to
say something (the dead zone), and stays within ``GAIN_RANGE`` of the prior's settled
gain and within ``A_MIN..A_MAX``.
"""

from __future__ import annotations

import math

import numpy as np

FORGET = 0.99
"""per hold (0.1 s): the estimate remembers about the last 10 s"""
GAIN_RANGE = 4.0
"""the settled gain stays within this factor of the prior's, either way"""
A_MIN, A_MAX = 0.01, 0.97
"""a lag between about 0.02 s and 3 s at a 0.1 s hold"""
MIN_INPUT = 0.02
"""dead zone: |u| (rad or rad/s) or |w[k+1] - w[k]| (rad/s) below this teaches nothing"""
PRIOR_HOLDS = 5.0
TYPICAL_INPUT = 0.1
"""rad or rad/s: the size of a roll error or rate in a formation manoeuvre"""
MAX_TRACE = 2.0 / (PRIOR_HOLDS * TYPICAL_INPUT ** 2)
"""the covariance's trace is kept below this, so a long quiet spell cannot wind it up"""


class RollResponse:
    """Recursive least-squares estimate of ``w[k+1] = a w[k] + b u[k]`` (module doc)."""

    def __init__(self, a0: float, b0: float) -> None:
        if not (A_MIN <= a0 <= A_MAX and b0 > 0 and math.isfinite(b0)):
            raise ValueError(f"roll response prior must have a in [{A_MIN}, {A_MAX}] and "
                             f"b > 0, got a={a0}, b={b0}")
        self.theta = np.array([a0, b0])
        self.gain0 = b0 / (1 - a0)
        # the prior counts as much as PRIOR_HOLDS holds of a typical input
        self.cov = np.eye(2) / (PRIOR_HOLDS * TYPICAL_INPUT ** 2)
        self.updates = 0
        """holds the estimate learned from"""

    @property
    def a(self) -> float:
        """The rate left after one hold."""
        return float(self.theta[0])

    @property
    def b(self) -> float:
        """The rate per unit of input after one hold."""
        return float(self.theta[1])

    @property
    def gain(self) -> float:
        """The settled rate per unit of input, ``b / (1 - a)``."""
        return self.b / (1 - self.a)

    def update(self, w0_radps: float, u: float, w1_radps: float,
               excitation: float | None = None) -> None:
        """Learn from one hold: rate ``w0`` at its start, input ``u``, rate ``w1`` at its
        end (module doc); holds in the dead zone (``excitation``, by default the larger of
        ``|u|`` and ``|w1 - w0|``, below ``MIN_INPUT``) are skipped."""
        if not all(math.isfinite(v) for v in (w0_radps, u, w1_radps)):
            return
        if excitation is None:
            excitation = max(abs(u), abs(w1_radps - w0_radps))
        if abs(excitation) < MIN_INPUT:
            return
        phi = np.array([w0_radps, u])
        p_phi = self.cov @ phi
        k = p_phi / (FORGET + phi @ p_phi)
        self.theta = self.theta + k * (w1_radps - phi @ self.theta)
        self.cov = (self.cov - np.outer(k, p_phi)) / FORGET
        trace = float(np.trace(self.cov))
        if trace > MAX_TRACE:
            self.cov *= MAX_TRACE / trace
        # projection into the known region: the lag, then the settled gain
        a = min(max(self.a, A_MIN), A_MAX)
        gain = min(max(self.b / (1 - a), self.gain0 / GAIN_RANGE), self.gain0 * GAIN_RANGE)
        self.theta = np.array([a, gain * (1 - a)])
        self.updates += 1

    def lag_s(self, hold_s: float) -> float:
        """The first-order lag (s) of the estimate for holds of ``hold_s``."""
        return -hold_s / math.log(self.a)
