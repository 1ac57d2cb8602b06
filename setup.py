"""Shim for colcon's ament_python build (a ROS workspace); pip reads pyproject.toml.

It adds what the ament index needs: the package marker and package.xml under share/.
"""

from setuptools import setup

setup(
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/snpd"]),
        ("share/snpd", ["package.xml"]),
    ],
)
