"""Single-neuron PD controller trained online by a regularized EKF (paper Sec. 3, eqs 5-12).

The functional core (:func:`neuron_inputs`, :func:`neuron_output`, :func:`ekf_update`) works on
numpy arrays with optional leading batch dimensions; :class:`SNPD` holds the state of one neuron
(or of a batch of independent neurons) between control steps.

Shapes, for a batch shape ``B`` (``()`` for a single neuron):
error ``e``: ``B``; weights ``w``: ``B + (2,)``; covariance ``P``, ``Q``: ``B + (2, 2)``;
``R``, ``eta``, ``lam``: scalars or broadcastable to ``B``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from snpd.checks import number_array
from snpd.errors import NonFiniteInputError, ParameterError

__all__ = ["SNPD", "neuron_inputs", "neuron_output", "pd_output", "ekf_update", "ekf_components", "validate_neuron_params"]


def neuron_inputs(e: np.ndarray, e_prev: np.ndarray) -> np.ndarray:
    """Inputs of the neuron, eqs (6)-(7): ``x1 = e(k)``, ``x2 = e(k) - e(k-1)``.

    Returns ``x`` with shape ``e.shape + (2,)``. This is also ``H(k)`` of eq (12), because the
    neuron output is linear in its weights.
    """
    e = np.asarray(e, dtype=float)
    return np.stack(np.broadcast_arrays(e, e - e_prev), axis=-1)


def neuron_output(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Neuron output, eq (8): ``u(k) = w1(k) x1(k) + w2(k) x2(k)``."""
    return pd_output(w[..., 0], w[..., 1], x[..., 0], x[..., 1])


def pd_output(w1: Any, w2: Any, x1: Any, x2: Any) -> Any:
    """Eq (8) on components (arrays or, compiled, scalars)."""
    return w1 * x1 + w2 * x2


def ekf_components(
    w1: Any, w2: Any, p11: Any, p12: Any, p21: Any, p22: Any, x1: Any, x2: Any, e: Any,
    R: Any, eta: Any, lam: Any, q11: Any, q12: Any, q21: Any, q22: Any,
) -> tuple[Any, Any, Any, Any, Any, Any, Any, Any]:
    """Eqs (9)-(11) and the clamp on components: the one implementation, for numpy arrays and,
    compiled, for scalars. ``H = x`` (eq 12). Returns ``(w1+, w2+, P11+, P12+, P21+, P22+, K1, K2)``."""
    ph1 = p11 * x1 + p12 * x2  # P H
    ph2 = p21 * x1 + p22 * x2
    s = R + (x1 * ph1 + x2 * ph2)  # R + H^T P H
    k1 = ph1 / s
    k2 = ph2 / s
    g = eta * e
    w1n = np.maximum((1.0 - lam) * w1 + g * k1, 0.0)
    w2n = np.maximum((1.0 - lam) * w2 + g * k2, 0.0)
    hp1 = x1 * p11 + x2 * p21  # H^T P
    hp2 = x1 * p12 + x2 * p22
    return (w1n, w2n, p11 - k1 * hp1 + q11, p12 - k1 * hp2 + q12, p21 - k2 * hp1 + q21, p22 - k2 * hp2 + q22, k1, k2)


