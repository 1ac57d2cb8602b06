"""Baseline controllers to compare the SNPD against, with the interface of :class:`snpd.control.neuron.SNPD`.

Each class is a drop-in "neuron" for :class:`snpd.control.formation.FormationController`: it offers
``step(e, active=None) -> u``, ``reset()``, the gains ``w`` with shape ``B + (2,)`` = (P gain, D
gain), a covariance ``P`` with shape ``B + (2, 2)`` (zeros where there is none), and the initial
values ``w0``, ``P0``. Batch dimensions, the first-step rule and the ``active`` mask are those of
every neuron here (:class:`~snpd.control.neuron.Neuron`, which the SNPD shares): on the first step
``e(k-1) := e(k)`` (no derivative kick), and elements outside ``active`` keep their state and return NaN.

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

from snpd.checks import boolean, number_array
from snpd.control.neuron import Neuron, check_psd, ekf_update, leak, input_components, neuron_inputs, neuron_output, param_repr
from snpd.errors import ParameterError

__all__ = ["FixedPD", "GradientNeuronPD", "SNPID"]


class _Baseline(Neuron):
    """A baseline's weights ``w_full`` (``B + (n,)``, ``n >= 2``) and covariance ``P_full``
    (``B + (n, n)``), and the (P, D) views of them that the simulator and the summaries read.

    A subclass sets ``w0_full`` and ``P0_full`` and implements :meth:`Neuron._advance`."""

    _state = (("w_full", 1), ("P_full", 2), ("x", 1))

    def _initial_state(self) -> dict[str, np.ndarray]:
        return {"w_full": self.w0_full.copy(), "P_full": self.P0_full.copy(), "x": np.zeros(self.w0_full.shape)}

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


class FixedPD(_Baseline):
    """A PD controller with constant gains: ``u(k) = kp e(k) + kd (e(k) - e(k-1))``.

    It is eq (8) with ``w = (kp, kd)`` held fixed, so ``kp`` is in 1/s (``u`` is a velocity of the
    offset point, ``e`` a distance) and ``kd`` multiplies the per-step difference of the error, as
    the SNPD's ``w2`` does. ``kp``, ``kd`` may be arrays (one per batch element). ``P`` is zero.
    """

    def __init__(self, kp: Any, kd: Any = 0.0) -> None:
        self.kp = number_array("kp", kp, nonneg=True)
        self.kd = number_array("kd", kd, nonneg=True)
        self.w0_full = np.stack(np.broadcast_arrays(self.kp, self.kd), axis=-1)
        self.P0_full = np.zeros(self.w0_full.shape + (2,))
        self.reset()

    def _advance(self, e, e_prev, state):
        x = neuron_inputs(e, e_prev)
        w, P = state["w_full"], state["P_full"]
        return neuron_output(w, x), {"w_full": np.array(w), "P_full": np.array(P), "x": x}

    def __repr__(self) -> str:
        return f"FixedPD(kp={param_repr(self.kp)}, kd={param_repr(self.kd)})"


class GradientNeuronPD(_Baseline):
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
                 eps: float = 1e-4) -> None:
        self.eta = number_array("eta", eta, positive=True)
        self.lam = leak("lam", lam)
        self.normalized = boolean("normalized", normalized)
        self.eps = float(number_array("eps", eps, positive=True))
        w0a = number_array("w0", w0, nonneg=True)
        if w0a.shape[-1:] != (2,):
            raise ParameterError("w0", w0, f"must have 2 entries (w1, w2), got shape {w0a.shape}")
        self.w0_full = w0a
        self.P0_full = np.zeros(w0a.shape + (2,))
        self.reset()

    def _advance(self, e, e_prev, state):
        x = neuron_inputs(e, e_prev)
        w = state["w_full"]
        step = self.eta * e
        if self.normalized:
            step = step / (self.eps + np.einsum("...i,...i->...", x, x))
        w_next = (1.0 - self.lam)[..., None] * w + np.asarray(step)[..., None] * x
        np.maximum(w_next, 0.0, out=w_next)
        return neuron_output(w, x), {"w_full": w_next, "P_full": np.array(state["P_full"]), "x": x}

    def __repr__(self) -> str:
        return (f"GradientNeuronPD(eta={param_repr(self.eta)}, w0={tuple(self.w0_full.tolist())!r}, "
                f"lam={param_repr(self.lam)}, normalized={self.normalized!r}, eps={self.eps!r})")


class SNPID(_Baseline):
    """Single-neuron PID trained by the regularized EKF (the paper's refs 9-10).

    Inputs ``x1 = e(k)``, ``x2 = e(k) - e(k-1)`` (eqs 6-7) and ``x3 = s(k)``, the sum of errors
    with anti-windup by clamping: ``s(k) = clip(s(k-1) + e(k), -i_max, i_max)``, ``s(-1) = 0``.
    (The neuron does not see the robot's saturation, which is applied after both neurons, so the
    anti-windup is the clamp, not conditional integration.) Output ``u = w1 x1 + w2 x2 + w3 x3``;
    training by eqs (9)-(11) with ``H = x`` (eq 12 with three entries), then ``w := max(0, w)``.

    ``w`` is the (P, D) pair and ``P`` its 2x2 block, for the simulator and the figures;
    ``w_i`` is the integral weight, ``w_full`` / ``P_full`` the whole 3-vector and 3x3 covariance,
    ``integral`` the clamped sum ``s``, ``K`` the EKF gain ``K(k)`` of the three weights.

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

    _state = _Baseline._state + (("K", 1), ("integral", 0))

    def __init__(self, R: Any = 1e-3, eta: Any = 0.1, lam: Any = 1e-3, P0: Any = None, Q: Any = None,
                 w0: Any = (0.0, 0.0, 0.0), i_max: Any = 0.003) -> None:
        self.R = number_array("R", R, positive=True)
        self.eta = number_array("eta", eta, positive=True)
        self.lam = leak("lam", lam)
        P0a = number_array("P0", np.eye(3) if P0 is None else P0)
        Qa = number_array("Q", 0.01 * np.eye(3) if Q is None else Q)
        check_psd("P0", P0a, definite=True, n=3)
        check_psd("Q", Qa, definite=False, n=3)
        w0a = number_array("w0", w0, nonneg=True)
        if w0a.shape[-1:] != (3,):
            raise ParameterError("w0", w0, f"must have 3 entries (w_P, w_D, w_I), got shape {w0a.shape}")
        self.i_max = number_array("i_max", i_max, positive=True)
        self.Q = Qa
        self.w0_full, self.P0_full = w0a, P0a
        self.reset()

    def _initial_state(self) -> dict[str, np.ndarray]:
        return {**super()._initial_state(), "K": np.zeros(self.w0_full.shape), "integral": np.zeros(self.w0_full.shape[:-1])}

    @property
    def w_i(self) -> np.ndarray:
        return self.w_full[..., 2]

    def _advance(self, e, e_prev, state):
        s = np.clip(state["integral"] + e, -self.i_max, self.i_max)
        x = np.stack(np.broadcast_arrays(*input_components(e, e_prev), s), axis=-1)
        w, P, K = ekf_update(state["w_full"], state["P_full"], x, e, self.R, self.eta, self.lam, self.Q)
        return neuron_output(state["w_full"], x), {"w_full": w, "P_full": P, "x": x, "K": K, "integral": s}

    def __repr__(self) -> str:
        return (f"SNPID(R={param_repr(self.R)}, eta={param_repr(self.eta)}, lam={param_repr(self.lam)}, "
                f"P0={self.P0_full.tolist()!r}, Q={self.Q.tolist()!r}, w0={tuple(self.w0_full.tolist())!r}, "
                f"i_max={param_repr(self.i_max)})")
