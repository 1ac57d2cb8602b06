"""Building a run from a :class:`~snpd.experiments.scenario.Scenario`: leader path, robots, camera,
formation, schedules and controllers, and simulating it."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from snpd.control.formation import FormationController, world_pose
from snpd.control.shapes import Formation, ReferenceSchedule, formation_from_spec
from snpd.errors import ParameterError
from snpd.sim.loop import run_formation
from snpd.sim.measurement import ModelCamera, OdometryPoses
from snpd.sim.paths import make_path

if TYPE_CHECKING:
    from collections.abc import Sequence

    from snpd.experiments.scenario import Disturbance, Scenario

__all__ = ["run_scenario", "formation_of", "schedule_of", "follower_starts", "slip_schedule"]


def slip_schedule(disturbances: Sequence[Disturbance], n_robots: int):
    """``slip(t) -> (n_robots, 2)`` from the scenario's :class:`~snpd.experiments.scenario.Disturbance`
    s (the slip of each robot's left and right wheel; overlapping slips of a wheel: the largest).
    None without any."""
    events = [(d.robot, {"left": [0], "right": [1], "both": [0, 1]}[d.wheel], d.start, d.start + d.duration, d.slip)
              for d in disturbances]
    if not events:
        return None

    def slip(t: float) -> np.ndarray:
        out = np.zeros((n_robots, 2))
        for robot, cols, t0, t1, amount in events:
            if t0 <= t < t1:
                out[robot, cols] = np.maximum(out[robot, cols], amount)
        return out

    return slip

def formation_of(s: Scenario) -> Formation:
    """Who follows whom and at which reference (the paper's single follower by default)."""
    if s.formation is not None:
        return formation_from_spec(s.formation)
    # without a formation: every follower follows the lead robot; the follower count is the number
    # of references or of start poses, a single one of either being shared by all
    refs = np.atleast_2d(np.asarray(s.controller.reference, dtype=float))
    n = max(len(refs), len(np.atleast_2d(np.asarray(s.follower_initial, dtype=float))))
    refs = np.broadcast_to(refs, (n, 2))
    return Formation((0,) * n, tuple(tuple(float(v) for v in r) for r in refs))

def schedule_of(s: Scenario, form: Formation | None = None) -> ReferenceSchedule:
    form = form or formation_of(s)
    switches = [(sw.time, formation_from_spec(sw.formation, form.n), sw.blend) for sw in s.formation_switches]
    return ReferenceSchedule(form, switches)

def follower_starts(s: Scenario, form: Formation | None = None) -> np.ndarray:
    """Start poses ``(n_followers, 3)`` in the lead robot's start frame."""
    form = form or formation_of(s)
    fi = np.atleast_2d(np.asarray(s.follower_initial, dtype=float))
    if s.formation is None or fi.shape[0] > 1:
        return np.broadcast_to(fi, (form.n, 3)).copy()
    place = form.positions() - [s.controller.d, 0.0] + np.asarray(s.initial_offset, dtype=float)
    return np.column_stack([place, np.zeros(form.n)])

def _make_camera(s: Scenario, n_robots: int, rng: np.random.Generator):
    if s.camera_kind == "model":
        return ModelCamera(s.camera, rng)
    if s.camera_kind == "odometry":
        return OdometryPoses(latency_frames=1)
    try:
        from snpd.sim.render import make_rendered_camera
    except ImportError as exc:  # the optional vision dependencies
        raise ParameterError("camera_kind", "render", f"needs the vision extra (pip install 'snpd[vision]'): {exc}") from exc
    r = s.render
    return make_rendered_camera(
        n_robots, rng, rate=s.camera.rate, latency_frames=s.camera.latency_frames, drop_probability=r.frame_loss,
        center=r.center, camera_height=r.camera_height, detector=r.detector.kwargs(), checks=r.checks,
        world_from_camera=r.world_from_camera, calibration_frames=r.calibration_frames,
    )

def run_scenario(
    s: Scenario, base_dir: str | Path | None = None, controller: FormationController | None = None
) -> dict[str, np.ndarray]:
    """Simulate the scenario; return the time series of :func:`snpd.sim.loop.run_formation`.

    ``controller`` replaces the scenario's SNPD controller (e.g. a baseline with the same
    interface); by default it is built from ``s.controller``."""
    path = make_path(s.path, base_dir)
    form = formation_of(s)
    follower0 = world_pose(np.asarray(path.initial_pose), follower_starts(s, form))
    rng = np.random.default_rng(s.seed)
    camera = _make_camera(s, 1 + form.n, rng)
    controller = controller or FormationController(s.controller)
    return run_formation(path, follower0, controller, camera, s.duration, s.camera.rate, s.robot,
                         parents=form.parents, references=schedule_of(s, form).at,
                         slip=slip_schedule(s.disturbances, form.n + 1))
