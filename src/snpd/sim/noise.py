"""Counter-based random numbers: the i-th number of a stream is a pure function of (key, i).

The camera model draws its noise and its frame drops here rather than from a sequential generator,
so that a run's measurements depend on nothing but its key and the frame number: not on the batch
it is in, nor on the order runs are computed in; and numpy (on arrays) and the compiled batch engine
(on scalars, :mod:`snpd.sim.compiled`) compute the very same numbers with the same functions.

The generator is SplitMix64 (Steele, Lea and Flood, 2014; the 64-bit finaliser of Stafford's
"Mix13"): output ``i`` of the stream seeded with ``key`` is ``mix64(key + (i + 1) * gamma)``. It
passes BigCrush and is the seeding generator of several libraries; its outputs become doubles in
(0, 1) from their top 53 bits, and standard normals by inverting the normal distribution function
(Acklam's rational approximation, relative error below 1.2e-9, i.e. far under any noise level
simulated here; a test checks it against ``math.erfc``).
Keys come from each run's ``numpy.random.Generator``, so a run stays reproducible from its seed.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

from snpd.elementwise import select

__all__ = ["mix64", "uniform", "normal_quantile", "normal", "key_from", "seed_key"]

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ONE = np.uint64(1)
_ULP53 = 2.0 ** -53


def mix64(z: Any) -> Any:
    """SplitMix64's output function on uint64 values (wrapping arithmetic)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def uniform(key: Any, i: Any) -> Any:
    """Number ``i`` of stream ``key`` as a double in (0, 1), the centre of one of 2^53 equal cells
    (uint64 ``key`` and ``i``; numpy arrays must be arrays, not numpy scalars, whose wrap-around
    numpy warns about)."""
    return ((mix64(key + (i + _ONE) * _GAMMA) >> _S11) + 0.5) * _ULP53


# P. J. Acklam's approximation of the inverse normal distribution function (2003)
_A = (-3.969683028665376e01, 2.209460984245205e02, -2.759285104469687e02, 1.383577518672690e02,
      -3.066479806614716e01, 2.506628277459239e00)
_B = (-5.447609879822406e01, 1.615858368580409e02, -1.556989798598866e02, 6.680131188771972e01,
      -1.328068155288572e01)
_C = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e00, -2.549732539343734e00,
      4.374664141464968e00, 2.938163982698783e00)
_D = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e00, 3.754408661907416e00)
P_LOW = 0.02425  # below P_LOW (and above 1 - P_LOW) the tail formula applies


def quantile_central(u: Any) -> Any:
    """The approximation for ``P_LOW <= u <= 1 - P_LOW``."""
    q = u - 0.5
    r = q * q
    num = (((((_A[0] * r + _A[1]) * r + _A[2]) * r + _A[3]) * r + _A[4]) * r + _A[5]) * q
    return num / (((((_B[0] * r + _B[1]) * r + _B[2]) * r + _B[3]) * r + _B[4]) * r + 1.0)


def quantile_tail(u: Any) -> Any:
    """The approximation in both tails (``u < P_LOW`` or ``u > 1 - P_LOW``)."""
    low = u < 0.5
    q = np.sqrt(-2.0 * np.log(np.minimum(u, 1.0 - u)))
    x = (((((_C[0] * q + _C[1]) * q + _C[2]) * q + _C[3]) * q + _C[4]) * q + _C[5]) / (
        (((_D[0] * q + _D[1]) * q + _D[2]) * q + _D[3]) * q + 1.0)
    return select(low, x, -x)


def normal_quantile(u: Any) -> Any:
    """Standard normal quantile of ``u`` in (0, 1)."""
    return select(np.abs(u - 0.5) <= 0.5 - P_LOW, quantile_central(u), quantile_tail(u))


def normal(key: Any, i: Any) -> Any:
    """A standard normal from number ``i`` of stream ``key``."""
    return normal_quantile(uniform(key, i))


def key_from(rng: np.random.Generator) -> np.uint64:
    """A stream key drawn from a generator (so a seed still fixes everything)."""
    return rng.integers(0, np.iinfo(np.uint64).max, dtype=np.uint64, endpoint=True)


@functools.lru_cache(maxsize=1 << 16)
def seed_key(seed: int) -> np.uint64:
    """``key_from(numpy.random.default_rng(seed))``, remembered: the points of a sweep share their
    seeds, and a generator takes 10 us to make (0.1 s of a 10,000-run sweep, measured)."""
    return key_from(np.random.default_rng(seed))
