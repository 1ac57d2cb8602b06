"""Baseline controllers (snpd.control.baselines): hand-computed steps, invariants, batch = single."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snpd.control.baselines import SNPID, FixedPD, GradientNeuronPD
from snpd.errors import NonFiniteInputError, ParameterError
from snpd.control.neuron import SNPD

finite = st.floats(-1.0, 1.0, allow_nan=False)


def test_fixed_pd_by_hand():
    # eq (8) with fixed w = (kp, kd): u = kp e(k) + kd (e(k) - e(k-1)); first step x2 = 0 (e(-1) := e(0))
    n = FixedPD(3.0, 1.0)
    assert n.step(0.5) == pytest.approx(1.5)
    assert n.step(0.4) == pytest.approx(3.0 * 0.4 + 1.0 * (0.4 - 0.5))
    assert n.w.tolist() == [3.0, 1.0]
    assert np.all(n.P == 0) and n.P.shape == (2, 2)
    assert n.w0.tolist() == [3.0, 1.0] and n.P0.shape == (2, 2)
    n.reset()
    assert n.step(0.4) == pytest.approx(1.2)  # forgot e(k-1)


def test_gradient_pd_by_hand():
    # w(k+1) = max(0, w(k) + eta e(k) x(k)), x = (e, e - e_prev), eqs (6)-(8)
    n = GradientNeuronPD(eta=1.0)
    assert n.step(0.5) == 0.0  # w(0) = 0
    assert n.w == pytest.approx([0.25, 0.0])  # 0 + 1 * 0.5 * (0.5, 0)
    u = n.step(0.4)  # x = (0.4, -0.1)
    assert u == pytest.approx(0.25 * 0.4)
    assert n.w == pytest.approx([0.25 + 0.16, 0.0])  # w2 = max(0, 0 - 0.04)


def test_gradient_pd_normalized_by_hand():
    n = GradientNeuronPD(eta=0.5, w0=(1.0, 1.0), normalized=True, eps=0.01)
    n.step(0.1)  # x = (0.1, 0): w += 0.5 * 0.1 * x / (0.01 + 0.01)
    assert n.w == pytest.approx([1.0 + 0.5 * 0.1 * 0.1 / 0.02, 1.0])


def test_snpid_by_hand():
    # x = (e, e - e_prev, s), s = clip(s + e, +-i_max); EKF eqs (9)-(11) with H = x (eq 12)
    n = SNPID(i_max=0.3)
    assert n.step(0.2) == 0.0
    # H = (0.2, 0, 0.2), P = I: H^T P H = 0.08, K = H / 0.081                      (9)
    K = np.array([0.2, 0.0, 0.2]) / 0.081
    assert n.w_full == pytest.approx(0.1 * K * 0.2, rel=1e-12)  # (10), w(0) = 0
    P1 = np.eye(3) - np.outer(K, [0.2, 0.0, 0.2]) + 0.01 * np.eye(3)  # (11)
    assert n.P_full == pytest.approx(P1, rel=1e-12)
    assert n.w == pytest.approx(n.w_full[:2]) and n.w_i == pytest.approx(n.w_full[2])
    assert n.P == pytest.approx(P1[:2, :2])
    w = n.w_full.copy()
    u = n.step(0.2)  # s = clip(0.4) = 0.3: the anti-windup clamp
    assert n.integral == pytest.approx(0.3)
    assert u == pytest.approx(w[0] * 0.2 + w[1] * 0.0 + w[2] * 0.3)


def test_snpid_without_integral_is_the_snpd():
    # with the integral clamped to nothing the SNPID's (P, D) part is the SNPD of eqs (5)-(12)
    a, b = SNPID(i_max=1e-300), SNPD()
    for e in [0.3, 0.25, 0.1, -0.05, 0.02]:
        assert a.step(e) == pytest.approx(b.step(e), rel=1e-12, abs=1e-300)
    assert a.w == pytest.approx(b.w, rel=1e-12)
    assert a.P == pytest.approx(b.P, rel=1e-12)


@pytest.mark.parametrize("make", [lambda: FixedPD(2.0, 0.5), lambda: GradientNeuronPD(0.7), lambda: SNPID(i_max=0.05)])
def test_batch_equals_single(make):
    rng = np.random.default_rng(3)
    errors = rng.normal(0, 0.1, size=(40, 3))
    active = rng.random((40, 3)) > 0.2
    batch = make()
    singles = [make() for _ in range(3)]
    for k in range(40):
        ub = batch.step(errors[k], active[k])
        for i, s in enumerate(singles):
            if active[k, i]:
                assert s.step(errors[k, i]) == ub[i]
            else:
                assert np.isnan(ub[i])
    for i, s in enumerate(singles):
        assert np.array_equal(batch.w[i], s.w)
        assert np.array_equal(batch.P[i], s.P)


@settings(max_examples=40, deadline=None)
@given(st.lists(finite, min_size=1, max_size=60), st.floats(0.01, 5.0))
def test_weights_never_negative_and_finite(errors, eta):
    for n in (GradientNeuronPD(eta), GradientNeuronPD(eta, normalized=True), SNPID(eta=min(eta, 1.0)), FixedPD(1.0, 0.1)):
        for e in errors:
            u = n.step(e)
            assert np.isfinite(u)
            assert np.all(n.w >= 0) and np.all(n.w_full >= 0)
            assert np.all(np.isfinite(n.P))


@pytest.mark.parametrize("bad", [
    lambda: FixedPD(-1.0), lambda: FixedPD(1.0, float("nan")), lambda: FixedPD("a"),
    lambda: GradientNeuronPD(0.0), lambda: GradientNeuronPD(1.0, w0=(1.0,)), lambda: GradientNeuronPD(1.0, lam=1.0),
    lambda: SNPID(i_max=0.0), lambda: SNPID(P0=np.eye(2)), lambda: SNPID(w0=(0.0, -1.0, 0.0)), lambda: SNPID(R=0.0),
    lambda: SNPID(Q=-np.eye(3)),
])
def test_bad_parameters_raise_parameter_error(bad):
    with pytest.raises(ParameterError):
        bad()


def test_unknown_keyword_and_nonfinite_error():
    with pytest.raises(TypeError):
        FixedPD(1.0, kq=2.0)
    n = SNPID()
    n.step(0.1)
    w = n.w_full.copy()
    with pytest.raises(NonFiniteInputError):
        n.step(float("nan"))
    assert np.array_equal(n.w_full, w)


@pytest.mark.parametrize("make", [
    lambda: FixedPD(3.0, 1.0), lambda: FixedPD([1.0, 2.0], 0.5),
    lambda: GradientNeuronPD(0.7, w0=(0.5, 0.1), lam=0.01, normalized=True, eps=1e-3),
    lambda: SNPID(R=2e-3, eta=0.2, lam=0.0, P0=2 * np.eye(3), w0=(0.1, 0.0, 0.2), i_max=0.01),
])
def test_repr_round_trips(make):
    n = make()
    m = eval(repr(n), {"FixedPD": FixedPD, "GradientNeuronPD": GradientNeuronPD, "SNPID": SNPID})
    assert repr(m) == repr(n)
    for e in (0.2, 0.1, -0.05):  # and it is the same controller
        assert np.array_equal(m.step(e), n.step(e))
    assert np.array_equal(m.w_full, n.w_full) and np.array_equal(m.P_full, n.P_full)
