"""Counter-based random numbers: the i-th number of a stream is a pure function of (key, i).

The camera model draws its noise and its frame drops here rather than from a sequential generator,
so that a run's measurements depend on nothing but its key and the frame number: not on the batch
it is in, nor on the order runs are computed in; and numpy (on arrays) and the compiled batch engine
(on scalars, :mod:`snpd.sim.compiled`) compute the very same numbers with the same functions.

The generator is SplitMix64 (Steele, Lea and Flood, 2014; the 64-bit finaliser of Stafford's
"Mix13"): output ``i`` of the stream seeded with ``key`` is ``mix64(key + (i + 1) * gamma)``. It
passes BigCrush and is the seeding generator of several libraries; its outputs become doubles in
(0, 1] from their top 53 bits, and standard normals in pairs by the Box-Muller transform.
Keys come from each run's ``numpy.random.Generator``, so a run stays reproducible from its seed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["mix64", "uniform", "normal_pair", "key_from"]

_GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_ONE = np.uint64(1)
_TWO = np.uint64(2)
_ULP53 = 2.0 ** -53
_TWO_PI = 2.0 * np.pi


def mix64(z: Any) -> Any:
    """SplitMix64's output function on uint64 values (wrapping arithmetic)."""
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


def uniform(key: Any, i: Any) -> Any:
    """Number ``i`` of stream ``key`` as a double in (0, 1] (uint64 ``key`` and ``i``; numpy arrays
    must be arrays, not numpy scalars, whose wrap-around numpy warns about)."""
    return ((mix64(key + (i + _ONE) * _GAMMA) >> _S11) + _ONE) * _ULP53


def normal_pair(key: Any, i: Any) -> tuple[Any, Any]:
    """Two independent standard normals from numbers ``2 i`` and ``2 i + 1`` of stream ``key``
    (Box-Muller)."""
    u1 = uniform(key, _TWO * i)
    u2 = uniform(key, _TWO * i + _ONE)
    r = np.sqrt(-2.0 * np.log(u1))
    a = _TWO_PI * u2
    return r * np.cos(a), r * np.sin(a)


def key_from(rng: np.random.Generator) -> np.uint64:
    """A stream key drawn from a generator (so a seed still fixes everything)."""
    return rng.integers(0, np.iinfo(np.uint64).max, dtype=np.uint64, endpoint=True)
