"""Single-neuron PD controller trained online by a regularized EKF (paper Sec. 3, eqs 5-12).

The math is written once, on components: :func:`input_components` (eqs 6-7), :func:`pd_output`
(eq 8) and :func:`ekf_components` (eqs 9-12 and the clamp) take tuples of components, which are
numpy arrays of any batch shape or, compiled by :mod:`snpd.sim.compiled`, scalars, for any number
of weights (the SNPD has two, the SNPID baseline three). :func:`neuron_inputs`,
:func:`neuron_output` and :func:`ekf_update` apply them to arrays whose last axis holds the
components.

:class:`Neuron` holds what every neuron controller of this package keeps between control steps
(``e(k-1)``, the first-step rule, the ``active`` mask, ``k``, ``u``); :class:`SNPD` is the paper's.

Shapes, for a batch shape ``B`` (``()`` for a single neuron):
error ``e``: ``B``; weights ``w``: ``B + (2,)``; covariance ``P``, ``Q``: ``B + (2, 2)``;
``R``, ``eta``, ``lam``: scalars or broadcastable to ``B``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from snpd.checks import number_array
from snpd.elementwise import dot, select, with_item
from snpd.errors import NonFiniteInputError, ParameterError

__all__ = [
    "Neuron", "SNPD", "input_components", "previous_error", "pd_output", "ekf_components", "neuron_inputs",
    "neuron_output", "ekf_update", "check_psd", "validate_neuron_params", "param_repr",
]


def input_components(e: Any, e_prev: Any) -> tuple[Any, Any]:
    """Eqs (6)-(7) on components: ``x1 = e(k)``, ``x2 = e(k) - e(k-1)``."""
    return e, e - e_prev


def previous_error(e: Any, e_prev: Any, started: Any) -> Any:
    """``e(k-1)`` of eq (7): the last error of an element that has stepped before, else ``e(k)``
    itself, so that ``x2 = 0`` on its first step (the derivative input does not kick)."""
    return select(started, e_prev, e)


def pd_output(w: tuple, x: tuple) -> Any:
    """Eq (8) on component tuples: ``u(k) = w1(k) x1(k) + w2(k) x2(k)`` (``+ w3 x3`` for the SNPID)."""
    return dot(w, x)


def ekf_components(w: tuple, P: tuple, x: tuple, e: Any, R: Any, eta: Any, lam: Any, Q: tuple) -> tuple[tuple, tuple, tuple]:
    """One regularized EKF training step on components, eqs (9)-(11) with the clamp of Sec. 3::

        K  = P H (R + H^T P H)^-1            (9)
        w+ = max(0, (1 - lam) w + eta K e)   (10) and the clamp
        P+ = P - K H^T P + Q                 (11)
        H  = x                               (12): the output is linear in the weights

    ``w``, ``x`` are tuples of ``n`` components, ``P``, ``Q`` tuples of ``n`` rows of ``n``; each
    component a numpy array (any batch shape) or, compiled, a scalar. Returns ``(w+, P+, K)`` in
    the same form. Every sum runs left to right, ``(P H)_i = P_i1 H_1 + P_i2 H_2 + ...``, so the two
    engines and every batch shape give the same bits.
    """
    n = len(w)
    H = x
    PH = H  # P H and H^T P: tuples of n components, filled in below
    HP = H
    for i in range(n):
        PH = with_item(PH, i, dot(P[i], H))
        hp = H[0] * P[0][i]  # column i of P: (H^T P)_i = H_1 P_1i + H_2 P_2i + ...
        for m in range(1, n):
            hp = hp + H[m] * P[m][i]
        HP = with_item(HP, i, hp)
    s = R + dot(H, PH)  # R + H^T P H: one number per neuron, so the inverse is a division
    g = eta * e
    K, w_next, P_next = PH, w, P
    for i in range(n):
        K = with_item(K, i, PH[i] / s)
        w_next = with_item(w_next, i, np.maximum((1.0 - lam) * w[i] + g * K[i], 0.0))
        row = P[i]
        for j in range(n):
            row = with_item(row, j, P[i][j] - K[i] * HP[j] + Q[i][j])
        P_next = with_item(P_next, i, row)
    return w_next, P_next, K


def _parts(a: np.ndarray) -> tuple:
    return tuple(a[..., i] for i in range(a.shape[-1]))


def _rows(M: np.ndarray) -> tuple:
    return tuple(_parts(M[..., i, :]) for i in range(M.shape[-2]))


def _stack(parts: tuple) -> np.ndarray:
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def neuron_inputs(e: Any, e_prev: Any) -> np.ndarray:
    """Inputs of the neuron, eqs (6)-(7), as an array ``e.shape + (2,)``. This is also ``H(k)`` of
    eq (12), because the neuron output is linear in its weights."""
    return _stack(input_components(np.asarray(e, dtype=float), e_prev))


def neuron_output(w: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Eq (8) on arrays ``(..., n)``: ``u(k) = w(k)^T x(k)``."""
    return pd_output(_parts(w), _parts(x))


