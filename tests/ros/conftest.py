"""Fixtures for the ROS tests: a unique ROS_DOMAIN_ID per test, discovery limited to localhost."""

import os

import pytest

from ros_helpers import HERE, SRC, domain_id


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for node processes started by this test (and for rclpy in the test process)."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # the node processes import this checkout's snpd (src) and the test plug-ins (here)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), str(SRC), os.environ.get("PYTHONPATH", "")]))
    return dict(os.environ)
