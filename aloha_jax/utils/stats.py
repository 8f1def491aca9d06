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


def paired_difference_interval(a, b, z: float = 1.959963984540054) -> tuple[float, float, float]:
    """(d, lo, hi): the difference of two rates measured on the same units, mean(a) - mean(b)
    for outcomes a, b [n] (0/1, unit i of a paired with unit i of b), with Newcombe's interval
    for paired data (1998, Stat. Med. 17:2635, method 10: the two Wilson intervals combined with
    the pairs' correlation phi, corrected towards 0 by n/2 as he gives it). With phi = 0 it is
    `difference_interval`; positively correlated pairs (the same episodes under two decoders)
    give a narrower interval."""
    a, b = np.asarray(a) > 0.5, np.asarray(b) > 0.5
    if a.shape != b.shape or a.ndim != 1 or len(a) == 0:
        raise ValueError(f"paired outcomes must be two equal-length 1-D arrays, got shapes {a.shape} and {b.shape}")
    n = len(a)
    both, only_a, only_b = int(np.sum(a & b)), int(np.sum(a & ~b)), int(np.sum(~a & b))
    neither = n - both - only_a - only_b
    p1, p2 = (both + only_a) / n, (both + only_b) / n
    (l1, u1), (l2, u2) = wilson_interval(both + only_a, n, z), wilson_interval(both + only_b, n, z)
    margins = (both + only_a) * (only_b + neither) * (both + only_b) * (only_a + neither)
    cross = both * neither - only_a * only_b
    cross = cross - n / 2 if cross > n / 2 else (cross if cross < 0 else 0.0)
    phi = cross / math.sqrt(margins) if margins else 0.0
    d = p1 - p2
    lo = d - math.sqrt(max((p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2, 0.0))
    hi = d + math.sqrt(max((u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2, 0.0))
    return d, max(lo, -1.0), min(hi, 1.0)


def paired_mean_interval(a, b, z: float = 1.96) -> tuple[float, float, float]:
    """(d, lo, hi): mean(a - b) of a metric measured on the same units [n], with the normal
    interval of the paired differences (n in the hundreds)."""
    diff = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    if diff.ndim != 1 or len(diff) < 2:
        raise ValueError(f"paired metrics must be two equal-length 1-D arrays of >= 2 units, got {diff.shape}")
    d = float(diff.mean())
    half = float(z * diff.std(ddof=1) / math.sqrt(len(diff)))
    return d, d - half, d + half
