"""AprilTag tag36h11 images in the official orientation, and tag-frame corner coordinates.

Source of the bitmaps: the tag36h11 code table as shipped in OpenCV's ``cv2.aruco``
(``DICT_APRILTAG_36h11``, the 587 codes of the AprilTag library's ``tag36h11.c``). OpenCV draws
each code rotated by 180 degrees relative to the official images of AprilRobotics/apriltag-imgs
(checked pixel for pixel for ids 0-20; a test pins the images' SHA-256 digests). ``tag_image``
undoes that rotation, so the orientation is the one the AprilTag library decodes: the tag frame
has x to the right of the printed image, y down, z into the tag.

``tag_size`` throughout is the edge of the black square (8 of the 10 cells), as the AprilTag
library defines it; the printed image including its white border is ``10/8`` of that.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from snpd.checks import integer

__all__ = ["TAG36H11_COUNT", "tag_image", "tag_corners", "CORNER_ORDER", "IMAGE_CELLS", "SQUARE_CELLS"]

TAG36H11_COUNT = 587
IMAGE_CELLS = 10   # official image: white border, black border, 6x6 data
SQUARE_CELLS = 8   # the black square whose edge is "tag_size"
CORNER_ORDER = ("left-bottom", "right-bottom", "right-top", "left-top")


@lru_cache(maxsize=None)
def _tag_cells(tag_id: int) -> np.ndarray:
    import cv2

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    m = cv2.aruco.generateImageMarker(d, int(tag_id), SQUARE_CELLS, borderBits=1)
    m = np.pad(m, 1, constant_values=255)
    out = np.ascontiguousarray(np.rot90(m, 2))
    out.setflags(write=False)
    return out


def tag_image(tag_id: int, pixels_per_cell: int = 1) -> np.ndarray:
    """The official tag36h11 image of ``tag_id`` (uint8, 0 black / 255 white, white border included).

    ``pixels_per_cell`` upsamples by pixel replication (10 x 10 cells).
    """
    tag_id = integer("tag_id", tag_id, 0, f"must be an integer in [0, {TAG36H11_COUNT - 1}] for tag36h11",
                     maximum=TAG36H11_COUNT - 1)
    pixels_per_cell = integer("pixels_per_cell", pixels_per_cell, 1)
    cells = _tag_cells(tag_id)
    if pixels_per_cell == 1:
        return cells.copy()
    return np.kron(cells, np.ones((pixels_per_cell, pixels_per_cell), dtype=np.uint8))


def tag_corners(tag_size: float) -> np.ndarray:
    """Corners ``(4, 3)`` of the black square in the tag frame, in the library's detection order.

    Order left-bottom, right-bottom, right-top, left-top of the printed image; with x right and
    y down these are ``(-s/2, s/2)``, ``(s/2, s/2)``, ``(s/2, -s/2)``, ``(-s/2, -s/2)`` (z = 0),
    the object points the AprilTag library's own pose estimator uses.
    """
    h = 0.5 * float(tag_size)
    return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
