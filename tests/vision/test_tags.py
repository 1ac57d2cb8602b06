"""tag36h11 images: official orientation, pinned by digest and by the AprilTag library's decoding."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from snpd.errors import ParameterError
from snpd.vision import TagDetector, tag_image

# SHA-256 (first 16 hex digits) of the official AprilRobotics/apriltag-imgs tag36h11 images
# tag36_11_00000.png ... tag36_11_00020.png (10x10 greyscale), computed once from those files.
OFFICIAL_DIGESTS = [
    "cf1827e5deec526d", "0eb24fa598254c8c", "1555083305ee1489", "a3cf48b46360918a", "5b8bb614ec18e803",
    "d24ff647682a8374", "db7845974e975f91", "5125d1b805add302", "58a3c0cc4286f846", "597d75f0f12bd39d",
    "fd90e08db3dbe8db", "b2c6564eb5a97230", "2493c4add62be387", "35113b0f1809e276", "027fc14c7987abdb",
    "04b26ceec0095680", "89e11f73a1b745f5", "4cc79ab4445b646e", "5ab4f0e94ad2e8cf", "033a11abae5f17a5",
    "fd8588cf8a6f1ad2",
]


@pytest.mark.usefixtures("needs_opencv")
@pytest.mark.parametrize("tag_id", range(21))
def test_images_are_the_official_ones(tag_id):
    img = tag_image(tag_id)
    assert img.shape == (10, 10) and img.dtype == np.uint8
    assert hashlib.sha256(img.tobytes()).hexdigest()[:16] == OFFICIAL_DIGESTS[tag_id]


def _printed(img10: np.ndarray) -> np.ndarray:
    """The tag as printed upright on white paper, 20 px per cell."""
    return np.pad(np.kron(img10, np.ones((20, 20), np.uint8)), 40, constant_values=255)


@pytest.mark.usefixtures("needs_opencv", "needs_apriltag")
def test_library_decodes_the_printed_orientation():
    # The AprilTag library defines orientation: for the official image printed upright, the tag
    # x axis (left-bottom -> right-bottom corner) points right and y (left-top -> left-bottom) down.
    det = TagDetector(quad_decimate=1.0)
    for tag_id in (0, 1, 7, 20):
        (d,) = det.detect(_printed(tag_image(tag_id)))
        assert d.tag_id == tag_id
        x_axis = d.corners[1] - d.corners[0]
        y_axis = d.corners[0] - d.corners[3]
        assert x_axis[0] > 150 and abs(x_axis[1]) < 1
        assert y_axis[1] > 150 and abs(y_axis[0]) < 1


@pytest.mark.usefixtures("needs_opencv", "needs_apriltag")
def test_opencv_aruco_image_is_rotated():
    # the trap: cv2.aruco's tag36h11 drawing decodes with its x axis pointing left (yaw off by pi)
    import cv2

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    raw = np.pad(cv2.aruco.generateImageMarker(d, 3, 8, borderBits=1), 1, constant_values=255)
    (det,) = TagDetector(quad_decimate=1.0).detect(_printed(raw))
    assert det.tag_id == 3
    assert (det.corners[1] - det.corners[0])[0] < -150


def test_bad_ids():
    for bad in (-1, 587, 1.5, True):
        with pytest.raises(ParameterError, match="tag_id"):
            tag_image(bad)
