"""Two pilots over the same episodes: the exact McNemar test, Holm's step-down over a
family of such tests, and the smallest difference the test can find (its power).

Two pilots flown with the same seed fly the same episodes (episode ``k`` has the same
start, target and noise for both), so their outcomes pair up. Only the discordant
episodes say anything about a difference: ``b`` where the pilot succeeds and the
reference fails, ``c`` the other way round. With no difference each discordant episode
goes either way with probability 1/2, so the exact McNemar test is the two-sided binomial
test of ``b`` out of ``b + c`` at p = 1/2. Everything here is exact: the p-values are sums
of integer binomial coefficients, the power sums binomial probabilities (log space)
over every possible count; no normal approximation, no scipy.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from functools import lru_cache

import numpy as np

ALPHA = 0.05
"""the family-wise error rate the verdicts hold"""
POWER = 0.8
"""the power a minimum detectable effect is defined at"""


def binom_cdf_half(k: int, n: int) -> float:
    """``P(X <= k)`` for ``X ~ Binomial(n, 1/2)``, exact (integer sum, one rounding)."""
    if n < 0:
        raise ValueError(f"need n >= 0, got {n}")
    if k < 0:
        return 0.0
    if k >= n:
        return 1.0
    # int / int rounds once and correctly however large 2**n is
    tail: float = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return tail


def mcnemar_exact(b: int, c: int) -> float:
    """The two-sided exact McNemar p-value of ``b`` against ``c`` discordant pairs:
    ``min(1, 2 P(X <= min(b, c)))`` with ``X ~ Binomial(b + c, 1/2)``; 1 with none."""
    if b < 0 or c < 0:
        raise ValueError(f"discordant counts must be >= 0, got {b}, {c}")
    if b + c == 0:
        return 1.0
    return min(1.0, 2.0 * binom_cdf_half(min(b, c), b + c))


def discordant(pilot: Sequence[int], reference: Sequence[int]) -> tuple[int, int]:
    """``(b, c)`` of two aligned success vectors: the episodes only the pilot succeeds in,
    and those only the reference succeeds in."""
    if len(pilot) != len(reference):
        raise ValueError(f"the pilots flew {len(pilot)} and {len(reference)} episodes; "
                         "a paired test needs the same episodes")
    b = sum(1 for p, r in zip(pilot, reference, strict=True) if p and not r)
    c = sum(1 for p, r in zip(pilot, reference, strict=True) if r and not p)
    return b, c


def holm(p_values: Sequence[float]) -> list[float]:
    """Holm–Bonferroni adjusted p-values, in the given order: the i-th smallest (from 0)
    times ``m - i``, kept non-decreasing and at most 1. Rejecting where the adjusted
    value is <= alpha holds the family-wise error rate at alpha."""
    m = len(p_values)
    adjusted = [1.0] * m
    running = 0.0
    for rank, i in enumerate(sorted(range(m), key=lambda j: p_values[j])):
        running = max(running, min(1.0, (m - rank) * p_values[i]))
        adjusted[i] = running
    return adjusted


@lru_cache(maxsize=4096)
def critical_count(d: int, alpha: float) -> int:
    """The smallest count ``c`` of one side among ``d`` discordant pairs that the exact
    test rejects at ``alpha`` (``d + 1`` when even ``c = d`` is not rejected)."""
    # 2 P(X <= d - c) <= alpha, searched from the far tail inwards (term by term)
    term, below = 1, 0
    for k in range((d + 1) // 2):  # k = d - c < d / 2: c on the majority side
        below += term
        if 2 * below / 2**d > alpha:
            return d - k + 1
        term = term * (d - k) // (k + 1)
    return d - (d + 1) // 2 + 1


def _xlogy(x: np.ndarray, y: float) -> np.ndarray:
    """``x log y`` with ``0 log 0 = 0``."""
    with np.errstate(divide="ignore"):
        return np.where(x == 0, 0.0, x * math.log(y) if y > 0 else -np.inf)


def mcnemar_power(n: int, discordance: float, effect: float, alpha: float) -> float:
    """Exact power of the two-sided exact McNemar test at ``alpha`` over ``n`` paired
    episodes, a fraction ``discordance`` of them discordant, when the success rates
    differ by ``effect`` (0 < effect <= discordance): the probability that it rejects
    in the effect's direction,
    ``sum_d P(D = d) P(C >= critical_count(d) | d)`` with ``D ~ Binomial(n, discordance)``
    and ``C | d ~ Binomial(d, (1 + effect / discordance) / 2)``."""
    if not 0.0 < effect <= discordance <= 1.0:
        raise ValueError(f"need 0 < effect <= discordance <= 1, got {effect}, {discordance}")
    share = min(1.0, 0.5 * (1.0 + effect / discordance))
    log_fact = np.concatenate([[0.0], np.cumsum(np.log(np.arange(1, n + 1)))])
    d = np.arange(n + 1)
    p_d = np.exp(log_fact[n] - log_fact[d] - log_fact[n - d] + _xlogy(d, discordance)
                 + _xlogy(n - d, 1.0 - discordance))
    rows = np.flatnonzero(p_d > 1e-300)  # the rest adds nothing a float can hold
    d_rows = d[rows][:, None]
    c = np.arange(int(d_rows.max()) + 1)[None, :]
    rest = np.maximum(d_rows - c, 0)  # c > d is no count; masked below
    log_c = (log_fact[d_rows] - log_fact[c] - log_fact[rest] + _xlogy(c, share)
             + _xlogy(rest, 1.0 - share))
    crit = np.array([critical_count(int(k), alpha) for k in d[rows]])[:, None]
    tail = np.where((c <= d_rows) & (c >= crit), np.exp(log_c), 0.0).sum(axis=1)
    return float(min(1.0, (p_d[rows] * tail).sum()))


def minimum_detectable_effect(n: int, discordance: float, alpha: float,
                              power: float = POWER) -> float | None:
    """The smallest difference in success rate (a fraction, either direction) that the
    exact McNemar test at ``alpha`` finds with probability >= ``power`` over ``n`` paired
    episodes whose discordant fraction is ``discordance`` (the observed one). A difference
    ``delta`` needs at least ``delta`` of the episodes discordant (all of them one way), so
    the fraction used is ``max(discordance, delta)``. None when no difference can be found
    (too few episodes for ``alpha``). Power grows with the difference, so a bisection
    finds it (to 1e-4)."""
    if n < 1 or not 0.0 <= discordance <= 1.0:
        raise ValueError(f"need n >= 1 and 0 <= discordance <= 1, got {n}, {discordance}")

    def strong_enough(delta: float) -> bool:
        return mcnemar_power(n, max(discordance, delta), delta, alpha) >= power

    if not strong_enough(1.0):
        return None
    lo, hi = 0.0, 1.0
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if strong_enough(mid) else (mid, hi)
    return hi