def ekf_update(
    w: np.ndarray,
    P: np.ndarray,
    H: np.ndarray,
    e: np.ndarray,
    R: Any,
    eta: Any,
    lam: Any,
    Q: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One regularized EKF training step, eqs (9)-(11) with the weight clamp of Sec. 3.

    ``K = P H (R + H^T P H)^-1`` (9); ``w+ = max(0, (1 - lam) w + eta K e)`` (10 and the clamp);
    ``P+ = P - K H^T P + Q`` (11). Returns ``(w+, P+, K)``.
    """
    R = np.asarray(R, dtype=float)
    eta = np.asarray(eta, dtype=float)
    lam = np.asarray(lam, dtype=float)
    Q = np.asarray(Q, dtype=float)
    if w.shape[-1] != 2:
        return _ekf_update_n(w, P, H, e, R, eta, lam, Q)
    w1, w2, p11, p12, p21, p22, k1, k2 = ekf_components(
        w[..., 0], w[..., 1], P[..., 0, 0], P[..., 0, 1], P[..., 1, 0], P[..., 1, 1], H[..., 0], H[..., 1], e,
        R, eta, lam, Q[..., 0, 0], Q[..., 0, 1], Q[..., 1, 0], Q[..., 1, 1],
    )
    w_next = np.stack(np.broadcast_arrays(w1, w2), axis=-1)
    p11, p12, p21, p22 = np.broadcast_arrays(p11, p12, p21, p22)
    P_next = np.stack([np.stack([p11, p12], axis=-1), np.stack([p21, p22], axis=-1)], axis=-2)
    return w_next, P_next, np.stack(np.broadcast_arrays(k1, k2), axis=-1)


def _ekf_update_n(w, P, H, e, R, eta, lam, Q):
    """Eqs (9)-(11) for any number of weights (the SNPID baseline has three); a test checks it
    against :func:`ekf_components` for two."""
    PH = np.einsum("...ij,...j->...i", P, H)
    K = PH / (R + np.einsum("...i,...i->...", H, PH))[..., None]
    w_next = np.maximum((1.0 - lam)[..., None] * w + (eta * e)[..., None] * K, 0.0)
    P_next = P - K[..., :, None] * np.einsum("...j,...jk->...k", H, P)[..., None, :] + Q
    return w_next, P_next, K


def check_psd(name: str, M: np.ndarray, definite: bool, n: int = 2) -> None:
    """``M`` (or each matrix of a batch) is a finite, symmetric, positive (semi-)definite n x n matrix."""
    if M.shape[-2:] != (n, n):
        raise ParameterError(name, M.tolist(), f"must be a {n}x{n} matrix (or a batch of them), got shape {M.shape}")
    if not np.all(np.isfinite(M)):
        raise ParameterError(name, M.tolist(), "must be finite")
    if not np.allclose(M, np.swapaxes(M, -1, -2), rtol=1e-12, atol=1e-15):
        raise ParameterError(name, M.tolist(), "must be symmetric")
    eig = np.linalg.eigvalsh(M)
    tol = 1e-12 * max(1.0, float(np.max(np.abs(M))))
    if definite and np.any(eig <= 0.0):
        raise ParameterError(name, M.tolist(), f"must be positive definite (eigenvalues {eig.tolist()})")
    if not definite and np.any(eig < -tol):
        raise ParameterError(name, M.tolist(), f"must be positive semi-definite (eigenvalues {eig.tolist()})")


def validate_neuron_params(R: Any, eta: Any, lam: Any, P0: Any, Q: Any, w0: Any) -> dict[str, np.ndarray]:
    """Validate SNPD parameters; return them as float arrays. Raises :class:`ParameterError`.

    R > 0, eta > 0, 0 <= lam < 1 (each may be an array of per-run values); P0 symmetric positive
    definite 2x2; Q symmetric positive semi-definite 2x2; w0 two finite values >= 0.
    """
    out = {
        "R": number_array("R", R, positive=True, reason="must be finite and > 0 (variance of the error noise)"),
        "eta": number_array("eta", eta, positive=True, reason="must be finite and > 0 (learning rate)"),
        "lam": number_array("lam", lam, nonneg=True, reason="must be finite with 0 <= lam < 1 (regularization gain)"),
    }
    if np.any(out["lam"] >= 1):
        raise ParameterError("lam", lam, "must be finite with 0 <= lam < 1 (regularization gain)")
    P0a = number_array("P0", P0)
    Qa = number_array("Q", Q)
    check_psd("P0", P0a, definite=True)
    check_psd("Q", Qa, definite=False)
    w0a = number_array("w0", w0, nonneg=True, reason="must be finite and >= 0 (the weights are clamped at zero)")
    if w0a.shape[-1:] != (2,):
        raise ParameterError("w0", w0, f"must have 2 entries (w1, w2), got shape {w0a.shape}")
    out.update(P0=P0a, Q=Qa, w0=w0a)
    return out


class SNPD:
    """Single-neuron PD controller whose gains are trained online by a regularized EKF.

    Parameters
    ----------
    R : float or array
        Error-noise variance of the EKF, ``R`` in eq (9). Paper: 0.001.
    eta : float or array
        Learning rate, ``eta`` in eq (10). Paper: 0.1.
    lam : float or array
        Regularization gain, ``lambda`` in eq (10). Paper: 0.001; ``lam=0`` is the unregularized
        EKF of the paper's comparison.
    P0 : (2, 2) array
        Initial weight-error covariance ``P(0)``. Paper: identity.
    Q : (2, 2) array
        Weight process-noise covariance ``Q`` in eq (11). Paper: 0.01 I.
    w0 : (w1, w2)
        Initial weights (proportional, derivative). The paper does not state them; 0 is our default.

    Notes
    -----
    On the first step after construction or :meth:`reset`, ``e(k-1) := e(k)``, so ``x2 = 0``: the
    derivative input does not kick on the first sample.

    ``e`` may be a float or an array with leading batch dimensions; the weights and ``P`` then
    broadcast to one per element, and every element evolves independently. The batch shape is
    fixed by the first step until :meth:`reset`.
    """

    def __init__(
        self,
        R: Any = 1e-3,
        eta: Any = 0.1,
        lam: Any = 1e-3,
        P0: Any = None,
        Q: Any = None,
        w0: Any = (0.0, 0.0),
        **unknown: Any,
    ) -> None:
        if unknown:
            name = sorted(unknown)[0]
            raise TypeError(f"SNPD() got an unexpected keyword argument {name!r}")
        p = validate_neuron_params(
            R, eta, lam, np.eye(2) if P0 is None else P0, 0.01 * np.eye(2) if Q is None else Q, w0
        )
        self.R, self.eta, self.lam = p["R"], p["eta"], p["lam"]
        self.P0, self.Q, self.w0 = p["P0"], p["Q"], p["w0"]
        self.reset()

    def reset(self) -> None:
        """Return to the initial weights and covariance, and forget the previous error."""
        self.w = self.w0.copy()
        self.P = self.P0.copy()
        self.K = np.zeros_like(self.w0)
        self.e_prev: np.ndarray | None = None
        self._started: np.ndarray | bool = False
        self.x = np.zeros_like(self.w0)
        self.u: np.ndarray | float = 0.0
        self.k = 0

    def step(self, e: Any, active: Any = None) -> np.ndarray | float:
        """Advance one control step with the error ``e(k)`` (eq 5); return ``u(k)`` (eq 8).

        ``u(k)`` uses the weights ``w(k)``; afterwards ``self.w`` is ``w(k+1)`` (eq 10, clamped),
        ``self.P`` is ``P(k+1)`` (eq 11) and ``self.K`` is ``K(k)`` (eq 9).
        A non-finite ``e`` raises :class:`NonFiniteInputError` and leaves the state untouched.

        ``active`` (boolean, broadcastable to the batch shape) lets a batch advance only some of
        its elements: the others keep their state exactly, as if ``step`` had not been called for
        them (their ``e`` is ignored and may be NaN; their returned ``u`` is NaN).
        """
        e_arr = np.asarray(e, dtype=float)
        mask = None if active is None else np.asarray(active, dtype=bool)
        finite = np.isfinite(e_arr)
        if not np.all(finite if mask is None else finite | ~mask):
            raise NonFiniteInputError("e", e)
        shapes = [e_arr.shape, self.w.shape[:-1]] + ([] if mask is None else [mask.shape])
        batch = np.broadcast_shapes(*shapes)
        if mask is not None:
            mask = np.broadcast_to(mask, batch)
            e_arr = np.where(mask, e_arr, 0.0)  # keeps NaN of idle elements out of the arithmetic
        # e(k-1) := e(k) for every element that has not stepped yet: no derivative kick
        e_prev = e_arr if self.e_prev is None else np.where(self._started, self.e_prev, e_arr)
        x = neuron_inputs(e_arr, e_prev)
        w = np.broadcast_to(self.w, batch + (2,))
        P = np.broadcast_to(self.P, batch + (2, 2))
        u = neuron_output(w, x)
        w_next, P_next, K = ekf_update(w, P, x, e_arr, self.R, self.eta, self.lam, self.Q)
        if mask is None:
            self.w, self.P, self.K, self.x = w_next, P_next, K, x
            self.e_prev = e_arr.copy()
            self._started = np.ones(batch, dtype=bool)
        else:
            m1 = mask[..., None]
            self.w = np.where(m1, w_next, w)
            self.P = np.where(m1[..., None], P_next, P)
            self.K = np.where(m1, K, np.broadcast_to(self.K, batch + (2,)))
            self.x = np.where(m1, x, np.broadcast_to(self.x, batch + (2,)))
            self.e_prev = np.where(mask, e_arr, np.broadcast_to(e_prev, batch))
            self._started = mask | self._started
            u = np.where(mask, u, np.nan)
        self.k += 1
        self.u = float(u) if u.ndim == 0 else u
        return self.u

    def __repr__(self) -> str:
        def fmt(a: np.ndarray) -> str:
            return repr(float(a)) if a.ndim == 0 else repr(a.tolist())

        return (
            f"SNPD(R={fmt(self.R)}, eta={fmt(self.eta)}, lam={fmt(self.lam)}, "
            f"P0={self.P0.tolist()!r}, Q={self.Q.tolist()!r}, w0={tuple(self.w0.tolist())!r})"
        )
