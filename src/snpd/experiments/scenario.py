"""A scenario: every parameter of one closed-loop run (the paper's Sec. 5 experiment is the default)."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from snpd.control.formation import ControllerParams
from snpd.errors import ParameterError
from snpd.experiments.build import follower_starts, formation_of, schedule_of, slip_schedule
from snpd.experiments.metrics import Metrics
from snpd.sim.measurement import CameraModelParams
from snpd.sim.paths import make_path
from snpd.sim.turtlebot3 import TurtleBot3Params

__all__ = ["Scenario", "with_lambda", "RENDER_DEFAULTS", "RENDER_KEYS"]


# Options of the rendered camera (snpd.sim.render.make_rendered_camera). The camera hangs 3.0 m
# above the floor (chosen: a typical lab ceiling; at 2 m both robots are in view in only about
# half of the frames), over (0, 0.75): its 5 degree tilt shifts the view by about 0.25 m towards
# -y, and this keeps both robots' paths on the default circle (y from -0.25 to 1.45 m) at least
# 45 px inside the image (over (0, 0.55) the follower left the view for 4 s). quad_decimate 1.5
# because at 3 m the 0.10 m tags span about 22 px and decimation 2 misses them in about 11 % of
# frames (measured).
# frame_loss: frames lost in transport (chosen, 1 %); missed detections come from the pipeline itself,
# so camera.drop_probability (the fast model's total) does not apply to the rendered camera.
RENDER_DEFAULTS: dict[str, Any] = {
    "center": [0.0, 0.75], "camera_height": 3.0, "detector": {"quad_decimate": 1.5}, "frame_loss": 0.01,
}

RENDER_KEYS = frozenset({"center", "camera_height", "detector", "checks", "world_from_camera", "calibration_frames", "frame_loss"})

@dataclass(frozen=True)
class Scenario:
    """One closed-loop run.

    ``path`` is a path specification (see :func:`snpd.sim.paths.make_path`); the default circle of
    radius 0.6 m at 0.1 m/s (chosen: the paper gives no path; leader and follower stay inside the
    2.6 m x 1.9 m field of view that the paper's camera, f = 623.7 px at 640x480, has from a 2.5 m
    ceiling). ``follower_initial`` is the follower's start pose in the leader's start frame: the
    default puts the offset point 0.28 m from the reference (chosen). ``camera_kind`` is ``"model"``
    (fast noise model) or ``"render"`` (rendered frames through the AprilTag pipeline).

    N followers: ``formation`` is a preset (``{shape, followers, spacing, chain}``) or a list of
    ``{leader, reference}`` (see :mod:`snpd.control.shapes`); ``formation_switches`` are
    ``{time, blend, **formation}`` with the references moving smoothly over ``blend`` seconds.
    Without ``formation``, ``controller.reference`` may hold one pair per follower (all following
    the lead robot). Followers start at ``follower_initial`` (one triple per follower, leader's
    start frame), or, with a formation and a single triple, at their formation places displaced by
    ``initial_offset``.
    """

    duration: float = 50.0
    seed: int = 0
    controller: ControllerParams = field(default_factory=ControllerParams)
    robot: TurtleBot3Params = field(default_factory=TurtleBot3Params)
    camera: CameraModelParams = field(default_factory=CameraModelParams)
    camera_kind: str = "model"
    path: dict[str, Any] = field(default_factory=lambda: {"kind": "circle", "radius": 0.6, "speed": 0.1})
    follower_initial: tuple[float, float, float] = (-0.9, 0.2, 0.0)
    metrics: Metrics = field(default_factory=Metrics)
    render: dict[str, Any] = field(default_factory=lambda: dict(RENDER_DEFAULTS))
    disturbances: tuple[dict[str, Any], ...] = ()
    formation: dict[str, Any] | None = None
    formation_switches: tuple[dict[str, Any], ...] = ()
    initial_offset: tuple[float, float] = (-0.2, 0.2)

    def __post_init__(self) -> None:
        if not (isinstance(self.duration, (int, float)) and np.isfinite(self.duration) and self.duration > 0):
            raise ParameterError("duration", self.duration, "must be a finite number of seconds > 0")
        if not (isinstance(self.seed, int) and not isinstance(self.seed, bool) and self.seed >= 0):
            raise ParameterError("seed", self.seed, "must be an integer >= 0")
        if self.camera_kind not in ("model", "render", "odometry"):
            raise ParameterError("camera_kind", self.camera_kind, "must be 'model', 'render' or 'odometry'")
        fi = np.asarray(self.follower_initial, dtype=float)
        if fi.shape[-1:] != (3,) or not np.all(np.isfinite(fi)):
            raise ParameterError("follower_initial", self.follower_initial, "must be finite (x, y, theta) in the leader frame")
        make_path(self.path)  # validates the path specification
        form = formation_of(self)  # validates the formation and its switches
        schedule_of(self, form)
        slip_schedule(self.disturbances, form.n + 1)
        fi = np.asarray(self.follower_initial, dtype=float)
        if fi.ndim == 2 and fi.shape[0] != form.n:
            raise ParameterError("follower_initial", self.follower_initial, f"needs one (x, y, theta) per follower ({form.n})")
        for key in self.render:
            if key not in RENDER_KEYS:
                raise ParameterError(f"render.{key}", self.render[key], f"unknown key; known keys: {', '.join(sorted(RENDER_KEYS))}")

def with_lambda(s: Scenario, lam: float) -> Scenario:
    """The same scenario with the regularization gain of both neurons set to ``lam``."""
    c = s.controller
    return replace(s, controller=replace(c, neuron_x=replace(c.neuron_x, lam=lam), neuron_y=replace(c.neuron_y, lam=lam)))
