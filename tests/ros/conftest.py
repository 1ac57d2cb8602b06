"""Fixtures for the ROS tests: a ROS_DOMAIN_ID no other test graph on the machine uses, held for the
test's duration (ros_helpers.claimed_domain); discovery limited to localhost."""

import os

import pytest

from ros_helpers import HERE, SRC, claimed_domain


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for node processes started by this test (and for rclpy in the test process)."""
    with claimed_domain() as domain:
        yield _environment(monkeypatch, domain)


def _environment(monkeypatch, domain: int) -> dict:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    # the node processes import this checkout's snpd (src) and the test plug-ins (here)
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), str(SRC), os.environ.get("PYTHONPATH", "")]))
    return dict(os.environ)
