"""The camera-in-the-loop twin: NoisyPoses's interface, latency, drops, motion blur, the work per
frame, the options, the loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision_helpers import needs

needs("cv2", "apriltag")

from snpd.checks import wrap_angle  # noqa: E402
from snpd.errors import ParameterError  # noqa: E402
from snpd.sim.render.camera import RenderedCameraOptions, make_rendered_camera, rendered_camera  # noqa: E402
from snpd.sim.render.options import RenderOptions  # noqa: E402
from snpd.sim.render.scene import render_frame  # noqa: E402
from snpd.vision import TagDetector  # noqa: E402


@pytest.fixture(scope="module")
def cam2():
    return make_rendered_camera(2, np.random.default_rng(3), world_from_camera="true")


def test_interface_and_latency(cam2):
    cam2.reset()
    poses = [np.array([[0.0, 0.0, 0.0], [-0.6, 0.0, 0.0]]) + [[0.005 * k, 0, 0]] * 2 for k in range(6)]
    out = [cam2.frame(p) for p in poses]
    for k, (meas, valid) in enumerate(out):
        assert meas.shape == (2, 3) and isinstance(valid, np.bool_)
        if k < 2:  # latency_frames = 2: nothing delivered yet
            assert not valid and np.all(np.isnan(meas))
        else:
            assert valid
            assert np.abs(meas[:, :2] - poses[k - 2][:, :2]).max() < 3e-3  # the frame exposed 2 frames earlier


def test_missing_robot_makes_frame_invalid(cam2):
    cam2.reset()
    cam2.latency_frames = 0
    try:
        meas, valid = cam2.frame(np.array([[0.0, 0.0, 0.0], [5.0, 5.0, 0.0]]))  # follower out of view
        assert not valid and np.all(np.isfinite(meas[0])) and np.all(np.isnan(meas[1]))
    finally:
        cam2.latency_frames = 2


def test_drops():
    cam = make_rendered_camera(1, np.random.default_rng(0), latency_frames=0, drop_probability=0.3, world_from_camera="true")
    valid = [bool(cam.frame(np.array([[0.0, 0.0, 0.1]]))[1]) for _ in range(60)]
    assert 8 <= valid.count(False) <= 30 and cam.stats["dropped"] == valid.count(False)


def test_calibrated_camera_is_accurate():
    cam = make_rendered_camera(2, np.random.default_rng(4), latency_frames=0)  # calibrates from the reference tag
    truth = np.array([[0.3, 0.1, 1.0], [-0.3, -0.1, -2.0]])
    meas, valid = cam.frame(truth)
    assert valid
    assert np.hypot(*(meas[:, :2] - truth[:, :2]).T).max() < 4e-3
    assert np.abs(wrap_angle(meas[:, 2] - truth[:, 2])).max() < math.radians(0.5)


def test_motion_blur_changes_the_image_but_not_the_pose():
    cam = make_rendered_camera(1, np.random.default_rng(5), latency_frames=0, world_from_camera="true")
    r = cam.renderer
    pose = np.array([[0.1, 0.0, 0.5]])
    fast = np.array([[0.26 * math.cos(0.5), 0.26 * math.sin(0.5), 1.8]])
    still = r.render(pose, None, None).astype(float)
    moving = r.render(pose, fast * 3.0, None).astype(float)  # exaggerated blur
    assert np.abs(moving - still).max() > 20
    for k in range(5):  # Waffle Pi top speed while turning: still detected and accurate
        p = pose + fast * k / 30.0
        meas, valid = cam.frame(p)
        assert valid
        assert np.hypot(*(meas[0, :2] - p[0, :2])) < 3e-3


def test_render_frame_and_camera_info():
    img, info = render_frame(np.array([[0.0, 0.0, 0.0]]))
    assert img.shape == (480, 640) and img.dtype == np.uint8
    assert info["k"][0] == 623.71 and info["width"] == 640 and len(info["d"]) == 5


@pytest.mark.parametrize("kw, name", [
    (dict(rate=0.0), "camera.rate"), (dict(rate=float("inf")), "camera.rate"),
    (dict(latency_frames=-1), "camera.latency_frames"), (dict(latency_frames=1.0), "camera.latency_frames"),
    (dict(drop_probability=1.0), "camera.drop_probability"),
    (dict(world_from_camera="guess"), "render.world_from_camera"),
    (dict(world_from_camera=np.eye(3)), "render.world_from_camera"),
    (dict(world_from_camera="calibrate", render=RenderOptions(reference_tag=None)), "render.world_from_camera"),
    (dict(calibration_frames=0), "render.calibration_frames"), (dict(detector=[1.5]), "render.detector"),
    (dict(tracking="yes"), "render.tracking"), (dict(pipeline=1), "render.pipeline"), (dict(render={}), "render"),
])
def test_bad_options_name_the_key(kw, name):
    with pytest.raises(ParameterError, match=name.replace(".", r"\.")):
        RenderedCameraOptions(**kw)
    with pytest.raises(ParameterError, match=name.replace(".", r"\.")):  # the factory checks before it renders
        make_rendered_camera(1, np.random.default_rng(0), **kw)


def test_bad_arguments():
    rng = np.random.default_rng(0)
    with pytest.raises(TypeError):
        make_rendered_camera(1, rng, colour=True)
    cam = make_rendered_camera(2, rng, world_from_camera="true")
    with pytest.raises(ParameterError, match="true_poses"):
        cam.frame(np.zeros((3, 3)))


def test_factory_keywords_are_the_options():
    # make_rendered_camera(center=, camera_height=, ...) is rendered_camera with the options spelled out
    kw = dict(world_from_camera="true", detector={"quad_decimate": 1.5}, tracking=False)
    a = make_rendered_camera(2, np.random.default_rng(6), rate=15.0, latency_frames=1, center=(0.0, 0.75), camera_height=3.0, **kw)
    b = rendered_camera(2, np.random.default_rng(6), RenderedCameraOptions(
        render=RenderOptions().over((0.0, 0.75), 3.0), rate=15.0, latency_frames=1, **kw))
    assert a.rate == b.rate == 15.0 and a.latency_frames == b.latency_frames == 1
    assert isinstance(a.detector, TagDetector) and a.detector.params["quad_decimate"] == 1.5
    np.testing.assert_array_equal(a.renderer.world_from_camera, b.renderer.world_from_camera)
    for k in range(3):
        p = np.array([[0.3, 0.9, 0.1 * k], [-0.3, 0.6, 0.0]])
        ma, va = a.frame(p)
        mb, vb = b.frame(p)
        np.testing.assert_array_equal(ma, mb)
        assert va == vb
    np.testing.assert_array_equal(a.last_image, b.last_image)
    assert a.last_result.all_found


def test_default_camera_does_little_work_per_frame(cam2):
    # what makes the twin fast, deterministically (the time per frame is benchmarks/twin.py's): after
    # the first frame the tags are found in regions of interest, never by a full-frame search, and
    # only the robots' regions of the frame are rendered again
    cam2.reset()
    base = np.array([[0.0, 0.0, 0.0], [-0.6, 0.0, 0.0]])
    for k in range(30):
        _, valid = cam2.frame(base + [[0.005 * k, 0.0, 0.01 * k]] * 2)
        redrawn = sum((u1 - u0) * (v1 - v0) for u0, v0, u1, v1 in cam2.renderer._pasted)
        assert 0 < redrawn < 0.15 * 640 * 480, redrawn  # two robots of about 120 x 120 px from 2 m
    assert valid
    assert cam2.detector.stats["frames"] == 30 and cam2.detector.stats["full_searches"] == 1
    assert cam2.detector.stats["roi_found"] == 2 * 29


def test_closed_loop_runs_with_rendered_camera():
    from snpd.control.formation import FormationController
    from snpd.sim.loop import run_formation
    from snpd.sim.paths import Circle

    cam = make_rendered_camera(2, np.random.default_rng(2), world_from_camera="true", center=(0.0, 0.3))
    out = run_formation(Circle(), [-0.6, 0.05, 0.0], FormationController(), cam, duration=4.0, rate=30.0)
    assert out["valid"][2:].mean() > 0.95
    ok = out["valid"]
    err = np.hypot(*(out["leader_meas"][ok, :2] - out["leader_pose"][np.flatnonzero(ok) - 2, :2]).T)
    assert err.max() < 5e-3  # measurements are the poses of 2 frames earlier


def test_pipelined_camera_gives_the_sequential_results():
    # detection on a worker thread while the loop goes on: the same measurements, frame by frame
    seq = make_rendered_camera(2, np.random.default_rng(8), world_from_camera="true", pipeline=False, drop_probability=0.1)
    pip = make_rendered_camera(2, np.random.default_rng(8), world_from_camera="true", pipeline=True, drop_probability=0.1)
    assert pip.pipeline and not seq.pipeline
    for k in range(40):
        p = np.array([[0.01 * k, 0.0, 0.02 * k], [-0.6, 0.005 * k, 0.0]])
        a, b = seq.frame(p), pip.frame(p)
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1] == b[1]
    assert pip.last_result.all_found and np.array_equal(pip.last_result.poses, seq.last_result.poses)
    assert pip.stats == seq.stats
    pip.reset()
    assert pip.stats["frames"] == 0 and pip.last_result is None
