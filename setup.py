"""Shim for colcon's ament_python build (a ROS workspace); pip reads pyproject.toml.

It adds what the ament index needs (the package marker and package.xml under share/), and keeps
``python_requires`` a plain string: colcon reads setup()'s results back with ast.literal_eval, which
cannot read the SpecifierSet that setuptools makes of pyproject's requires-python.
"""

from setuptools import setup
from setuptools.dist import Distribution


class _Distribution(Distribution):
    def parse_config_files(self, *args, **kwargs):
        super().parse_config_files(*args, **kwargs)
        for holder in (self, self.metadata):
            if getattr(holder, "python_requires", None) is not None:
                holder.python_requires = str(holder.python_requires)


setup(
    distclass=_Distribution,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/snpd"]),
        ("share/snpd", ["package.xml"]),
    ],
)
