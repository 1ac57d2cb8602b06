"""Camera-to-world calibration ``wT_c`` from a reference tag lying on the floor (``snpd calibrate``).

The paper needs ``wT_c`` known in advance (Sec. 4) and prints a placeholder. Here a tag of known
size lies flat on the floor (z = 0) at a known planar world pose. Its corners are averaged over many
frames of a static scene -- per-frame corner noise shrinks with the square root of the frame count --
and the camera pose follows from one PnP solve on the averaged corners (IPPE for squares, refined by
Levenberg-Marquardt): ``wT_c = wT_ref (cT_ref)^-1``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from snpd.checks import pose as planar_pose, positive
from snpd.errors import ParameterError
from snpd.vision.camera import PinholeCamera, invert_transform, planar_to_matrix
from snpd.vision.detect import Detection
from snpd.vision.localize import FACE_UP
from snpd.vision.tags import tag_corners

__all__ = ["Calibration", "calibrate_world_from_camera", "reference_tag_matrix"]


def reference_tag_matrix(pose: Any) -> np.ndarray:
    """``wT_ref`` of a face-up tag lying on the floor at planar pose ``(x, y, theta)``."""
    T = planar_to_matrix(planar_pose("reference_tag.pose", pose, "must be three finite numbers [x, y, theta]"), z=0.0)
    T[:3, :3] = T[:3, :3] @ FACE_UP
    return T


@dataclass
class Calibration:
    world_from_camera: np.ndarray
    frames_used: int
    reprojection_rms: float     # px, of the averaged corners
    corner_std: float           # px, mean per-corner standard deviation over the frames


def calibrate_world_from_camera(frames: Sequence[Sequence[Detection]], camera: PinholeCamera, tag_id: int,
                                tag_size: float, pose: Any, min_frames: int = 1) -> Calibration:
    """``wT_c`` from the detections of the reference tag ``tag_id`` in a sequence of frames."""
    import cv2

    wT_ref = reference_tag_matrix(pose)
    positive("reference_tag.size", tag_size, "must be a finite number > 0 (edge of the black square, m)")
    corners = []
    for dets in frames:
        mine = [d for d in dets if d.tag_id == tag_id and d.hamming == 0]
        if len(mine) == 1:
            corners.append(mine[0].corners)
    if len(corners) < max(1, min_frames):
        raise ParameterError("reference_tag.id", tag_id,
                             f"reference tag found (once, unambiguously) in {len(corners)} of {len(frames)} frames; need {max(1, min_frames)}")
    C = np.stack(corners)
    mean = C.mean(axis=0)
    obj = tag_corners(tag_size)
    ok, rvec, tvec = cv2.solvePnP(obj, mean.reshape(4, 1, 2), camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        raise ParameterError("reference_tag", tag_id, "pose estimation of the reference tag failed")
    rvec, tvec = cv2.solvePnPRefineLM(obj, mean.reshape(4, 1, 2), camera.K, camera.dist, rvec, tvec)
    cT = np.eye(4)
    cT[:3, :3] = cv2.Rodrigues(rvec)[0]
    cT[:3, 3] = tvec.reshape(3)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, camera.K, camera.dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(4, 2) - mean) ** 2, axis=1))))
    std = float(np.mean(C.std(axis=0))) if len(C) > 1 else math.nan
    return Calibration(wT_ref @ invert_transform(cT), len(C), rms, std)
