"""Small statistics helpers for reporting rates with confidence intervals."""

from __future__ import annotations

import math

import numpy as np


def wilson_interval(successes: int, trials: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """Wilson score interval for a binomial proportion (95% by default).

    Well behaved at 0 and at `trials` successes, unlike the normal approximation.
    """
    if trials <= 0:
        raise ValueError(f"trials must be positive, got {trials}")
    if not 0 <= successes <= trials:
        raise ValueError(f"successes must be in [0, {trials}], got {successes}")
    p = successes / trials
    denom = 1.0 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # The interval always holds p; at 0 or all successes the bound equals it exactly (rounding
    # would otherwise leave e.g. 5.6e-17 above a rate of 0).
    return min(p, max(0.0, centre - half)), max(p, min(1.0, centre + half))


def mean_interval(values: np.ndarray, z: float = 1.96) -> tuple[float, float, float]:
    """(mean, lo, hi): the mean of `values` [n] with a normal-approximation 95% interval (n is in
    the hundreds or thousands), clipped to the range of the values, so that the interval of a
    bounded metric (coverage in [0, 1]) stays inside its bounds. n = 1: (value, nan, nan)."""
    values = np.asarray(values)
    m = float(np.mean(values))
    if len(values) < 2:
        return m, float("nan"), float("nan")
    half = float(z * np.std(values, ddof=1) / np.sqrt(len(values)))
    return m, max(m - half, float(np.min(values))), min(m + half, float(np.max(values)))


def difference_interval(s1: int, n1: int, s2: int, n2: int, z: float = 1.959963984540054) -> tuple[float, float, float]:
    """(d, lo, hi): the difference of two independent rates s1/n1 - s2/n2 with Newcombe's hybrid
    score interval (his method 10, built from the two Wilson intervals), 95% by default. Two
    cells differ where the interval excludes 0."""
    p1, p2 = s1 / n1, s2 / n2
    (l1, u1), (l2, u2) = wilson_interval(s1, n1, z), wilson_interval(s2, n2, z)
    d = p1 - p2
    return d, d - math.hypot(p1 - l1, u2 - p2), d + math.hypot(u1 - p1, p2 - l2)
