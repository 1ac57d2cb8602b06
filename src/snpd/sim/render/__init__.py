"""The rendered overhead camera (camera in the loop).

* :mod:`~snpd.sim.render.options`: what is rendered and how (:class:`RenderOptions`), the defaults
  and their sources;
* :mod:`~snpd.sim.render.scene`: :class:`OverheadRenderer`, the static scene and the robots drawn
  on it by regions;
* :mod:`~snpd.sim.render.lens`: distortion, optical blur, vignetting;
* :mod:`~snpd.sim.render.sensor`: exposure, read + shot noise, 8 bits;
* :mod:`~snpd.sim.render.camera`: :class:`RenderedCamera` (render -> detect -> localize, latency,
  drops, the worker-thread pipeline), built by :func:`rendered_camera` from
  :class:`RenderedCameraOptions` or by :func:`make_rendered_camera` from keywords.
"""

from snpd.sim.render.camera import RenderedCamera, RenderedCameraOptions, make_rendered_camera, rendered_camera
from snpd.sim.render.lens import Lens
from snpd.sim.render.options import RENDER_DISTORTION, ROBOT_SIZE, RenderOptions, default_world_from_camera
from snpd.sim.render.scene import OverheadRenderer, render_frame
from snpd.sim.render.sensor import Sensor

__all__ = [
    "RenderOptions", "default_world_from_camera", "RENDER_DISTORTION", "ROBOT_SIZE", "OverheadRenderer", "render_frame",
    "Lens", "Sensor", "RenderedCamera", "RenderedCameraOptions", "rendered_camera", "make_rendered_camera",
]
