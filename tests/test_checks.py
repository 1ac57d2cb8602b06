"""snpd.checks: the shared argument checks, and the one angle wrap to (-pi, pi] (DESIGN.md)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from snpd import checks
from snpd.checks import wrap, wrap_angle
from snpd.errors import ParameterError

PI = math.pi
NAN, INF = float("nan"), float("inf")


# the formulas the single wrap replaced: the simulator's heading wrap (to [-pi, pi)), the vision
# package's, and the ROS twin's
def old_heading_wrap(a):
    return np.mod(a + np.pi, 2.0 * np.pi) - np.pi


def old_vision_wrap(a):
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def old_twin_wrap(a):
    return np.arctan2(np.sin(a), np.cos(a))


def angular_distance(a, b):
    d = abs(float(a) - float(b))
    return min(d, 2.0 * PI - d)


angles = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
inside = st.floats(-PI, PI, allow_nan=False, exclude_min=True)


# ---- the wrap ------------------------------------------------------------------------------------

@settings(max_examples=500, deadline=None)
@given(a=st.floats(allow_nan=False, allow_infinity=False))
def test_wrap_range_and_idempotent(a):
    w = float(wrap_angle(a))
    assert -PI < w <= PI
    assert float(wrap_angle(w)) == w


def test_wrap_endpoints():
    assert float(wrap_angle(PI)) == PI
    assert float(wrap_angle(-PI)) == PI  # the endpoint DESIGN.md excludes goes to the one it includes
    assert float(wrap_angle(0.0)) == 0.0
    np.testing.assert_allclose(wrap_angle([3 * PI, -3 * PI, 0.5 + 2 * PI, -0.5 - 2 * PI]), [PI, PI, 0.5, -0.5], atol=1e-15)
    assert wrap_angle([[PI, -PI]]).shape == (1, 2)


@settings(max_examples=500, deadline=None)
@given(a=inside)
def test_wrap_inside_moves_at_most_one_rounding(a):
    # mod(a + pi, 2 pi) - pi rounds a + pi once, by at most half a unit in the last place of 2 pi;
    # this is the formula every trajectory was computed with, so it stays, rounding and all
    w = float(wrap_angle(a))
    assert abs(w - a) <= 2.0 ** -51
    assert w == float((a + PI) - PI)


@pytest.mark.parametrize("a", [0.0, 0.5, -0.5, 1.25, -3.0, 3.0, 2.0 ** -20])
def test_wrap_exact_where_the_shift_by_pi_is(a):
    assert (a + PI) - PI == a
    assert float(wrap_angle(a)) == a


@settings(max_examples=500, deadline=None)
@given(a=angles)
def test_wrap_agrees_with_the_old_formulas(a):
    w = float(wrap_angle(a))
    old = float(old_heading_wrap(a))
    assert w == (PI if old == -PI else old)  # the same bits, but for the endpoint
    tol = 8 * np.spacing(abs(a) + 2 * PI)
    assert angular_distance(w, old_vision_wrap(a)) <= tol
    assert angular_distance(w, old_twin_wrap(a)) <= tol + 1e-15


def test_wrap_on_components_keeps_the_array():
    a = np.array([-PI, 0.25, 7.0])
    out = wrap(a)
    assert isinstance(out, np.ndarray) and out.shape == (3,)
    np.testing.assert_array_equal(out, wrap_angle(a.tolist()))


def test_compiled_wrap_matches_numpy_bit_for_bit():
    numba = pytest.importorskip("numba")
    import snpd.sim.compiled  # noqa: F401  (registers the scalar implementations)

    scalar = numba.njit(lambda x: wrap(x))
    rng = np.random.default_rng(3)
    values = np.concatenate([
        [-PI, PI, 0.0, -0.0, 2 * PI, -2 * PI, 3 * PI, -3 * PI, 4 * PI, np.nextafter(-PI, 0.0), np.nextafter(PI, 4.0)],
        rng.uniform(-PI, PI, 2000), rng.uniform(-50.0, 50.0, 2000), rng.uniform(-1e6, 1e6, 200),
    ])
    np.testing.assert_array_equal(np.array([scalar(float(v)) for v in values]), wrap(values))


# ---- the checks ----------------------------------------------------------------------------------

def rejects(fn, name, value, *args, **kwargs):
    with pytest.raises(ParameterError) as info:
        fn(name, value, *args, **kwargs)
    assert info.value.name == name and info.value.value is value
    assert str(info.value).startswith(f"{name}={value!r}: ")
    return str(info.value)


NOT_NUMBERS = [True, False, np.bool_(True), NAN, INF, -INF, "1.0", "abc", None, [1.0], np.array(1.0)]


@pytest.mark.parametrize("fn", [checks.number, checks.positive, checks.nonnegative, checks.fraction])
@pytest.mark.parametrize("bad", NOT_NUMBERS)
def test_scalar_checks_reject_non_numbers(fn, bad):
    rejects(fn, "robot.v_max", bad)


def test_number_accepts_and_converts():
    for good, f in ((1, 1.0), (-2.5, -2.5), (np.float32(0.5), 0.5), (np.int64(3), 3.0)):
        out = checks.number("x", good)
        assert type(out) is float and out == f
    assert checks.is_number(np.float64(1)) and not checks.is_number(True) and not checks.is_number("1")


def test_ranges():
    assert checks.positive("robot.v_max", 0.26) == 0.26
    assert "> 0" in rejects(checks.positive, "robot.v_max", 0.0)
    rejects(checks.positive, "robot.v_max", -1)
    assert checks.nonnegative("robot.wheel_time_constant", 0) == 0.0
    assert ">= 0" in rejects(checks.nonnegative, "robot.wheel_time_constant", -1e-9)
    assert checks.fraction("camera.drop_probability", 0.0) == 0.0
    assert "[0, 1)" in rejects(checks.fraction, "camera.drop_probability", 1.0)
    rejects(checks.fraction, "camera.drop_probability", -0.1)
    assert checks.fraction("slip", 1, closed_top=True) == 1.0
    assert "[0, 1]" in rejects(checks.fraction, "slip", 1.5, closed_top=True)
    # a caller's reason replaces the default text
    assert rejects(checks.positive, "camera.rate", 0, "must be a finite number > 0 (Hz)").endswith("(Hz)")


@pytest.mark.parametrize("bad", [True, np.bool_(False), 1.0, NAN, INF, "3", None, [1]])
def test_integer_rejects(bad):
    rejects(checks.integer, "robot.substeps", bad, 1)


def test_integer_bounds():
    assert checks.integer("n", np.int64(4), 1) == 4 and type(checks.integer("n", np.int64(4))) is int
    assert ">= 1" in rejects(checks.integer, "robot.substeps", 0, 1)
    assert "in [0, 3]" in rejects(checks.integer, "checks.max_hamming", 4, 0, maximum=3)
    rejects(checks.integer, "checks.max_hamming", -1, 0, maximum=3)
    assert "<= 5" in rejects(checks.integer, "k", 6, maximum=5)
    assert checks.integer("checks.max_hamming", 3, 0, maximum=3) == 3


@pytest.mark.parametrize("bad", [0, 1, 1.0, NAN, "true", "yes", None])
def test_boolean_rejects(bad):
    assert "true or false" in rejects(checks.boolean, "formation.chain", bad)


def test_boolean_accepts():
    assert checks.boolean("formation.chain", True) is True and checks.boolean("formation.chain", np.bool_(False)) is False


def test_choice():
    assert checks.choice("record", "full", ("full", "metrics")) == "full"
    assert "'full', 'metrics'" in rejects(checks.choice, "record", "ful", ("full", "metrics"))
    for bad in (True, NAN, INF, "0"):
        rejects(checks.choice, "latency", bad, (0, 1))  # True == 1, but a bool is not the option 1
    assert checks.choice("flag", True, (True, False)) is True
    assert rejects(checks.choice, "shape", "star", ("column",), "must be column (or give followers)").endswith("followers)")


@pytest.mark.parametrize("bad", [True, [0.1, True], "0.5", ["1", 2], [0.1, NAN], [INF], [[1.0, 2.0], [3.0]], None, {"a": 1}])
def test_number_array_rejects(bad):
    rejects(checks.number_array, "camera.noise_xy", bad)


def test_number_array():
    out = checks.number_array("P0", [[1, 0], [0, 1]])
    assert out.dtype == float and out.shape == (2, 2)
    assert checks.number_array("e", np.arange(3)).dtype == float
    assert checks.number_array("e", ()).shape == (0,)
    assert "> 0" in rejects(checks.number_array, "R", [1e-3, 0.0], positive=True)
    assert ">= 0" in rejects(checks.number_array, "w0", [0.0, -1.0], nonneg=True)
    why = "must be finite and >= 0 (standard deviation)"
    for bad in ([-1.0], [NAN], "x"):
        assert rejects(checks.number_array, "camera.noise_xy", bad, nonneg=True, reason=why).endswith(why)


@pytest.mark.parametrize("fn, n", [(checks.pose, 3), (checks.pair, 2)])
@pytest.mark.parametrize("bad_entry", [True, NAN, INF, "1", None])
def test_pose_and_pair_reject_bad_entries(fn, n, bad_entry):
    rejects(fn, "reference_tag.pose", [0.0] * (n - 1) + [bad_entry])


@pytest.mark.parametrize("fn, n", [(checks.pose, 3), (checks.pair, 2)])
def test_pose_and_pair(fn, n):
    good = fn("p", np.arange(n))
    assert good == tuple(float(i) for i in range(n)) and all(type(v) is float for v in good)
    for bad in ([0.0] * (n + 1), [0.0] * (n - 1), "abc", 1.0):
        rejects(fn, "p", bad)
