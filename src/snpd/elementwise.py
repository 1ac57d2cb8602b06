"""Helpers that let the math be written once for numpy arrays and for compiled scalar code.

The neuron, kinematics, robot and camera functions that the batch simulator needs have an
elementwise form: they take and return components (``x, y, theta`` rather than a ``(..., 3)`` array)
and use only arithmetic, numpy ufuncs and the helpers below. numpy evaluates them on arrays;
:mod:`snpd.sim.compiled` compiles the very same functions with numba for scalars, where it gives these
helpers scalar implementations (numba has no scalar ``np.clip``, its ``np.where`` allocates, and a
scalar ``np.mod`` costs a libm ``fmod`` where a comparison or two gives the same bits).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["select", "clip", "mod_2pi", "dot", "with_item"]

TWO_PI = 2.0 * np.pi


def select(condition: Any, a: Any, b: Any) -> Any:
    """``a`` where ``condition`` holds, else ``b`` (``np.where``)."""
    return np.where(condition, a, b)


def clip(x: Any, lo: Any, hi: Any) -> Any:
    """``min(max(x, lo), hi)``; NaN stays NaN (as ``np.clip``)."""
    return np.minimum(np.maximum(x, lo), hi)


def mod_2pi(x: Any) -> Any:
    """``np.mod(x, 2 pi)``: in [0, 2 pi), the sign of the divisor."""
    return np.mod(x, TWO_PI)


def dot(a: tuple, b: tuple) -> Any:
    """``a1 b1 + a2 b2 + ...`` of two tuples of components, summed left to right."""
    acc = a[0] * b[0]
    for i in range(1, len(a)):
        acc = acc + a[i] * b[i]
    return acc


def with_item(t: tuple, i: int, value: Any) -> tuple:
    """The tuple ``t`` with item ``i`` replaced by ``value``: how a loop over a tuple's components
    builds a new tuple (numba cannot grow a tuple in a loop; its version writes the item in place)."""
    return t[:i] + (value,) + t[i + 1:]
