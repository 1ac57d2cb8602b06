"""Tag pose -> robot world pose (eqs 13-14) with the floor-plane constraint; accuracy and rejection.

The vision pipeline's accuracy targets (docs/vision.md): camera about 2 m up, slightly tilted, 0.10 m
tags anywhere in view -> every tag detected, position error <= 1 mm median / 5 mm worst, yaw error
<= 0.2 deg median / 0.5 deg worst; calibration from the reference tag within 5 mm and 0.3 deg.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from vision_helpers import needs, random_scene, tag_pixels

needs("cv2", "apriltag")

from snpd.checks import wrap_angle  # noqa: E402
from snpd.errors import ParameterError  # noqa: E402
from snpd.sim.render.options import RenderOptions  # noqa: E402
from snpd.sim.render.scene import OverheadRenderer  # noqa: E402
from snpd.vision import (  # noqa: E402
    Checks, Detection, Localizer, RobotTag, TagMount, calibrate_world_from_camera, floor_plane_tag_pose,
    planar_to_matrix, tag_corners, tag_planar_to_robot,
)
from snpd.vision.localize import robot_to_tag_matrix  # noqa: E402


def test_floor_plane_fit_is_exact_on_ideal_corners(renderer3):
    rng = np.random.default_rng(0)
    for _ in range(20):
        pose = random_scene(renderer3, rng)[0]
        px = tag_pixels(renderer3, 0, pose)
        tag_pose, scale, rms = floor_plane_tag_pose(px, renderer3.camera, renderer3.world_from_camera, 0.10, 0.141)
        T = planar_to_matrix(pose) @ robot_to_tag_matrix(renderer3.robots[0].mount)
        assert tag_pose[:2] == pytest.approx(T[:2, 3], abs=1e-9)
        assert float(wrap_angle(tag_pose[2] - pose[2])) == pytest.approx(0.0, abs=1e-9)
        assert scale == pytest.approx(1.0, abs=1e-9) and rms < 1e-9


def test_accuracy_on_rendered_frames(renderer3, detector):
    rng = np.random.default_rng(11)
    loc = Localizer(renderer3.camera, renderer3.world_from_camera, renderer3.robots)
    pos, yaw = [], []
    for _ in range(40):
        poses = random_scene(renderer3, rng)
        res = loc.locate(detector.detect(renderer3.render(poses, None, rng)))
        assert res.all_found, res.status  # every unoccluded tag in view is detected and accepted
        pos.extend(np.hypot(*(res.poses[:, :2] - poses[:, :2]).T))
        yaw.extend(np.abs(wrap_angle(res.poses[:, 2] - poses[:, 2])))
    pos, yaw = np.array(pos) * 1e3, np.degrees(yaw)
    assert np.median(pos) <= 1.0 and pos.max() <= 5.0, (np.median(pos), pos.max())
    assert np.median(yaw) <= 0.2 and yaw.max() <= 0.5, (np.median(yaw), yaw.max())


def test_yaw_zero_mount_reports_heading_not_opposite(renderer3, detector):
    loc = Localizer(renderer3.camera, renderer3.world_from_camera, renderer3.robots)
    poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.2, math.pi / 2], [-0.5, -0.2, -2.5]])
    res = loc.locate(detector.detect(renderer3.render(poses, None, None)))
    assert res.all_found
    np.testing.assert_allclose(wrap_angle(res.poses[:, 2] - poses[:, 2]), 0.0, atol=math.radians(0.5))


def test_mount_offset_and_yaw():
    mount = TagMount(x=-0.06, y=0.03, yaw=math.pi / 2, height=0.20)
    robots = (RobotTag("a", 4, 0.10, mount),)
    r = OverheadRenderer(1, RenderOptions(robots=robots), np.random.default_rng(1))
    loc = Localizer(r.camera, r.world_from_camera, robots)
    from snpd.vision import TagDetector

    det = TagDetector()
    for pose in ([0.2, -0.1, 0.4], [-0.4, 0.3, -2.9]):
        res = loc.locate(det.detect(r.render(np.array([pose]), None, None)))
        assert res.found[0], res.status
        assert np.hypot(*(res.poses[0, :2] - pose[:2])) < 2e-3
        assert abs(float(wrap_angle(res.poses[0, 2] - pose[2]))) < math.radians(0.5)


def test_generic_6dof_is_worse_than_the_plane_constraint(renderer3, detector):
    # the reason for the floor-plane fit: eq (13) with the generic PnP pose loses accuracy
    rng = np.random.default_rng(5)
    loc = Localizer(renderer3.camera, renderer3.world_from_camera, renderer3.robots)
    e_plane, e_pnp = [], []
    for _ in range(10):
        poses = random_scene(renderer3, rng)
        res = loc.locate(detector.detect(renderer3.render(poses, None, rng)))
        for row in res.raw:
            if row.get("robot") is None:
                continue
            i = row["tag_id"]
            T = planar_to_matrix(poses[i]) @ robot_to_tag_matrix(renderer3.robots[i].mount)
            e_plane.append(np.hypot(*(np.array(row["robot_pose"][:2]) - poses[i, :2])))
            e_pnp.append(np.hypot(*(np.array(row["pose_6dof"]["world_from_tag"])[:2, 3] - T[:2, 3])))
    assert np.median(e_pnp) > 3 * np.median(e_plane)


def _det(tag_id, corners, hamming=0, margin=100.0):
    return Detection(tag_id, hamming, margin, np.asarray(corners, float), np.mean(corners, axis=0))


def test_rejections(renderer3):
    loc = Localizer(renderer3.camera, renderer3.world_from_camera, renderer3.robots)
    px = tag_pixels(renderer3, 0, [0.1, 0.1, 0.3])
    px1 = tag_pixels(renderer3, 1, [-0.4, 0.1, 1.0])
    assert loc.locate([_det(0, px)]).status[0] == "ok"
    assert "hamming" in loc.locate([_det(0, px, hamming=1)]).status[0]
    assert "decision margin" in loc.locate([_det(0, px, margin=5.0)]).status[0]
    assert "duplicate" in loc.locate([_det(0, px), _det(0, px1)]).status[0]
    res = loc.locate([_det(99, px), _det(1, px1)])
    assert res.raw[0]["status"] == "unknown id" and not res.found[0] and res.found[1]
    assert res.status[0] == "missing" and res.status[2] == "missing"
    # a tag 0.3 m above its configured height: the rays meet the assumed plane in a larger square
    T = planar_to_matrix([0.1, 0.1, 0.3]) @ robot_to_tag_matrix(TagMount(height=0.45))
    high = renderer3.project_points(tag_corners(0.10) @ T[:3, :3].T + T[:3, 3])
    assert "off its plane" in loc.locate([_det(0, high)]).status[0]
    # a tag standing on its edge (facing sideways, tilted 80 deg)
    from snpd.vision import rot_x

    S = T.copy()
    S[:3, :3] = T[:3, :3] @ rot_x(math.radians(80))
    S[2, 3] = 0.141
    side = renderer3.project_points(tag_corners(0.10) @ S[:3, :3].T + S[:3, 3])
    assert "not facing up" in loc.locate([_det(0, side)]).status[0]
    # a tag cut by the image border
    edge = px - px.min(axis=0) + 0.5
    assert "border" in loc.locate([_det(0, edge)]).status[0]


def test_jump_rejected_and_recovers(renderer3):
    loc = Localizer(renderer3.camera, renderer3.world_from_camera, renderer3.robots, Checks(max_speed=1.0, jump_margin=0.05))
    a = tag_pixels(renderer3, 0, [0.0, 0.0, 0.0])
    b = tag_pixels(renderer3, 0, [0.3, 0.0, 0.0])
    assert loc.locate([_det(0, a)], t=0.0).found[0]
    assert "jump" in loc.locate([_det(0, b)], t=1 / 30).status[0]
    assert loc.locate([_det(0, b)], t=0.5).found[0]  # 0.3 m in 0.5 s is plausible


def test_localizer_config_errors(renderer3):
    with pytest.raises(ParameterError, match="world_from_camera"):
        Localizer(renderer3.camera, np.eye(4) * 2, renderer3.robots)
    with pytest.raises(ParameterError, match="tag id"):
        Localizer(renderer3.camera, renderer3.world_from_camera, [RobotTag("a", 1), RobotTag("b", 1)])
    with pytest.raises(ParameterError, match="tag_size"):
        RobotTag("a", 1, tag_size=0.0)


@pytest.mark.parametrize("make, name", [
    (lambda: RobotTag("a", True), "robots.a.tag_id"), (lambda: RobotTag("a", -1), "robots.a.tag_id"),
    (lambda: RobotTag("a", 1, tag_size=float("inf")), "robots.a.tag_size"),
    (lambda: TagMount(height=-0.1), "mount.height"), (lambda: TagMount(yaw="0"), "mount.yaw"),
    (lambda: TagMount(x=float("nan"), prefix="robots.a.mount"), "robots.a.mount.x"),
    (lambda: Checks(max_hamming=4), "checks.max_hamming"), (lambda: Checks(max_hamming=1.0), "checks.max_hamming"),
    (lambda: Checks(max_tilt=-0.1), "checks.max_tilt"), (lambda: Checks(max_speed=True), "checks.max_speed"),
])
def test_bad_tag_settings_name_the_key(make, name):
    with pytest.raises(ParameterError) as info:
        make()
    assert info.value.name == name and str(info.value).startswith(f"{name}=")


def test_bad_reference_tag():
    from snpd.vision import reference_tag_matrix

    for bad in ([0.0, 0.0], [0.0, 0.0, float("nan")], [0.0, 0.0, True]):
        with pytest.raises(ParameterError, match="reference_tag.pose"):
            reference_tag_matrix(bad)
    with pytest.raises(ParameterError, match="reference_tag.size"):
        calibrate_world_from_camera([], None, 0, 0.0, [0.0, 0.0, 0.0])


def test_yaw_is_wrapped_to_the_design_range():
    # a tag heading exactly -pi (atan2(-0.0, -1)) reports pi, as every angle of the project
    assert tag_planar_to_robot(np.array([0.0, 0.0, -math.pi]), TagMount())[2] == math.pi
    th = tag_planar_to_robot(np.array([0.0, 0.0, 3.0]), TagMount(yaw=-0.5))[2]
    assert -math.pi < th <= math.pi and th == pytest.approx(3.5 - 2 * math.pi, abs=1e-15)


def test_calibration_from_reference_tag(detector):
    rng = np.random.default_rng(21)
    r = OverheadRenderer(1, None, rng)
    rid, rsize, rpose = r.options.reference_tag
    frames = [detector.detect(r.render(None, None, rng)) for _ in range(30)]
    cal = calibrate_world_from_camera(frames, r.camera, rid, rsize, rpose)
    assert cal.frames_used == 30
    true = r.world_from_camera
    pos_err = np.linalg.norm(cal.world_from_camera[:3, 3] - true[:3, 3])
    dR = cal.world_from_camera[:3, :3] @ true[:3, :3].T
    ang_err = math.degrees(math.acos(min(1.0, (np.trace(dR) - 1) / 2)))
    assert pos_err <= 5e-3 and ang_err <= 0.3, (pos_err, ang_err)
    with pytest.raises(ParameterError, match="reference_tag.id"):
        calibrate_world_from_camera(frames, r.camera, 7, rsize, rpose)
