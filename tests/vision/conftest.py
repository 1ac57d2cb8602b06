"""Shared fixtures for the vision tests: one renderer/detector per module, and skips without the
optional libraries (see vision_helpers.py)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest

from vision_helpers import needs

if TYPE_CHECKING:
    from snpd.sim.render.scene import OverheadRenderer
    from snpd.vision import TagDetector


@pytest.fixture
def needs_opencv() -> None:
    """For ``@pytest.mark.usefixtures``: skip a test that needs OpenCV without it."""
    needs("cv2")


@pytest.fixture
def needs_apriltag() -> None:
    """For ``@pytest.mark.usefixtures``: skip a test that needs the AprilTag library without it."""
    needs("apriltag")


@pytest.fixture(scope="module")
def renderer3() -> OverheadRenderer:
    needs("cv2")
    from snpd.sim.render.scene import OverheadRenderer

    return OverheadRenderer(3, None, np.random.default_rng(7))


@pytest.fixture(scope="module")
def detector() -> TagDetector:
    needs("apriltag")
    from snpd.vision import TagDetector

    return TagDetector()
