"""Helpers for the ROS tests: a unique ROS_DOMAIN_ID per test, discovery limited to localhost."""

import itertools
import os
import sys
from pathlib import Path

import pytest

_counter = itertools.count()
HERE = Path(__file__).parent


def _domain() -> int:
    # 0..101 are safe FastDDS domains; spread by pid so parallel runs do not collide
    return 10 + (os.getpid() * 13 + next(_counter) * 7) % 90


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for node processes started by this test (and for rclpy in the test process)."""
    domain = str(_domain())
    monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    env = dict(os.environ)
    return env


def node_cmd(name: str, **params) -> list[str]:
    cmd = [sys.executable, "-m", f"snpd.ros.{name}", "--ros-args"]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    return cmd
