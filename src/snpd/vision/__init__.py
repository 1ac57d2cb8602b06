"""Sec. 4 of the paper: camera model, AprilTag detection, tag pose -> world pose (eqs 13-14),
camera-to-world calibration from a floor reference tag.

Imports nothing above it (no snpd.sim, experiment, report, config, cli; no matplotlib or rclpy).
Tracking detection (regions of interest predicted from the previous frame): :class:`TagTracker`.

Runtime dependencies: numpy, opencv-python-headless (PnP, tag bitmaps), and one AprilTag 3 wrapper
(apriltag-python by default).
"""

from snpd.vision.camera import (
    PAPER_INTRINSICS, PinholeCamera, check_transform, invert_transform, look_at, matrix_to_planar,
    planar_to_matrix, rot_x, rot_z,
)
from snpd.vision.tags import TAG36H11_COUNT, tag_corners, tag_image
from snpd.vision.detect import BACKENDS, Detection, TagDetector, as_gray_uint8
from snpd.vision.localize import (
    Checks, Localizer, LocateResult, RobotTag, TagMount, floor_plane_tag_pose, tag_planar_to_robot, tag_pose_pnp,
)
from snpd.vision.calibrate import Calibration, calibrate_world_from_camera, reference_tag_matrix
from snpd.vision.track import TagTracker, crop_alignment

__all__ = [
    "PAPER_INTRINSICS", "PinholeCamera", "check_transform", "invert_transform", "look_at", "matrix_to_planar",
    "planar_to_matrix", "rot_x", "rot_z", "TAG36H11_COUNT", "tag_corners", "tag_image",
    "BACKENDS", "Detection", "TagDetector", "as_gray_uint8", "Checks", "Localizer", "LocateResult",
    "RobotTag", "TagMount", "floor_plane_tag_pose", "tag_planar_to_robot", "tag_pose_pnp",
    "Calibration", "calibrate_world_from_camera", "reference_tag_matrix", "TagTracker", "crop_alignment",
]
