"""Leader-follower kinematics, paper Sec. 2, eqs (1)-(4); the formation controller of Sec. 4."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from snpd.checks import wrap_angle
from snpd.errors import NonFiniteInputError, ParameterError
from snpd.control.formation import (
    ControllerParams,
    FormationController,
    Limits,
    NeuronParams,
    follower_command,
    offset_point,
    offset_point_rate,
    relative_pose,
    saturate,
    world_pose,
)

coord = st.floats(-5.0, 5.0, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)
pose = st.tuples(coord, coord, angle).map(np.array)


def test_eq1_by_hand():
    # leader at (1, 2) facing +y; follower at (1, 1) facing +y is 1 m straight behind it
    rel = relative_pose([1.0, 2.0, math.pi / 2], [1.0, 1.0, math.pi / 2])
    np.testing.assert_allclose(rel, [-1.0, 0.0, 0.0], atol=1e-15)
    # follower to the leader's right (-x in the world), turned 90 deg clockwise relative to it
    rel = relative_pose([1.0, 2.0, math.pi / 2], [2.0, 2.0, 0.0])
    np.testing.assert_allclose(rel, [0.0, -1.0, -math.pi / 2], atol=1e-15)


def test_eq2_by_hand():
    xh, yh = offset_point(np.array([-1.0, 0.0, math.pi / 2]), 0.1)
    assert xh == pytest.approx(-1.0, abs=1e-15) and yh == pytest.approx(0.1)
    xh, yh = offset_point(np.array([-0.7, 0.0, 0.0]), 0.1)
    assert (xh, yh) == pytest.approx((-0.6, 0.0))  # the paper's reference x* = -0.6


@settings(max_examples=200, deadline=None)
@given(leader=pose, follower=pose)
def test_eq1_round_trip(leader, follower):
    rel = relative_pose(leader, follower)
    assert -math.pi < rel[2] <= math.pi
    back = world_pose(leader, rel)
    np.testing.assert_allclose(back[:2], follower[:2], atol=1e-9)
    assert abs(wrap_angle(back[2] - follower[2])) < 1e-9
    # the distance is frame independent
    assert math.hypot(rel[0], rel[1]) == pytest.approx(math.hypot(*(follower[:2] - leader[:2])), abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(rel=pose, u=st.tuples(coord, coord), lv=st.tuples(coord, coord), d=st.floats(0.02, 1.0))
def test_eq4_inverts_eq3(rel, u, lv, d):
    v, w = follower_command(np.array(u), rel, np.array(lv), d)
    dxh, dyh = offset_point_rate(rel, np.stack([v, w]), np.array(lv), d)
    assert dxh == pytest.approx(u[0], abs=1e-9)
    assert dyh == pytest.approx(u[1], abs=1e-9)


def _unicycle(p, v, w, h):
    return np.array([p[0] + v * math.cos(p[2]) * h, p[1] + v * math.sin(p[2]) * h, p[2] + w * h])


@settings(max_examples=100, deadline=None)
@given(leader=pose, follower=pose, fv=st.tuples(st.floats(-0.3, 0.3), st.floats(-2, 2)),
       lv=st.tuples(st.floats(-0.3, 0.3), st.floats(-2, 2)))
def test_eq3_matches_numerical_derivative(leader, follower, fv, lv):
    # central difference of eq (2) along the motion of both robots
    d, h = 0.1, 1e-6
    rates = offset_point_rate(relative_pose(leader, follower), np.array(fv), np.array(lv), d)
    plus = offset_point(relative_pose(_unicycle(leader, *lv, h), _unicycle(follower, *fv, h)), d)
    minus = offset_point(relative_pose(_unicycle(leader, *lv, -h), _unicycle(follower, *fv, -h)), d)
    for r, a, b in zip(rates, plus, minus):
        assert r == pytest.approx((a - b) / (2 * h), abs=1e-5)


def test_batch_kinematics_match_single():
    rng = np.random.default_rng(1)
    leaders, followers = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    u, lv = rng.normal(size=(50, 2)), rng.normal(size=(50, 2))
    rel = relative_pose(leaders, followers)
    v, w = follower_command(u, rel, lv, 0.1)
    for b in range(50):
        rb = relative_pose(leaders[b], followers[b])
        np.testing.assert_array_equal(rb, rel[b])
        vb, wb = follower_command(u[b], rb, lv[b], 0.1)
        assert vb == v[b] and wb == w[b]


@settings(max_examples=200, deadline=None)
@given(v=arrays(float, 5, elements=st.floats(allow_nan=True, allow_infinity=True)),
       w=arrays(float, 5, elements=st.floats(allow_nan=True, allow_infinity=True)),
       vmax=st.floats(0.01, 1.0), wmax=st.floats(0.01, 3.0))
def test_saturation_always_holds(v, w, vmax, wmax):
    vs, ws, clipped = saturate(v, w, vmax, wmax)
    assert np.all(np.abs(vs) <= vmax) and np.all(np.abs(ws) <= wmax)
    assert np.all(np.isfinite(vs)) and np.all(np.isfinite(ws))
    inside = np.isfinite(v) & np.isfinite(w) & (np.abs(v) <= vmax) & (np.abs(w) <= wmax)
    np.testing.assert_array_equal(vs[inside], v[inside])
    np.testing.assert_array_equal(clipped, ~inside)


def test_saturation_paper_limits():
    vs, ws, clipped = saturate(np.array([0.5, -0.1, 0.1]), np.array([0.0, -2.0, 0.3]), 0.2, 0.9)
    np.testing.assert_allclose(vs, [0.2, -0.1, 0.1])
    np.testing.assert_allclose(ws, [0.0, -0.9, 0.3])
    np.testing.assert_array_equal(clipped, [True, True, False])


def test_controller_errors_and_command_by_hand():
    # follower exactly at the reference, aligned with a leader driving straight at 0.1 m/s
    ctrl = FormationController(ControllerParams())
    leader = np.array([0.0, 0.0, 0.0])
    follower = np.array([-0.7, 0.0, 0.0])  # offset point at (-0.6, 0): e = 0
    out = ctrl.step(leader, follower, np.array([0.1, 0.0]))
    assert out.e_x == pytest.approx(0.0, abs=1e-15) and out.e_y == pytest.approx(0.0, abs=1e-15)
    assert out.v == pytest.approx(0.1) and out.w == pytest.approx(0.0)  # pure feedforward, eq (4)
    # 5 cm behind the reference: e_x = +0.05 drives the x neuron; u = 0 on the first step (w0 = 0)
    ctrl.reset()
    out = ctrl.step(leader, follower + [-0.05, 0, 0], np.array([0.1, 0.0]))
    assert out.e_x == pytest.approx(0.05)
    assert out.u_x == 0.0 and ctrl.neuron_x.w[0] > 0
    w1 = ctrl.neuron_x.w[0]
    out = ctrl.step(leader, follower + [-0.05, 0, 0], np.array([0.1, 0.0]))
    assert out.u_x == pytest.approx(w1 * 0.05)  # eq (8): same error, so x2 = 0
    assert out.v == pytest.approx(0.1 + w1 * 0.05)  # eq (4) with theta_ij = 0: v = u_x + v_i


def test_controller_saturates_and_reports_raw():
    ctrl = FormationController(ControllerParams(neuron_x=NeuronParams(w0=(50.0, 0.0)), limits=Limits(0.2, 0.9)))
    out = ctrl.step([0, 0, 0], [-2.0, 0, 0], [0.1, 0.0])
    assert out.v_raw > 0.2 and out.v == 0.2 and bool(out.saturated)


def test_controller_batch_of_followers_matches_single():
    rng = np.random.default_rng(5)
    leader = np.array([0.3, -0.2, 0.4])
    followers = leader + rng.normal(scale=0.3, size=(4, 3))
    batch = FormationController()
    singles = [FormationController() for _ in range(4)]
    for k in range(30):
        lv = np.array([0.1, 0.05 * math.sin(k)])
        out = batch.step(leader, followers, lv)
        for j, c in enumerate(singles):
            o = c.step(leader, followers[j], lv)
            assert o.v == out.v[j] and o.w == out.w[j]
        followers = followers + rng.normal(scale=0.005, size=(4, 3))


def test_controller_rejects_bad_input_without_changing_state():
    ctrl = FormationController()
    ctrl.step([0, 0, 0], [-0.7, 0.05, 0], [0.1, 0.0])
    w = ctrl.neuron_x.w.copy()
    with pytest.raises(NonFiniteInputError):
        ctrl.step([0, 0, np.nan], [-0.7, 0.05, 0], [0.1, 0.0])
    with pytest.raises(NonFiniteInputError):
        ctrl.step([0, 0, 0], [-0.7, 0.05, 0], [np.inf, 0.0])
    with pytest.raises(ParameterError, match="leader_velocity"):
        ctrl.step([0, 0, 0], [-0.7, 0.05, 0])
    with pytest.raises(ParameterError, match="follower_pose"):
        ctrl.step([0, 0, 0], [-0.7, 0.05], [0.1, 0.0])
    np.testing.assert_array_equal(ctrl.neuron_x.w, w)


def test_estimated_leader_velocity():
    ctrl = FormationController(ControllerParams(leader_velocity="estimated", velocity_filter_tau=0.05))
    dt, v, w = 1 / 30, 0.1, 0.2
    leader = np.array([0.0, 0.0, 0.0])
    for k in range(90):
        follower = world_pose(leader, [-0.7, 0.0, 0.0])
        out = ctrl.step(leader, follower, None, k * dt)
        leader = np.array([leader[0] + v * dt * math.cos(leader[2] + w * dt / 2),
                           leader[1] + v * dt * math.sin(leader[2] + w * dt / 2), leader[2] + w * dt])
    np.testing.assert_allclose(out.leader_velocity, [v, w], rtol=0.02)


@pytest.mark.parametrize("kwargs, name", [
    (dict(d=0.0), "controller.d"), (dict(d=-0.1), "controller.d"),
    (dict(reference=(float("nan"), 0.0)), "controller.reference"),
    (dict(leader_velocity="odometry"), "controller.leader_velocity"),
    (dict(d=True), "controller.d"), (dict(d="0.1"), "controller.d"),
    (dict(reference=(0.0, True)), "controller.reference"), (dict(reference=(0.0, 0.0, 0.0)), "controller.reference"),
    (dict(velocity_filter_tau=0), "controller.velocity_filter_tau"),
])
def test_controller_params_validated(kwargs, name):
    with pytest.raises(ParameterError) as info:
        ControllerParams(**kwargs)
    assert info.value.name == name


def test_limits_validated():
    with pytest.raises(ParameterError, match="limits.v_max"):
        Limits(v_max=0.0)
    with pytest.raises(ParameterError, match="limits.w_max"):
        Limits(w_max=float("inf"))
    with pytest.raises(ParameterError, match="limits.v_max=True"):
        Limits(v_max=True)
    assert Limits(v_max=1).v_max == 1.0 and isinstance(Limits(v_max=1).v_max, float)


@pytest.mark.parametrize("kwargs, name, text", [
    (dict(R=0.0), "R", "> 0 (variance of the error noise)"), (dict(R=True), "R", "variance"),
    (dict(eta=-0.1), "eta", "learning rate"), (dict(lam=1.0), "lam", "0 <= lam < 1"),
    (dict(lam=float("nan")), "lam", "0 <= lam < 1"), (dict(w0=(0.0, -1.0)), "w0", "clamped at zero"),
    (dict(w0=(0.0, 0.0, 0.0)), "w0", "2 entries"), (dict(P0=((1.0, 0.0), (0.0, "1"))), "P0", "numbers"),
    (dict(Q=((0.01, 0.5), (0.0, 0.01))), "Q", "symmetric"),
])
def test_neuron_params_validated(kwargs, name, text):
    with pytest.raises(ParameterError) as info:
        NeuronParams(**kwargs)
    assert info.value.name == name and text in str(info.value)