def ekf_update(
    w: np.ndarray, P: np.ndarray, H: np.ndarray, e: Any, R: Any, eta: Any, lam: Any, Q: Any,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`ekf_components` on arrays: weights and ``H`` ``(..., n)``, ``P`` and ``Q`` ``(..., n, n)``.
    Returns ``(w+, P+, K)``."""
    R, eta, lam = (np.asarray(v, dtype=float) for v in (R, eta, lam))
    w_next, P_next, K = ekf_components(_parts(w), _rows(P), _parts(H), e, R, eta, lam, _rows(np.asarray(Q, dtype=float)))
    n = len(P_next)
    flat = np.broadcast_arrays(*(p for row in P_next for p in row))
    P_out = np.stack(flat, axis=-1).reshape(flat[0].shape + (n, n))
    return _stack(w_next), P_out, _stack(K)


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


def leak(name: str, value: Any) -> np.ndarray:
    """The regularization gain (eq 10's lambda; the baselines' leak): finite, ``0 <= lam < 1``."""
    why = "must satisfy 0 <= lam < 1 (regularization gain)"
    arr = number_array(name, value, nonneg=True, reason=why)
    if np.any(arr >= 1):
        raise ParameterError(name, value, why)
    return arr


def validate_neuron_params(R: Any, eta: Any, lam: Any, P0: Any, Q: Any, w0: Any) -> dict[str, np.ndarray]:
    """Validate SNPD parameters; return them as float arrays. Raises :class:`ParameterError`.

    R > 0, eta > 0, 0 <= lam < 1 (each may be an array of per-run values); P0 symmetric positive
    definite 2x2; Q symmetric positive semi-definite 2x2; w0 two finite values >= 0.
    """
    out = {
        "R": number_array("R", R, positive=True, reason="must be finite and > 0 (variance of the error noise)"),
        "eta": number_array("eta", eta, positive=True, reason="must be finite and > 0 (learning rate)"),
        "lam": leak("lam", lam),
    }
    P0a = number_array("P0", P0)
    Qa = number_array("Q", Q)
    check_psd("P0", P0a, definite=True)
    check_psd("Q", Qa, definite=False)
    w0a = number_array("w0", w0, nonneg=True, reason="must be finite and >= 0 (the weights are clamped at zero)")
    if w0a.shape[-1:] != (2,):
        raise ParameterError("w0", w0, f"must have 2 entries (w1, w2), got shape {w0a.shape}")
    out.update(P0=P0a, Q=Qa, w0=w0a)
    return out


def param_repr(a: Any) -> str:
    """A parameter as the constructor takes it back: a float, or nested lists."""
    return repr(float(a)) if np.ndim(a) == 0 else repr(np.asarray(a).tolist())


def _broadcast(a: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return a if a.shape == shape else np.broadcast_to(a, shape)  # the state has it after the first step


class Neuron:
    """What every neuron controller of this package does between control steps.

    ``step(e, active=None)`` takes the error ``e(k)`` and returns the output ``u(k)``:

    * ``e`` may be a float or an array with leading batch dimensions; the state then broadcasts to
      one per element, and every element evolves independently. The batch shape is fixed by the
      first step until :meth:`reset`.
    * On an element's first step after construction or :meth:`reset`, ``e(k-1) := e(k)``
      (:func:`previous_error`): the derivative input does not kick on the first sample.
    * ``active`` (boolean, broadcastable to the batch shape) advances only some elements: the
      others keep their state exactly, as if ``step`` had not been called for them (their ``e``
      is ignored and may be NaN; their returned ``u`` is NaN).
    * A non-finite ``e`` of an active element raises :class:`NonFiniteInputError` and leaves the
      state untouched.

    ``k`` counts the steps, ``u`` is the last output. A subclass names its state in ``_state``
    (attribute, and how many trailing axes an element's value has: 1 for weights, 2 for a
    covariance, 0 for a number), gives its initial values in :meth:`_initial_state` and computes
    one step of every element in :meth:`_advance`.
    """

    _state: tuple[tuple[str, int], ...] = ()

    def _initial_state(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def _advance(self, e: np.ndarray, e_prev: np.ndarray, state: dict[str, np.ndarray]) -> tuple[Any, dict[str, np.ndarray]]:
        """``(u(k), next state)`` of every element, from ``e(k)``, ``e(k-1)`` and the state (each
        entry broadcast to the batch shape)."""
        raise NotImplementedError

    def reset(self) -> None:
        """Return to the initial state, and forget the previous error."""
        for name, value in self._initial_state().items():
            setattr(self, name, value)
        self.e_prev: np.ndarray | None = None
        self._started: np.ndarray | bool = False
        self.u: np.ndarray | float = 0.0
        self.k = 0

    def step(self, e: Any, active: Any = None) -> np.ndarray | float:
        """Advance one control step with the error ``e(k)``; return ``u(k)``, computed with the
        state of step k (afterwards the state is that of step k+1)."""
        e_arr = np.asarray(e, dtype=float)
        mask = None if active is None else np.asarray(active, dtype=bool)
        finite = np.isfinite(e_arr)
        if not np.all(finite if mask is None else finite | ~mask):
            raise NonFiniteInputError("e", e)
        held = {name: np.asarray(getattr(self, name)) for name, _ in self._state}
        shapes = [e_arr.shape] + [held[name].shape[:held[name].ndim - axes] for name, axes in self._state]
        batch = np.broadcast_shapes(*shapes, *([] if mask is None else [mask.shape]))
        if mask is not None:
            mask = np.broadcast_to(mask, batch)
            e_arr = np.where(mask, e_arr, 0.0)  # keeps the NaN of idle elements out of the arithmetic
        e_arr = _broadcast(e_arr, batch)
        e_prev = e_arr if self.e_prev is None else previous_error(e_arr, self.e_prev, self._started)
        state = {name: _broadcast(held[name], batch + held[name].shape[held[name].ndim - axes:])
                 for name, axes in self._state}
        u, nxt = self._advance(e_arr, e_prev, state)
        if mask is None:
            for name, _ in self._state:
                setattr(self, name, nxt[name])
            self.e_prev = np.array(e_arr)
            self._started = np.ones(batch, dtype=bool)
        else:
            for name, axes in self._state:
                setattr(self, name, np.where(mask.reshape(batch + (1,) * axes), nxt[name], state[name]))
            self.e_prev = np.where(mask, e_arr, e_prev)
            self._started = mask | self._started
            u = np.where(mask, u, np.nan)
        self.k += 1
        u = np.asarray(u)
        self.u = float(u) if u.ndim == 0 else u
        return self.u


class SNPD(Neuron):
    """Single-neuron PD controller whose gains are trained online by a regularized EKF.

    ``step(e)`` (:class:`Neuron`) takes the error ``e(k)`` (eq 5) and returns ``u(k)`` (eq 8),
    computed with the weights ``w(k)``; afterwards ``w`` is ``w(k+1)`` (eq 10, clamped), ``P`` is
    ``P(k+1)`` (eq 11), ``K`` is ``K(k)`` (eq 9) and ``x`` is ``x(k)`` (eqs 6-7).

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
        Initial weight-error covariance ``P(0)``. Default (``None``) the paper's identity.
    Q : (2, 2) array
        Weight process-noise covariance ``Q`` in eq (11). Default (``None``) the paper's 0.01 I.
    w0 : (w1, w2)
        Initial weights (proportional, derivative). The paper does not state them; 0 is our default.
    """

    _state = (("w", 1), ("P", 2), ("K", 1), ("x", 1))

    def __init__(self, R: Any = 1e-3, eta: Any = 0.1, lam: Any = 1e-3, P0: Any = None, Q: Any = None,
                 w0: Any = (0.0, 0.0)) -> None:
        p = validate_neuron_params(
            R, eta, lam, np.eye(2) if P0 is None else P0, 0.01 * np.eye(2) if Q is None else Q, w0
        )
        self.R, self.eta, self.lam = p["R"], p["eta"], p["lam"]
        self.P0, self.Q, self.w0 = p["P0"], p["Q"], p["w0"]
        self.reset()

    def _initial_state(self) -> dict[str, np.ndarray]:
        return {"w": self.w0.copy(), "P": self.P0.copy(), "K": np.zeros_like(self.w0), "x": np.zeros_like(self.w0)}

    def _advance(self, e, e_prev, state):
        x = neuron_inputs(e, e_prev)
        w, P, K = ekf_update(state["w"], state["P"], x, e, self.R, self.eta, self.lam, self.Q)
        return neuron_output(state["w"], x), {"w": w, "P": P, "K": K, "x": x}

    def __repr__(self) -> str:
        return (
            f"SNPD(R={param_repr(self.R)}, eta={param_repr(self.eta)}, lam={param_repr(self.lam)}, "
            f"P0={self.P0.tolist()!r}, Q={self.Q.tolist()!r}, w0={tuple(self.w0.tolist())!r})"
        )
