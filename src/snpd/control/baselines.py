"""Baseline controllers to compare the SNPD against, with the interface of :class:`snpd.control.neuron.SNPD`.

Each class is a drop-in "neuron" for :class:`snpd.control.formation.FormationController`: it offers
``step(e, active=None) -> u``, ``reset()``, the gains ``w`` with shape ``B + (2,)`` = (P gain, D
gain), a covariance ``P`` with shape ``B + (2, 2)`` (zeros where there is none), and the initial
values ``w0``, ``P0``. Batch dimensions, the first-step rule and the ``active`` mask behave exactly
as in :class:`~snpd.control.neuron.SNPD`: on the first step ``e(k-1) := e(k)`` (no derivative kick), and
elements outside ``active`` keep their state and return NaN.

* :class:`FixedPD` -- constant gains: ``u(k) = kp e(k) + kd (e(k) - e(k-1))`` (eq 8 with fixed
  weights).
* :class:`GradientNeuronPD` -- the neuron of eqs (6)-(8) trained by gradient descent on
  ``J = e(k)^2 / 2`` (the training of the paper's refs 6-8) instead of the EKF.
* :class:`SNPID` -- the single-neuron PID of the paper's refs 9-10: a third input, the clamped sum
  of errors, trained by the same regularized EKF (eqs 9-11, with ``H = x`` as in eq 12).

All weights are clamped at zero after every update, as Sec. 3 does for the SNPD.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from snpd.errors import NonFiniteInputError, ParameterError
from snpd.control.neuron import check_psd, ekf_update, neuron_inputs, neuron_output

__all__ = ["FixedPD", "GradientNeuronPD", "SNPID"]


def _number_array(name: str, value: Any, *, positive: bool = False, nonneg: bool = False) -> np.ndarray:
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


def _reject_unknown(cls: str, unknown: dict[str, Any]) -> None:
    if unknown:
        raise TypeError(f"{cls}() got an unexpected keyword argument {sorted(unknown)[0]!r}")


class _TwoInputNeuron:
    """Bookkeeping shared by the baselines: e(k-1), the first-step rule and the ``active`` mask.

    Subclasses set ``w0`` (``(..., n)`` weights, ``n >= 2``), ``P0`` and implement
    :meth:`_advance`, which returns ``(u, new_state)`` for every element of the batch.
    """

    n_weights = 2

    def reset(self) -> None:
        """Return to the initial weights and forget the previous error."""
        self.w_full = self.w0_full.copy()
        self.P_full = self.P0_full.copy()
        self.e_prev: np.ndarray | None = None
        self._started: np.ndarray | bool = False
        self.x = np.zeros(self.w0_full.shape)
        self.u: np.ndarray | float = 0.0
        self.k = 0
        self._reset_extra()

    def _reset_extra(self) -> None:
        pass

    # the simulator and the summaries read (P, D) gains and a 2x2 covariance
    @property
    def w(self) -> np.ndarray:
        return self.w_full[..., :2]

    @property
    def P(self) -> np.ndarray:
        return self.P_full[..., :2, :2]

    @property
    def w0(self) -> np.ndarray:
        return self.w0_full[..., :2]

    @property
    def P0(self) -> np.ndarray:
        return self.P0_full[..., :2, :2]

    def _extra_state(self) -> dict[str, np.ndarray]:
        return {}

    def _set_extra_state(self, state: dict[str, np.ndarray]) -> None:
        pass

    def _advance(self, e: np.ndarray, e_prev: np.ndarray, w: np.ndarray, P: np.ndarray,
                 extra: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
        raise NotImplementedError

    def step(self, e: Any, active: Any = None) -> np.ndarray | float:
        """Advance one control step with the error ``e(k)``; return ``u(k)`` (computed with the
        weights of step k; afterwards ``w`` holds the weights of step k+1)."""
        e_arr = np.asarray(e, dtype=float)
        mask = None if active is None else np.asarray(active, dtype=bool)
        finite = np.isfinite(e_arr)
        if not np.all(finite if mask is None else finite | ~mask):
            raise NonFiniteInputError("e", e)
        n = self.n_weights
        shapes = [e_arr.shape, self.w_full.shape[:-1]] + ([] if mask is None else [mask.shape])
        batch = np.broadcast_shapes(*shapes)
        if mask is not None:
            mask = np.broadcast_to(mask, batch)
            e_arr = np.where(mask, e_arr, 0.0)
        e_arr = np.broadcast_to(e_arr, batch)
        e_prev = e_arr if self.e_prev is None else np.where(self._started, self.e_prev, e_arr)
        w = np.broadcast_to(self.w_full, batch + (n,))
        P = np.broadcast_to(self.P_full, batch + (n, n))
        extra = {k: np.broadcast_to(v, batch) for k, v in self._extra_state().items()}  # one value per element
        u, x, w_next, P_next, extra_next = self._advance(e_arr, e_prev, w, P, extra)
        if mask is None:
            self.w_full, self.P_full, self.x = w_next, P_next, x
            self.e_prev = np.array(e_arr, copy=True)
            self._started = np.ones(batch, dtype=bool)
            self._set_extra_state(extra_next)
        else:
            m1 = mask[..., None]
            self.w_full = np.where(m1, w_next, w)
            self.P_full = np.where(m1[..., None], P_next, P)
            self.x = np.where(m1, x, np.broadcast_to(self.x, batch + (n,)))
            self.e_prev = np.where(mask, e_arr, np.broadcast_to(e_prev, batch))
            self._started = mask | self._started
            self._set_extra_state({k: np.where(mask, extra_next[k], extra[k]) for k in extra_next})
            u = np.where(mask, u, np.nan)
        self.k += 1
        u = np.asarray(u)
        self.u = float(u) if u.ndim == 0 else u
        return self.u


class FixedPD(_TwoInputNeuron):
    """A PD controller with constant gains: ``u(k) = kp e(k) + kd (e(k) - e(k-1))``.

    It is eq (8) with ``w = (kp, kd)`` held fixed, so ``kp`` is in 1/s (``u`` is a velocity of the
    offset point, ``e`` a distance) and ``kd`` multiplies the per-step difference of the error, as
    the SNPD's ``w2`` does. ``kp``, ``kd`` may be arrays (one per batch element). ``P`` is zero.
    """

    def __init__(self, kp: Any, kd: Any = 0.0, **unknown: Any) -> None:
        _reject_unknown("FixedPD", unknown)
        kp_a = _number_array("kp", kp, nonneg=True)
        kd_a = _number_array("kd", kd, nonneg=True)
        self.kp, self.kd = kp_a, kd_a
        self.w0_full = np.stack(np.broadcast_arrays(kp_a, kd_a), axis=-1)
        self.P0_full = np.zeros(self.w0_full.shape + (2,))
        self.reset()

    def _advance(self, e, e_prev, w, P, extra):
        x = neuron_inputs(e, e_prev)
        return neuron_output(w, x), x, np.array(w), np.array(P), {}

    def __repr__(self) -> str:
        f = lambda a: repr(float(a)) if a.ndim == 0 else repr(a.tolist())  # noqa: E731
        return f"FixedPD(kp={f(self.kp)}, kd={f(self.kd)})"


class GradientNeuronPD(_TwoInputNeuron):
    """The neuron PD of eqs (6)-(8) trained by gradient descent (the paper's refs 6-8).

    Training minimizes ``J(k) = e(k)^2 / 2``. Here ``u_x`` is the velocity of the offset point
    (eq 3-4), so ``de/du < 0`` and its magnitude is absorbed into the learning rate (the usual
    "sign of the plant Jacobian" simplification of gradient-trained neural PIDs). The update is

    ``w(k+1) = max(0, (1 - lam) w(k) + eta e(k) x(k) / N(k))``

    with ``N = 1`` (plain gradient / MIT rule, the default) or, with ``normalized=True``,
    ``N = eps + x(k)^T x(k)`` (the normalized-LMS form, whose step does not scale with the size
    of the error). ``lam`` (default 0) is the same leak as eq (10); ``P`` is zero.

    Parameters
    ----------
    eta : float or array
        Learning rate, > 0 (chosen by the tuning sweep in ``docs/compare.md``).
    w0 : (w1, w2)
        Initial weights, >= 0. Default 0, as the SNPD's.
    lam : float
        Leak, ``0 <= lam < 1``.
    normalized : bool
        Normalize the step by ``eps + |x|^2``.
    eps : float
        Regularizer of the normalization, > 0 (m^2).
    """

    def __init__(self, eta: Any = 1.0, w0: Any = (0.0, 0.0), lam: Any = 0.0, normalized: bool = False,
                 eps: float = 1e-4, **unknown: Any) -> None:
        _reject_unknown("GradientNeuronPD", unknown)
        self.eta = _number_array("eta", eta, positive=True)
        self.lam = _number_array("lam", lam, nonneg=True)
        if np.any(self.lam >= 1):
            raise ParameterError("lam", lam, "must satisfy 0 <= lam < 1")
        if not isinstance(normalized, (bool, np.bool_)):
            raise ParameterError("normalized", normalized, "must be True or False")
        self.normalized = bool(normalized)
        self.eps = float(_number_array("eps", eps, positive=True))
        w0a = _number_array("w0", w0, nonneg=True)
        if w0a.shape[-1:] != (2,):
            raise ParameterError("w0", w0, f"must have 2 entries (w1, w2), got shape {w0a.shape}")
        self.w0_full = w0a
        self.P0_full = np.zeros(w0a.shape + (2,))
        self.reset()

    def _advance(self, e, e_prev, w, P, extra):
        x = neuron_inputs(e, e_prev)
        u = neuron_output(w, x)
        step = self.eta * e
        if self.normalized:
            step = step / (self.eps + np.einsum("...i,...i->...", x, x))
        w_next = (1.0 - self.lam)[..., None] * w + np.asarray(step)[..., None] * x
        np.maximum(w_next, 0.0, out=w_next)
        return u, x, w_next, np.array(P), {}

    def __repr__(self) -> str:
        f = lambda a: repr(float(a)) if np.ndim(a) == 0 else repr(np.asarray(a).tolist())  # noqa: E731
        return (f"GradientNeuronPD(eta={f(self.eta)}, w0={tuple(self.w0_full.tolist())!r}, lam={f(self.lam)}, "
                f"normalized={self.normalized!r}, eps={self.eps!r})")


class SNPID(_TwoInputNeuron):
    """Single-neuron PID trained by the regularized EKF (the paper's refs 9-10).

    Inputs ``x1 = e(k)``, ``x2 = e(k) - e(k-1)`` (eqs 6-7) and ``x3 = s(k)``, the sum of errors
    with anti-windup by clamping: ``s(k) = clip(s(k-1) + e(k), -i_max, i_max)``, ``s(-1) = 0``.
    (The neuron does not see the robot's saturation, which is applied after both neurons, so the
    anti-windup is the clamp, not conditional integration.) Output ``u = w1 x1 + w2 x2 + w3 x3``;
    training by eqs (9)-(11) with ``H = x`` (eq 12 with three entries), then ``w := max(0, w)``.

    ``w`` is the (P, D) pair and ``P`` its 2x2 block, for the simulator and the figures;
    ``w_i`` is the integral weight, ``w_full`` / ``P_full`` the whole 3-vector and 3x3 covariance,
    ``integral`` the clamped sum ``s``.

    Parameters
    ----------
    R, eta, lam : float or array
        As for :class:`~snpd.control.neuron.SNPD` (paper: 0.001, 0.1, 0.001).
    P0, Q : (3, 3) arrays
        Default ``I`` and ``0.01 I``: the paper's SNPD values extended to the third weight.
    w0 : three values >= 0
        Default 0.
    i_max : float
        Clamp of the error sum, in metres (a sum of per-frame errors), > 0. Default 0.003 (a 0.1 mm
        error held for 1 s at 30 Hz): chosen by the sweep in ``docs/compare.md``; with 0.03 or more
        the EKF drives the integral weight up and the formation fails in the paper's scenario.
    """

    n_weights = 3

    def __init__(self, R: Any = 1e-3, eta: Any = 0.1, lam: Any = 1e-3, P0: Any = None, Q: Any = None,
                 w0: Any = (0.0, 0.0, 0.0), i_max: Any = 0.003, **unknown: Any) -> None:
        _reject_unknown("SNPID", unknown)
        self.R = _number_array("R", R, positive=True)
        self.eta = _number_array("eta", eta, positive=True)
        self.lam = _number_array("lam", lam, nonneg=True)
        if np.any(self.lam >= 1):
            raise ParameterError("lam", lam, "must satisfy 0 <= lam < 1 (regularization gain)")
        P0a = _number_array("P0", np.eye(3) if P0 is None else P0)
        Qa = _number_array("Q", 0.01 * np.eye(3) if Q is None else Q)
        check_psd("P0", P0a, definite=True, n=3)
        check_psd("Q", Qa, definite=False, n=3)
        w0a = _number_array("w0", w0, nonneg=True)
        if w0a.shape[-1:] != (3,):
            raise ParameterError("w0", w0, f"must have 3 entries (w_P, w_D, w_I), got shape {w0a.shape}")
        self.i_max = _number_array("i_max", i_max, positive=True)
        self.Q = Qa
        self.w0_full, self.P0_full = w0a, P0a
        self.reset()

    def _reset_extra(self) -> None:
        self.integral = np.zeros(self.w0_full.shape[:-1])

    @property
    def w_i(self) -> np.ndarray:
        return self.w_full[..., 2]

    def _extra_state(self) -> dict[str, np.ndarray]:
        return {"integral": np.asarray(self.integral)}

    def _set_extra_state(self, state: dict[str, np.ndarray]) -> None:
        self.integral = state["integral"]

    def _advance(self, e, e_prev, w, P, extra):
        s = np.clip(extra["integral"] + e, -self.i_max, self.i_max)
        x = np.stack(np.broadcast_arrays(e, e - e_prev, s), axis=-1)
        u = np.einsum("...i,...i->...", w, x)
        w_next, P_next, _ = ekf_update(w, P, x, e, self.R, self.eta, self.lam, self.Q)
        return u, x, w_next, P_next, {"integral": s}

    def __repr__(self) -> str:
        f = lambda a: repr(float(a)) if np.ndim(a) == 0 else repr(np.asarray(a).tolist())  # noqa: E731
        return (f"SNPID(R={f(self.R)}, eta={f(self.eta)}, lam={f(self.lam)}, P0={self.P0_full.tolist()!r}, "
                f"Q={self.Q.tolist()!r}, w0={tuple(self.w0_full.tolist())!r}, i_max={f(self.i_max)})")
