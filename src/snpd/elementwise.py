"""Two helpers that let the math be written once for numpy arrays and for compiled scalar code.

The neuron, kinematics, robot and camera functions that the batch simulator needs have an
elementwise form: they take and return components (``x, y, theta`` rather than a ``(..., 3)`` array)
and use only arithmetic, numpy ufuncs and the two helpers below. numpy evaluates them on arrays;
:mod:`snpd.sim.compiled` compiles the very same functions with numba for scalars, where it gives these
two helpers scalar implementations (numba has no scalar ``np.clip`` and its ``np.where`` allocates).
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["select", "clip"]


def select(condition: Any, a: Any, b: Any) -> Any:
    """``a`` where ``condition`` holds, else ``b`` (``np.where``)."""
    return np.where(condition, a, b)


def clip(x: Any, lo: Any, hi: Any) -> Any:
    """``min(max(x, lo), hi)``; NaN stays NaN (as ``np.clip``)."""
    return np.minimum(np.maximum(x, lo), hi)
