"""What the rendered overhead camera sees and how: :class:`RenderOptions`, their defaults and sources.

* intrinsics: the paper's (f = 623.71, Cu = 317.97864, Cv = 257.93234), 640 x 480 (chosen).
* ``distortion`` (k1, k2) = (-0.05, 0.01): chosen, mild barrel distortion typical of a calibrated USB
  webcam; the localizer is given the same coefficients, as it would be from a calibration.
* ``camera_height`` 2.0 m above ``center`` (0, 0), optical axis tilted 5 deg (``camera_tilt``):
  chosen, a camera about 2 m above the floor, slightly tilted. At this height the field of view at
  the robots' tag height is about 1.9 m x 1.4 m. This is the renderer's own default; a scenario's
  rendered camera (``snpd reproduce --camera render``, the ROS twin) hangs 3.0 m above (0, 0.75),
  the ``render:`` defaults of :mod:`snpd.experiments.scenario` (``RenderSection``), where the
  reasons are given.
* robot box 0.281 x 0.306 x 0.141 m: TurtleBot3 Waffle Pi dimensions (ROBOTIS spec, L x W x H);
  the tag lies on top (``TagMount`` default height 0.141 m); its size is the ``RobotTag`` default,
  0.10 m.
* ``reference_tag``: id 20 (not a robot id), 0.30 m (an A3 print), lying on the floor at
  (-0.7, -0.45) with yaw 0, world frame, i.e. (-0.7, -0.45) from the default ``center``
  (:meth:`RenderOptions.over` moves it with the centre) (chosen: inside the field of view, out of
  the default paths' way). Its size matters: a single tag's tilt is nearly unobservable from 2 m, and calibration
  errors shrink with the square of its size (docs/vision.md: 0.16 m gave 14 mm / 0.37 deg of camera
  pose error, 0.30 m gives about 2.5 mm / 0.07 deg).
* ``blur_sigma`` 0.6 px, ``read_noise`` 1.5 DN, ``shot_noise`` 0.05 DN/DN, ``exposure_jitter`` 0.05,
  ``exposure_time`` 10 ms, ``vignetting`` 0.15: chosen, the order of magnitude of an indoor USB
  camera (a slightly soft lens, a few DN of noise, auto-exposure wobbling by a few per cent,
  10 ms shutter, corners 15 % darker).
* ``noise_bank`` 4: chosen; the sensor noise is drawn once, 4 frames' worth (see
  :mod:`snpd.sim.render.sensor`); 0 draws fresh noise for every frame.
* ``texels_per_cell`` 8: chosen, each cell of a tag's 10 x 10 grid (with its white border) is an
  8 x 8 texture, finer than the pixels a 0.10 m tag covers from 2 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import numpy as np

from snpd.checks import fraction, integer, nonnegative, number, number_array, pair, pose, positive
from snpd.errors import ParameterError
from snpd.vision import PinholeCamera, RobotTag, look_at, rot_x

__all__ = ["RenderOptions", "default_world_from_camera", "RENDER_DISTORTION", "ROBOT_SIZE"]

RENDER_DISTORTION = (-0.05, 0.01, 0.0, 0.0, 0.0)
ROBOT_SIZE = (0.281, 0.306, 0.141)  # Waffle Pi L x W x H (ROBOTIS spec)


def default_world_from_camera(center: Sequence[float] = (0.0, 0.0), height: float = 2.0,
                              tilt: float = math.radians(5.0)) -> np.ndarray:
    """A camera ``height`` m above the floor point ``center``, image up = world +y, optical axis
    tilted by ``tilt`` about the image x axis (it looks slightly towards +y)."""
    cx, cy = float(center[0]), float(center[1])
    T = look_at((cx, cy, height), (cx, cy, 0.0), up=(0.0, 1.0, 0.0))
    T[:3, :3] = T[:3, :3] @ rot_x(-tilt)
    return T


@dataclass(frozen=True)
class RenderOptions:
    """The scene, the lens and the sensor of the rendered camera (defaults and sources: the module's
    docstring).

    ``world_from_camera`` (4x4) places the camera exactly; None places it ``camera_height`` above
    ``center`` tilted by ``camera_tilt``. ``robots`` None: robot i carries tag i with the default
    size and mount. ``reference_tag`` is ``(id, size, (x, y, yaw))`` on the floor (world frame), or
    None."""

    camera: PinholeCamera = field(default_factory=lambda: PinholeCamera(distortion=RENDER_DISTORTION))
    world_from_camera: Any = None
    center: tuple[float, float] = (0.0, 0.0)
    camera_height: float = 2.0
    camera_tilt: float = math.radians(5.0)
    robots: tuple[RobotTag, ...] | None = None
    robot_size: tuple[float, float, float] = ROBOT_SIZE
    reference_tag: tuple[int, float, tuple[float, float, float]] | None = (20, 0.30, (-0.7, -0.45, 0.0))
    blur_sigma: float = 0.6
    read_noise: float = 1.5
    shot_noise: float = 0.05
    exposure_jitter: float = 0.05
    exposure_time: float = 0.010
    vignetting: float = 0.15
    texels_per_cell: int = 8
    noise_bank: int = 4

    def __post_init__(self) -> None:
        def put(name: str, value: Any) -> None:
            object.__setattr__(self, name, value)

        if not isinstance(self.camera, PinholeCamera):
            raise ParameterError("render.camera", self.camera, "must be a snpd.vision.PinholeCamera")
        put("center", pair("render.center", self.center))
        put("camera_height", positive("render.camera_height", self.camera_height))
        put("camera_tilt", number("render.camera_tilt", self.camera_tilt))
        if self.robots is not None:
            robots = tuple(self.robots)
            for i, r in enumerate(robots):
                if not isinstance(r, RobotTag):
                    raise ParameterError(f"render.robots[{i}]", r, "must be a snpd.vision.RobotTag")
            put("robots", robots)
        size = number_array("render.robot_size", self.robot_size, positive=True)
        if size.shape != (3,):
            raise ParameterError("render.robot_size", self.robot_size, "must be (length, width, height) in metres")
        put("robot_size", tuple(float(v) for v in size))
        if self.reference_tag is not None:
            try:
                rid, rsize, rpose = self.reference_tag
            except (TypeError, ValueError) as exc:
                raise ParameterError("render.reference_tag", self.reference_tag, "must be (id, size, (x, y, yaw)) or None") from exc
            put("reference_tag", (integer("render.reference_tag.id", rid, 0), positive("render.reference_tag.size", rsize),
                                   pose("render.reference_tag.pose", rpose)))
        for name in ("blur_sigma", "read_noise", "shot_noise", "exposure_jitter", "exposure_time"):
            put(name, nonnegative(f"render.{name}", getattr(self, name)))
        # more than 1 would make the corners negative
        put("vignetting", fraction("render.vignetting", self.vignetting, closed_top=True))
        integer("render.texels_per_cell", self.texels_per_cell, 1)
        integer("render.noise_bank", self.noise_bank, 0, "must be an integer >= 0 (0: fresh noise every frame)")

    def over(self, center: Sequence[float] | None = None, camera_height: float | None = None) -> RenderOptions:
        """These options with the camera hung over the floor point ``center`` (the reference tag moved
        with it, so that it keeps its place in the view) and/or at ``camera_height``; None keeps
        either as it is. Not for a camera placed by ``world_from_camera``."""
        if self.world_from_camera is not None and (center is not None or camera_height is not None):
            raise ParameterError("render.world_from_camera", "a 4x4 matrix",
                                 "places the camera itself: center and camera_height cannot move it")
        opts = self
        if center is not None:
            c = pair("render.center", center)
            ref = self.reference_tag
            if ref is not None:
                dx, dy = c[0] - self.center[0], c[1] - self.center[1]
                ref = (ref[0], ref[1], (ref[2][0] + dx, ref[2][1] + dy, ref[2][2]))
            opts = replace(opts, center=c, reference_tag=ref)
        if camera_height is not None:
            opts = replace(opts, camera_height=camera_height)
        return opts
