"""SNPD neuron and its regularized EKF training: paper Sec. 3, eqs (5)-(12)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snpd.errors import NonFiniteInputError, ParameterError
from snpd.control.neuron import SNPD, ekf_update, neuron_inputs, neuron_output

PAPER = dict(R=1e-3, eta=0.1, lam=1e-3, P0=np.eye(2), Q=0.01 * np.eye(2), w0=(0.0, 0.0))


def scalar_reference_step(w, P, e, e_prev, R, eta, lam, Q):
    """Eqs (6)-(12) written out element by element in plain floats, as one would by hand."""
    x1, x2 = e, e - e_prev  # (6), (7)
    u = w[0] * x1 + w[1] * x2  # (8)
    H = (x1, x2)  # (12)
    PH = (P[0][0] * H[0] + P[0][1] * H[1], P[1][0] * H[0] + P[1][1] * H[1])
    s = R + H[0] * PH[0] + H[1] * PH[1]
    K = (PH[0] / s, PH[1] / s)  # (9)
    w_new = [max(0.0, (1 - lam) * w[i] + eta * K[i] * e) for i in range(2)]  # (10) + clamp
    HtP = (H[0] * P[0][0] + H[1] * P[1][0], H[0] * P[0][1] + H[1] * P[1][1])
    P_new = [[P[i][j] - K[i] * HtP[j] + Q[i][j] for j in range(2)] for i in range(2)]  # (11)
    return u, w_new, P_new, K


def test_first_step_by_hand():
    # e = 0.5 on the first step: x2 = 0 (no derivative kick), u = 0 with w(0) = 0.
    # H = [0.5, 0], H^T P H = 0.25, K = [0.5 / 0.251, 0]                          (9)
    # w1 = 0.999 * 0 + 0.1 * (0.5 / 0.251) * 0.5 = 0.0996015936...                  (10)
    # P11 = 1 - (0.5 / 0.251) * 0.5 + 0.01, P22 = 1 + 0.01, P12 = 0                 (11)
    n = SNPD(**PAPER)
    u = n.step(0.5)
    assert u == 0.0
    assert n.K == pytest.approx([0.5 / 0.251, 0.0], rel=1e-15)
    assert n.w == pytest.approx([0.1 * (0.5 / 0.251) * 0.5, 0.0], rel=1e-14)
    assert n.w[0] == pytest.approx(0.0996015936254980, rel=1e-12)
    assert n.P == pytest.approx(np.array([[1 - 0.25 / 0.251 + 0.01, 0.0], [0.0, 1.01]]), rel=1e-14)
    assert n.P[0, 0] == pytest.approx(0.0139840637450199, rel=1e-12)


def test_second_step_by_hand():
    # continuing from the first step: e = 0.3, so x1 = 0.3, x2 = 0.3 - 0.5 = -0.2
    n = SNPD(**PAPER)
    n.step(0.5)
    w1 = 0.0996015936254980
    u = n.step(0.3)
    assert u == pytest.approx(w1 * 0.3, rel=1e-12)  # (8) with w2 = 0
    P11 = 0.0139840637450199
    PH = np.array([P11 * 0.3, 1.01 * -0.2])
    s = 1e-3 + 0.3 * PH[0] + -0.2 * PH[1]
    K = PH / s
    assert s == pytest.approx(0.04265856574, rel=1e-9)
    assert n.K == pytest.approx(K, rel=1e-12)
    expected_w = np.maximum(0.0, 0.999 * np.array([w1, 0.0]) + 0.1 * K * 0.3)
    assert n.w == pytest.approx(expected_w, rel=1e-12)
    # K2 < 0 here, so the derivative weight would go negative: the clamp of Sec. 3 holds it at 0
    assert K[1] < 0 and n.w[1] == 0.0


def test_long_sequence_matches_scalar_reference():
    rng = np.random.default_rng(3)
    errors = 0.2 * rng.standard_normal(300)
    n = SNPD(R=2e-3, eta=0.2, lam=5e-3, P0=[[2.0, 0.3], [0.3, 1.0]], Q=[[0.02, 0.001], [0.001, 0.01]], w0=(0.5, 0.1))
    w, P, e_prev = [0.5, 0.1], [[2.0, 0.3], [0.3, 1.0]], None
    Q = [[0.02, 0.001], [0.001, 0.01]]
    for e in errors:
        u_ref, w, P, K = scalar_reference_step(w, P, float(e), float(e) if e_prev is None else e_prev, 2e-3, 0.2, 5e-3, Q)
        e_prev = float(e)
        assert n.step(e) == pytest.approx(u_ref, rel=1e-12, abs=1e-15)
        np.testing.assert_allclose(n.w, w, rtol=1e-11, atol=1e-14)
        np.testing.assert_allclose(n.P, P, rtol=1e-11, atol=1e-14)
        np.testing.assert_allclose(n.K, K, rtol=1e-11, atol=1e-14)


def test_functional_core_pieces():
    x = neuron_inputs(np.array([0.4, -0.1]), np.array([0.1, 0.2]))
    np.testing.assert_allclose(x, [[0.4, 0.3], [-0.1, -0.3]])  # eqs (6), (7)
    assert neuron_output(np.array([2.0, 3.0]), np.array([0.4, 0.3])) == pytest.approx(2 * 0.4 + 3 * 0.3)  # (8)
    w, P, K = ekf_update(np.array([1.0, 1.0]), np.eye(2), np.array([1.0, 0.0]), 1.0, 1.0, 1.0, 0.5, np.zeros((2, 2)))
    # K = [1/2, 0]; w = 0.5 * 1 + 1 * 0.5 * 1 = 1.0, w2 = 0.5; P11 = 1 - 0.5 = 0.5
    np.testing.assert_allclose(K, [0.5, 0.0])
    np.testing.assert_allclose(w, [1.0, 0.5])
    np.testing.assert_allclose(P, [[0.5, 0.0], [0.0, 1.0]])


def random_ekf_inputs(n, B=50, seed=3):
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(B, n, n))
    P = A @ np.swapaxes(A, -1, -2) + 0.1 * np.eye(n)
    w, H, e = rng.uniform(0, 2, size=(B, n)), rng.normal(size=(B, n)), rng.normal(size=B)
    return w, P, H, e, rng.uniform(0, 0.01, size=B)


def test_two_weight_step_keeps_its_operation_order():
    # both engines and every published number rest on this order of eqs (9)-(11), to the last bit
    w, P, H, e, lam = random_ekf_inputs(2)
    R, eta, Q = 1e-3, 0.1, np.array([[0.01, 0.002], [0.002, 0.02]])
    x1, x2 = H[:, 0], H[:, 1]
    ph = [P[:, i, 0] * x1 + P[:, i, 1] * x2 for i in range(2)]
    s = R + (x1 * ph[0] + x2 * ph[1])
    K = [ph[i] / s for i in range(2)]
    w_want = [np.maximum((1.0 - lam) * w[:, i] + (eta * e) * K[i], 0.0) for i in range(2)]
    hp = [x1 * P[:, 0, j] + x2 * P[:, 1, j] for j in range(2)]
    P_want = [[P[:, i, j] - K[i] * hp[j] + Q[i, j] for j in range(2)] for i in range(2)]
    w_got, P_got, K_got = ekf_update(w, P, H, e, R, eta, lam, Q)
    np.testing.assert_array_equal(K_got, np.stack(K, axis=-1))
    np.testing.assert_array_equal(w_got, np.stack(w_want, axis=-1))
    np.testing.assert_array_equal(P_got, np.stack([np.stack(r, axis=-1) for r in P_want], axis=-2))
    assert np.any(w_got == 0.0) and np.any(w_got > 0.0)  # the clamp was exercised, and not everywhere


def test_three_weights_follow_the_matrix_equations():
    # the SNPID's three weights through the same function: eqs (9)-(11) in matrix form, by numpy
    w, P, H, e, lam = random_ekf_inputs(3)
    R, eta, Q = 1e-3, 0.1, 0.01 * np.eye(3)
    PH = P @ H[..., None]  # (B, 3, 1)
    K = PH[..., 0] / (R + (H[:, None, :] @ PH)[:, 0])  # (9)
    w_want = np.maximum((1.0 - lam)[:, None] * w + (eta * e)[:, None] * K, 0.0)  # (10) and the clamp
    P_want = P - K[..., None] * (H[:, None, :] @ P) + Q  # (11)
    w_got, P_got, K_got = ekf_update(w, P, H, e, R, eta, lam, Q)
    assert w_got.shape == (50, 3) and P_got.shape == (50, 3, 3) and K_got.shape == (50, 3)
    np.testing.assert_allclose(K_got, K, rtol=1e-12)
    np.testing.assert_allclose(w_got, w_want, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(P_got, P_want, rtol=1e-12, atol=1e-14)
    assert np.any(w_got == 0.0)


def test_reset_restores_initial_state():
    n = SNPD(**PAPER)
    for e in (0.3, 0.1, -0.2):
        n.step(e)
    n.reset()
    np.testing.assert_array_equal(n.w, [0.0, 0.0])
    np.testing.assert_array_equal(n.P, np.eye(2))
    assert n.step(0.5) == 0.0 and n.w[0] == pytest.approx(0.0996015936254980, rel=1e-12)


def test_repr_round_trips():
    n = SNPD(R=2e-3, eta=0.3, lam=0.0, P0=np.eye(2), Q=0.02 * np.eye(2), w0=(1.0, 0.5))
    m = eval(repr(n), {"SNPD": SNPD})
    assert repr(m) == repr(n)


@pytest.mark.parametrize(
    "kwargs, name",
    [
        (dict(R=0.0), "R"),
        (dict(R=-1e-3), "R"),
        (dict(eta=0.0), "eta"),
        (dict(lam=-0.1), "lam"),
        (dict(lam=1.0), "lam"),
        (dict(lam=float("nan")), "lam"),
        (dict(P0=[[1.0, 0.5], [0.0, 1.0]]), "P0"),  # not symmetric
        (dict(P0=[[1.0, 0.0], [0.0, 0.0]]), "P0"),  # only semi-definite
        (dict(P0=np.eye(3)), "P0"),
        (dict(Q=[[0.01, 0.0], [0.0, -0.01]]), "Q"),
        (dict(w0=(-0.1, 0.0)), "w0"),
        (dict(w0=(float("inf"), 0.0)), "w0"),
        (dict(w0=(1.0,)), "w0"),
        (dict(R="abc"), "R"),
    ],
)
def test_bad_parameters_are_named(kwargs, name):
    with pytest.raises(ParameterError) as info:
        SNPD(**{**PAPER, **kwargs})
    assert info.value.name == name
    assert str(info.value).startswith(f"{name}=")


def test_semi_definite_Q_is_accepted():
    SNPD(**{**PAPER, "Q": np.zeros((2, 2))})


def test_unknown_keyword_rejected():
    with pytest.raises(TypeError, match="lamda"):
        SNPD(lamda=0.1)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), np.array([0.1, np.nan])])
def test_non_finite_error_raises_and_leaves_state(bad):
    n = SNPD(**PAPER)
    n.step(np.array([0.2, 0.1]))
    w, P = n.w.copy(), n.P.copy()
    with pytest.raises(NonFiniteInputError):
        n.step(bad)
    np.testing.assert_array_equal(n.w, w)
    np.testing.assert_array_equal(n.P, P)
    n.step(np.array([0.1, 0.1]))
    assert np.all(np.isfinite(n.w))


finite_errors = st.lists(st.floats(-5.0, 5.0, allow_nan=False), min_size=1, max_size=200)


@settings(max_examples=60, deadline=None)
@given(errors=finite_errors, lam=st.floats(0.0, 0.5), eta=st.floats(1e-3, 2.0), R=st.floats(1e-6, 10.0))
def test_weights_never_negative_and_finite(errors, lam, eta, R):
    n = SNPD(R=R, eta=eta, lam=lam)
    for e in errors:
        u = n.step(e)
        assert math.isfinite(u)
        assert np.all(n.w >= 0.0)
        assert np.all(np.isfinite(n.w)) and np.all(np.isfinite(n.P)) and np.all(np.isfinite(n.K))


@settings(max_examples=40, deadline=None)
@given(
    errors=st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=50, max_size=400),
    lam=st.floats(1e-3, 0.2),
)
def test_regularized_weights_bounded_by_fixed_point(errors, lam):
    # w(k+1) <= (1 - lam) w(k) + eta |K e|, so w never exceeds max(w0, eta * max|K e| / lam): eq (10)
    n = SNPD(R=1e-3, eta=0.1, lam=lam, w0=(0.2, 0.1))
    bound_drive = 0.0
    for e in errors:
        n.step(e)
        bound_drive = max(bound_drive, float(np.max(np.abs(n.K * e))))
        assert np.all(n.w <= max(0.2, 0.1 * bound_drive / lam) + 1e-12)


def test_unregularized_weight_grows_without_bound_regularized_settles():
    # a persistent error (as from measurement noise) keeps pushing w1 up, eq (10) with lambda = 0
    rng = np.random.default_rng(0)
    errors = 0.01 + 0.002 * rng.standard_normal(20000)
    free, reg = SNPD(**{**PAPER, "lam": 0.0}), SNPD(**PAPER)
    w_free, w_reg = [], []
    for e in errors:
        free.step(e)
        reg.step(e)
        w_free.append(free.w[0])
        w_reg.append(reg.w[0])
    w_free, w_reg = np.array(w_free), np.array(w_reg)
    assert w_free[-1] > 1.8 * w_free[len(w_free) // 2] > 0  # still growing (about linearly) at the end
    assert abs(w_reg[-1] - w_reg[-5000]) < 0.05 * w_reg[-1]  # settled
    assert w_free[-1] > 10 * w_reg[-1]


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), batch=st.integers(1, 6), steps=st.integers(1, 60))
def test_batch_and_single_paths_agree_exactly(seed, batch, steps):
    # an element outside `active` keeps its state exactly (and returns NaN): as if it had not stepped
    rng = np.random.default_rng(seed)
    errors = 0.3 * rng.standard_normal((steps, batch))
    active = rng.random((steps, batch)) > 0.3
    errors[~active] = np.nan  # ignored
    lam = rng.uniform(0, 0.01, batch)
    eta = rng.uniform(0.01, 0.5, batch)
    batched = SNPD(R=1e-3, eta=eta, lam=lam)
    singles = [SNPD(R=1e-3, eta=eta[b], lam=lam[b]) for b in range(batch)]
    for k in range(steps):
        u = batched.step(errors[k], active[k])
        for b, n in enumerate(singles):
            if active[k, b]:
                assert n.step(errors[k, b]) == u[b]
            else:
                assert np.isnan(u[b])
            np.testing.assert_array_equal(n.w, batched.w[b])
            np.testing.assert_array_equal(n.P, batched.P[b])
            np.testing.assert_array_equal(n.K, batched.K[b])
            np.testing.assert_array_equal(n.x, batched.x[b])
