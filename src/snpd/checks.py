"""Argument checks and angle helpers, written once for every layer.

Each check takes the parameter's name (the full key path where there is one, ``robot.v_max``) and
its value, returns the value converted (``float``, ``int``, an array) and raises
:class:`~snpd.errors.ParameterError` naming both otherwise. Booleans are not numbers here: YAML's
``yes`` must not become 1.0.

:func:`wrap_angle` is the one angle wrap of the project, to (-pi, pi] as DESIGN.md fixes it; it is
written on components so the compiled batch engine compiles the same function for scalars.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from snpd.elementwise import mod_2pi, select
from snpd.errors import ParameterError

__all__ = [
    "is_number", "number", "positive", "nonnegative", "integer", "fraction", "boolean", "choice", "number_array",
    "pose", "pair", "wrap_angle", "wrap",
]


def is_number(value: Any) -> bool:
    """A real number (int, float or a numpy scalar), not a bool."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def number(name: str, value: Any, reason: str = "must be a finite number") -> float:
    """A finite real number as ``float``."""
    if not is_number(value) or not math.isfinite(float(value)):
        raise ParameterError(name, value, reason)
    return float(value)


def positive(name: str, value: Any, reason: str = "must be a finite number > 0") -> float:
    """A finite number > 0."""
    f = number(name, value, reason)
    if f <= 0:
        raise ParameterError(name, value, reason)
    return f


def nonnegative(name: str, value: Any, reason: str = "must be a finite number >= 0") -> float:
    """A finite number >= 0."""
    f = number(name, value, reason)
    if f < 0:
        raise ParameterError(name, value, reason)
    return f


def fraction(name: str, value: Any, *, closed_top: bool = False, reason: str | None = None) -> float:
    """A number in [0, 1) (or [0, 1] with ``closed_top``)."""
    why = reason or f"must be in [0, 1{']' if closed_top else ')'}"
    f = number(name, value, why)
    if f < 0 or f > 1 or (f == 1 and not closed_top):
        raise ParameterError(name, value, why)
    return f


def integer(name: str, value: Any, minimum: int | None = None, reason: str | None = None) -> int:
    """An integer (not a bool, not a float), optionally ``>= minimum``."""
    why = reason or ("must be an integer" + ("" if minimum is None else f" >= {minimum}"))
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ParameterError(name, value, why)
    if minimum is not None and value < minimum:
        raise ParameterError(name, value, why)
    return int(value)


def boolean(name: str, value: Any) -> bool:
    """True or False (not 0 or 1)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterError(name, value, "must be true or false")
    return bool(value)


def choice(name: str, value: Any, options: Sequence[Any]) -> Any:
    """One of ``options``."""
    if value not in options:
        listed = ", ".join(repr(o) if isinstance(o, str) else str(o) for o in options)
        raise ParameterError(name, value, f"must be one of {listed}")
    return value


def number_array(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> np.ndarray:
    """A finite float array (a number or nested lists of numbers), optionally all > 0 or all >= 0."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, value, "must be a number or an array of numbers") from exc
    if not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, "must be finite")
    if positive and np.any(arr <= 0):
        raise ParameterError(name, value, "must be > 0")
    if nonneg and np.any(arr < 0):
        raise ParameterError(name, value, "must be >= 0")
    return arr


def pose(name: str, value: Any, reason: str = "must be three finite numbers (x, y, theta)") -> tuple[float, float, float]:
    """A planar pose ``(x, y, theta)`` of finite numbers."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, value, reason) from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, reason)
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def pair(name: str, value: Any, reason: str = "must be two finite numbers") -> tuple[float, float]:
    """Two finite numbers, e.g. a point ``(x, y)``."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(name, value, reason) from exc
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ParameterError(name, value, reason)
    return (float(arr[0]), float(arr[1]))


def wrap(a: Any) -> Any:
    """Wrap angles to (-pi, pi], on components (numpy arrays or, compiled, scalars)."""
    w = mod_2pi(a + np.pi) - np.pi
    return select(w == -np.pi, np.pi, w)


def wrap_angle(a: Any) -> np.ndarray:
    """Wrap angles (anything array-like) to (-pi, pi]."""
    return wrap(np.asarray(a, dtype=float))
