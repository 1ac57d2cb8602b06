"""Shared fixtures for the vision tests: one renderer/detector per module, in-view random poses."""

from __future__ import annotations

import numpy as np
import pytest

from snpd.sim.render import OverheadRenderer
from snpd.vision import TagDetector, planar_to_matrix, tag_corners
from snpd.vision.localize import robot_to_tag_matrix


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


@pytest.fixture(scope="module")
def renderer3() -> OverheadRenderer:
    return OverheadRenderer(3, None, np.random.default_rng(7))


@pytest.fixture(scope="module")
def detector() -> TagDetector:
    return TagDetector()
