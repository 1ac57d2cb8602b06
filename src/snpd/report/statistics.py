"""Statistics of repeated runs: Student-t quantiles, mean +- confidence intervals, and the Wilson
score interval of a fraction (how often runs fail).

Pure Python and numpy (no matplotlib), so the experiments and the tables can use it anywhere.
"""

from __future__ import annotations

import functools
import math
from statistics import NormalDist
from typing import Sequence

import numpy as np

__all__ = ["t_quantile", "mean_ci", "wilson_interval"]


def _t_central(t: float, dof: int) -> float:
    """P(|T| < t) for Student's t with an integer number of degrees of freedom
    (Abramowitz & Stegun 26.7.3 and 26.7.4: finite sums in cos(theta), theta = atan(t / sqrt(dof)))."""
    theta = math.atan(t / math.sqrt(dof))
    c2, s = math.cos(theta) ** 2, math.sin(theta)
    if dof % 2 == 1:
        term = math.cos(theta)
        total = term if dof > 1 else 0.0
        for k in range(3, dof - 1, 2):
            term *= c2 * (k - 1) / k
            total += term
        return 2.0 / math.pi * (theta + s * total)
    term, total = 1.0, 1.0
    for k in range(2, dof - 1, 2):
        term *= c2 * (k - 1) / k
        total += term
    return s * total


@functools.lru_cache(maxsize=1024)  # a sweep's aggregate asks for the same few quantiles hundreds of times
def t_quantile(p: float, dof: int) -> float:
    """Student t quantile for an integer number of degrees of freedom, by bisection on the exact
    distribution function (above 1000 degrees of freedom, the quantile at 1000)."""
    if not 0.5 <= p < 1:
        raise ValueError(f"p={p!r}: must be in [0.5, 1)")
    target = 2 * p - 1
    if dof > 1000:
        dof = 1000
    lo, hi = 0.0, 1.0
    while _t_central(hi, dof) < target:
        hi *= 2
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _t_central(mid, dof) < target else (lo, mid)
    return 0.5 * (lo + hi)


def mean_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[float | None, float | None]:
    """Mean and the half-width of its Student-t ``confidence`` interval (None without values; the
    half-width None with a single value)."""
    x = np.asarray(values, dtype=float)
    if not x.size:
        return None, None
    half = float(t_quantile(0.5 + confidence / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else None
    return float(x.mean()), half


def wilson_interval(k: int, n: int, confidence: float = 0.95) -> tuple[float | None, float | None]:
    """The Wilson score interval ``(low, high)`` of a fraction, ``k`` of ``n`` runs (Wilson 1927; the
    interval Brown, Cai and DasGupta 2001 recommend for small ``n``). Unlike a t-interval of the 0/1
    values it is not empty when every run agrees: 0 of 20 gives (0, 0.161). (None, None) without runs."""
    if n < 0 or not 0 <= k <= n:
        raise ValueError(f"k={k!r}, n={n!r}: need 0 <= k <= n")
    if n == 0:
        return None, None
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p, z2 = k / n, z * z / n
    centre = (p + z2 / 2) / (1 + z2)
    half = z / (1 + z2) * math.sqrt(p * (1 - p) / n + z2 / (4 * n))
    # exact ends where every run agrees (the formula's are off by rounding there)
    return (0.0 if k == 0 else max(0.0, centre - half)), (1.0 if k == n else min(1.0, centre + half))
