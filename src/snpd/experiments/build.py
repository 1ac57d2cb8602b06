"""Building a run from a :class:`~snpd.experiments.scenario.Scenario`: leader path, robots, camera,
formation, schedules and controllers, and simulating it."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from snpd.control.formation import FormationController, world_pose
from snpd.control.shapes import Formation, ReferenceSchedule, formation_from_spec
from snpd.errors import ParameterError
from snpd.sim.loop import run_formation
from snpd.sim.measurement import ModelCamera, OdometryPoses
from snpd.sim.paths import make_path

if TYPE_CHECKING:
    from snpd.experiments.scenario import Scenario

__all__ = ["run_scenario", "formation_of", "schedule_of", "follower_starts", "slip_schedule"]


def slip_schedule(disturbances: Any, n_robots: int):
    """``slip(t) -> (n_robots, 2)`` from disturbance specs ``{robot, wheel, start, duration, slip}``
    (``robot`` 0 is the lead robot, ``k`` follower ``k``; ``wheel`` left, right or both; ``slip`` 1 means
    the wheel turns without moving the robot, as a tyre spinning in a groove). None without any."""
    events = []
    for i, d in enumerate(disturbances):
        name = f"disturbances[{i}]"
        if not isinstance(d, dict):
            raise ParameterError(name, d, "must be {robot, wheel, start, duration, slip}")
        extra = set(d) - {"robot", "wheel", "start", "duration", "slip"}
        if extra:
            raise ParameterError(f"{name}.{sorted(extra)[0]}", d[sorted(extra)[0]], "unknown key; known: robot, wheel, start, duration, slip")
        robot, wheel = d.get("robot", 1), d.get("wheel", "right")
        start, dur, amount = d.get("start"), d.get("duration"), d.get("slip", 1.0)
        if not (isinstance(robot, int) and 0 <= robot < n_robots):
            raise ParameterError(f"{name}.robot", robot, f"must be a robot index 0..{n_robots - 1} (0: the lead robot)")
        if wheel not in ("left", "right", "both"):
            raise ParameterError(f"{name}.wheel", wheel, "must be left, right or both")
        for key, v, lo in (("start", start, 0.0), ("duration", dur, 0.0)):
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and np.isfinite(v) and v >= lo):
                raise ParameterError(f"{name}.{key}", v, "must be a finite number of seconds >= 0")
        if not (isinstance(amount, (int, float)) and 0.0 <= amount <= 1.0):
            raise ParameterError(f"{name}.slip", amount, "must be in [0, 1] (1: no grip at all)")
        cols = {"left": [0], "right": [1], "both": [0, 1]}[wheel]
        events.append((robot, cols, float(start), float(start) + float(dur), float(amount)))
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
        if not isinstance(s.formation, dict):
            raise ParameterError("formation", s.formation, "must be a mapping (a preset or a list of followers)")
        return formation_from_spec(s.formation)
    # without a formation: every follower follows the lead robot; the follower count is the number
    # of references or of start poses, a single one of either being shared by all
    refs = np.atleast_2d(np.asarray(s.controller.reference, dtype=float))
    n = max(len(refs), len(np.atleast_2d(np.asarray(s.follower_initial, dtype=float))))
    if len(refs) not in (1, n):
        raise ParameterError("controller.reference", s.controller.reference, f"needs one (x*, y*) pair or one per follower ({n})")
    refs = np.broadcast_to(refs, (n, 2))
    return Formation((0,) * n, tuple(tuple(float(v) for v in r) for r in refs))

def schedule_of(s: Scenario, form: Formation | None = None) -> ReferenceSchedule:
    form = form or formation_of(s)
    switches = []
    for i, sw in enumerate(s.formation_switches):
        if not isinstance(sw, dict) or "time" not in sw:
            raise ParameterError(f"formation_switches[{i}]", sw, "must be {time, blend, shape/followers...}")
        spec = {k: v for k, v in sw.items() if k not in ("time", "blend")}
        spec.setdefault("followers", form.n) if "shape" in spec else None
        switches.append((float(sw["time"]), formation_from_spec(spec), float(sw.get("blend", 2.0))))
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
    opts = dict(s.render)
    if "center" in opts:
        opts["center"] = tuple(opts["center"])
    from snpd.experiments.scenario import RENDER_DEFAULTS

    loss = opts.pop("frame_loss", RENDER_DEFAULTS["frame_loss"])
    try:
        return make_rendered_camera(
            n_robots, rng, rate=s.camera.rate, latency_frames=s.camera.latency_frames, drop_probability=loss, **opts,
        )
    except TypeError as exc:
        raise ParameterError("render", s.render, str(exc)) from exc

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
