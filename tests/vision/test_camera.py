"""Camera model: paper intrinsics (Sec. 5), distortion round trip, camera_info loading, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from snpd.errors import ParameterError
from snpd.checks import wrap_angle
from snpd.vision import PinholeCamera, check_transform, invert_transform, look_at, matrix_to_planar, planar_to_matrix


def test_defaults_are_the_papers_intrinsics():
    # Sec. 5: f = 623.71, Cu = 317.97864, Cv = 257.93234
    cam = PinholeCamera()
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (623.71, 623.71, 317.97864, 257.93234)
    assert (cam.width, cam.height) == (640, 480)


@pytest.mark.usefixtures("needs_opencv")
def test_undistort_inverts_distort():
    cam = PinholeCamera(distortion=(-0.05, 0.01, 0.001, -0.0005, 0.0))
    rng = np.random.default_rng(0)
    xn = rng.uniform(-0.6, 0.6, (500, 2))
    uv = cam.normalized_to_pixels(xn)
    np.testing.assert_allclose(cam.undistort_pixels(uv), xn, atol=1e-9)


@pytest.mark.usefixtures("needs_opencv")
def test_project_matches_opencv():
    import cv2

    cam = PinholeCamera(distortion=(-0.05, 0.01, 0.001, -0.0005, 0.002))
    P = np.array([[0.3, -0.2, 2.0], [-0.5, 0.4, 1.8], [0.0, 0.0, 2.2]])
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), cam.K, cam.dist)
    np.testing.assert_allclose(cam.project(P), ref.reshape(-1, 2), atol=1e-9)


def test_camera_calibration_yaml(tmp_path):
    # the layout written by ROS camera_calibration (ost.yaml)
    data = {"image_width": 640, "image_height": 480, "camera_name": "overhead",
            "camera_matrix": {"rows": 3, "cols": 3, "data": [600.0, 0, 321.5, 0, 601.0, 239.5, 0, 0, 1]},
            "distortion_model": "plumb_bob",
            "distortion_coefficients": {"rows": 1, "cols": 5, "data": [-0.1, 0.02, 0.0, 0.0, 0.0]}}
    f = tmp_path / "ost.yaml"
    f.write_text(yaml.safe_dump(data))
    cam = PinholeCamera.from_camera_info(str(f))
    assert (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height) == (600.0, 601.0, 321.5, 239.5, 640, 480)
    assert cam.distortion == (-0.1, 0.02, 0.0, 0.0, 0.0)
    # the CameraInfo message layout, and the round trip through camera_info()
    again = PinholeCamera.from_camera_info(cam.camera_info())
    assert again == cam
    for k in ([600.0, 0, 321.5, 0, 601.0, 239.5, 0, 0], [600.0, 0, 321.5, 0, 601.0, 239.5, 0, 0, float("nan")]):
        with pytest.raises(ParameterError, match=r"camera_info\.k"):
            PinholeCamera.from_camera_info({"width": 640, "height": 480, "k": k})


def test_project_config_keys():
    cam = PinholeCamera.from_config({"fx": 500, "cx": 320, "cy": 240, "width": 640, "height": 480})
    assert cam.fy == 500
    with pytest.raises(ParameterError, match=r"camera\.fz"):
        PinholeCamera.from_config({"fz": 500})


@pytest.mark.parametrize("kw,name", [({"fx": 0}, "camera.fx"), ({"fy": -1}, "camera.fy"), ({"cx": float("nan")}, "camera.cx"),
                                     ({"width": 0}, "camera.width"), ({"distortion": [1, 2, 3]}, "camera.distortion"),
                                     ({"fx": "abc"}, "camera.fx"), ({"fx": "600"}, "camera.fx"), ({"cx": True}, "camera.cx"),
                                     ({"width": 640.0}, "camera.width"), ({"height": True}, "camera.height"),
                                     ({"distortion": [0.0, 0.0, 0.0, float("inf")]}, "camera.distortion"),
                                     ({"distortion": [0.0, 0.0, 0.0, True]}, "camera.distortion")])
def test_bad_intrinsics_name_the_key(kw, name):
    with pytest.raises(ParameterError) as e:
        PinholeCamera.from_config(kw)
    assert e.value.name == name and name in str(e.value)


def test_non_rotation_world_from_camera_rejected():
    T = np.eye(4)
    T[:3, :3] *= 2.0
    with pytest.raises(ParameterError, match="not a rotation"):
        check_transform("camera.world_from_camera", T)
    M = np.eye(4)
    M[0, 0] = -1.0  # a reflection: orthonormal but det -1
    with pytest.raises(ParameterError, match="not a rotation"):
        check_transform("camera.world_from_camera", M)
    with pytest.raises(ParameterError, match="4x4"):
        check_transform("camera.world_from_camera", np.zeros((3, 4)))
    for bad in ([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, "2"], [0, 0, 0, 1]], np.diag([1.0, 1.0, 1.0, np.nan])):
        with pytest.raises(ParameterError, match="camera.world_from_camera"):
            check_transform("camera.world_from_camera", bad)
    given = np.eye(4)
    check_transform("camera.world_from_camera", given)[0, 0] = 5.0
    assert given[0, 0] == 1.0  # the caller's matrix is never modified


def test_look_at_is_a_rigid_transform_looking_down():
    T = look_at((0.1, 0.2, 2.0), (0.1, 0.2, 0.0))
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    np.testing.assert_allclose(R[:, 2], [0, 0, -1], atol=1e-12)   # optical axis down
    np.testing.assert_allclose(R[:, 0], [1, 0, 0], atol=1e-12)    # image right = world +x
    np.testing.assert_allclose(T @ invert_transform(T), np.eye(4), atol=1e-12)


@settings(max_examples=100, deadline=None)
@given(st.floats(-10, 10), st.floats(-10, 10), st.floats(-50, 50))
def test_planar_round_trip_and_wrap(x, y, th):
    p = matrix_to_planar(planar_to_matrix((x, y, th)))
    assert -math.pi < p[2] <= math.pi
    assert p[0] == pytest.approx(x) and p[1] == pytest.approx(y)
    assert float(wrap_angle(p[2] - th)) == pytest.approx(0.0, abs=1e-9) or abs(abs(float(wrap_angle(p[2] - th))) - 2 * math.pi) < 1e-9


@pytest.mark.parametrize("dist", [(-0.05, 0.01, 0.0, 0.0, 0.0), (-0.05, 0.01, 0.001, -0.0005, 0.002),
                                  (-0.2, 0.05, 0.001, 0.0, 0.01, 0.1, 0.01, 0.0)])
@pytest.mark.usefixtures("needs_opencv")
def test_undistort_agrees_with_the_numpy_fixed_point(dist):
    # cv2.undistortPoints (fast path) and the same fixed-point inversion written in numpy
    cam = PinholeCamera(distortion=dist)
    rng = np.random.default_rng(1)
    uv = np.column_stack([rng.uniform(-20, 660, 400), rng.uniform(-20, 500, 400)]).reshape(20, 20, 2)
    np.testing.assert_allclose(cam.undistort_pixels(uv), cam._undistort_fixed_point(uv, 60), atol=1e-10)
    assert cam.undistort_pixels(np.zeros((0, 2))).shape == (0, 2)
