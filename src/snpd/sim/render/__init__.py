"""The rendered overhead camera (camera in the loop): see :mod:`snpd.sim.render.scene`."""

from snpd.sim.render.scene import *  # noqa: F401,F403
from snpd.sim.render.scene import __all__  # noqa: F401
