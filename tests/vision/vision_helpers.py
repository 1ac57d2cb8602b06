"""Helpers of the vision tests: skipping without the optional libraries, in-view random poses.

OpenCV and the AprilTag library are the optional ``vision`` extra. A test module that needs one at
import calls :func:`needs` before importing what uses it (a single test uses the fixtures
``needs_opencv`` / ``needs_apriltag`` of conftest.py); without the library it is skipped, saying
which is missing. Nothing here imports either at module level. (A module of its own, not
conftest.py: ``from conftest import`` finds whichever conftest pytest imported last, tests/ros's
when both folders are collected.)
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING

import numpy as np
import pytest

from snpd.vision import planar_to_matrix, tag_corners
from snpd.vision.localize import robot_to_tag_matrix

if TYPE_CHECKING:
    from snpd.sim.render.scene import OverheadRenderer

__all__ = ["LIBRARIES", "needs", "tag_pixels", "random_scene"]

LIBRARIES = {"cv2": "OpenCV (opencv-python)", "apriltag": "the AprilTag library (apriltag-python)"}


def needs(*modules: str) -> None:
    """Skip the calling test module (or test) unless every one of ``modules`` (keys of
    ``LIBRARIES``) imports; a broken install (e.g. OpenCV without libGL) counts as missing."""
    __tracebackhide__ = True  # pytest reports the caller's line as the skip's place
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError as exc:
            pytest.skip(f"needs {LIBRARIES[name]}, part of the vision extra (pip install 'snpd[vision]'): {exc}",
                        allow_module_level=True)


def tag_pixels(renderer: OverheadRenderer, i: int, pose) -> np.ndarray:
    """True (distorted) pixel corners of robot i's tag at ``pose``."""
    rob = renderer.robots[i]
    T = planar_to_matrix(pose) @ robot_to_tag_matrix(rob.mount)
    return renderer.project_points(tag_corners(rob.tag_size) @ T[:3, :3].T + T[:3, 3])


def random_scene(renderer: OverheadRenderer, rng: np.random.Generator, margin_px: float = 8.0,
                 min_separation: float = 0.45) -> np.ndarray:
    """Random robot poses with every tag fully inside the image and no two robots overlapping."""
    n = len(renderer.robots)
    cam = renderer.camera
    while True:
        poses = np.column_stack([rng.uniform(-1.0, 1.0, n), rng.uniform(-0.8, 0.8, n), rng.uniform(-np.pi, np.pi, n)])
        ok = True
        for i in range(n):
            px = tag_pixels(renderer, i, poses[i])
            if px.min() < margin_px or px[:, 0].max() > cam.width - 1 - margin_px or px[:, 1].max() > cam.height - 1 - margin_px:
                ok = False
        d = np.hypot(poses[:, None, 0] - poses[None, :, 0], poses[:, None, 1] - poses[None, :, 1]) + 9 * np.eye(n)
        if ok and d.min() > min_separation:
            return poses
