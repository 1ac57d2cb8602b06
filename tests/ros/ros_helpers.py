"""Helpers shared by the ROS tests (a module with its own name: several test folders have a
conftest.py, and ``from conftest import`` would find whichever was loaded last)."""

import itertools
import os
import sys
from pathlib import Path

_counter = itertools.count()
HERE = Path(__file__).parent
SRC = HERE.parent.parent / "src"

# offset point 0.3 m from the reference (-0.6, 0): follower at (-0.7, 0.3) in the leader frame, d = 0.1
OFF_03 = [-0.7, 0.3, 0.0]


def domain_id() -> int:
    # 0..101 are safe FastDDS domains; spread by pid so parallel runs do not collide
    return 10 + (os.getpid() * 13 + next(_counter) * 7) % 90


def node_cmd(name: str, **params) -> list[str]:
    cmd = [sys.executable, "-m", f"snpd.ros.{name}", "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    return cmd


def true_formation_error(data, settings):
    """``(t, error)``: the leader's ground-truth receive times and the true distance of the
    follower's offset point from its reference, from a recording (:func:`snpd.ros.analyze.read_bag`)."""
    import numpy as np

    from snpd.control.formation import offset_point, relative_pose

    lead, fol = data["truth"][settings.ros.leader], data["truth"][settings.ros.followers[0]]
    n = min(len(lead), len(fol))
    xh, yh = offset_point(relative_pose(lead[:n, 2:5], fol[:n, 2:5]), settings.scenario.controller.d)
    ref = settings.scenario.controller.reference
    return lead[:n, 1], np.hypot(ref[0] - xh, ref[1] - yh)


def wait_first_control_step(graph, log, timeout=30.0):
    """Discovery takes a few seconds: wait until the controller logs its first control step."""
    import time

    deadline = time.monotonic() + timeout
    while "first control step" not in (log.read_text() if log.exists() else ""):
        assert time.monotonic() < deadline, "the controller made no control step"
        assert graph.wait(timeout=0.1) == "timeout", "a node died"
