"""Scenarios (the paper's Sec. 5 experiment is the default), metrics and run records.

A :class:`Scenario` holds every parameter of one closed-loop run. :func:`run_scenario` builds the
leader path, robots, camera and controller from it and simulates; :func:`summarize` computes the
metrics of ``summary.json``; :func:`write_run` writes a run folder (``config.yaml``,
``timeseries.csv``, ``summary.json``).
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from snpd.errors import ParameterError
from snpd.formation import ControllerParams, FormationController, world_pose
from snpd.sim.camera_model import CameraModelParams, ModelCamera, OdometryPoses
from snpd.sim.loop import run_formation
from snpd.sim.paths import make_path
from snpd.sim.turtlebot3 import TurtleBot3Params
from snpd.shapes import Formation, ReferenceSchedule, formation_from_spec

__all__ = [
    "Scenario",
    "Metrics",
    "run_scenario",
    "summarize",
    "string_stability",
    "follower_metrics",
    "formation_of",
    "follower_starts",
    "run_summary",
    "failure_time",
    "write_run",
    "timeseries_columns",
    "with_lambda",
]


@dataclass(frozen=True)
class Metrics:
    """Thresholds of the metrics. All chosen; ``failure`` follows the definition in the README."""

    converged_error: float = 0.02
    failure_error: float = 0.1
    saturation_window: float = 5.0
    saturation_share: float = 0.5
    last_window: float = 10.0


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
    ``{leader, reference}`` (see :mod:`snpd.shapes`); ``formation_switches`` are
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


def with_lambda(s: Scenario, lam: float) -> Scenario:
    """The same scenario with the regularization gain of both neurons set to ``lam``."""
    c = s.controller
    return replace(s, controller=replace(c, neuron_x=replace(c.neuron_x, lam=lam), neuron_y=replace(c.neuron_y, lam=lam)))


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


def failure_time(t: np.ndarray, err: np.ndarray, saturated: np.ndarray, m: Metrics, rate: float) -> float | None:
    """First time, after the error norm first fell under ``converged_error``, that the error exceeds
    ``failure_error`` or the trailing ``saturation_window`` (entirely after convergence) is more than
    ``saturation_share`` saturated. ``None`` if that never happens (or the run never converged)."""
    return failure_times(t, np.asarray(err, dtype=float)[None], np.asarray(saturated)[None], m, rate)[0]


def follower_metrics(
    t: np.ndarray, err: np.ndarray, sat: np.ndarray, weights_final: Any, weights_max: Any, m: Metrics, rate: float
) -> dict[str, Any]:
    """Metrics of one follower from its error norm and saturation flags over time (non-finite
    errors, e.g. gaps in a recording, are left out).

    ``weights_final`` / ``weights_max`` are ``(2, 2)``: rows the x and y neurons, columns (w1, w2).
    """
    wf, wm = np.asarray(weights_final, dtype=float)[None], np.asarray(weights_max, dtype=float)[None]
    return follower_metrics_many(t, np.asarray(err, dtype=float)[None], np.asarray(sat)[None], wf, wm, m, rate)[0]


def follower_metrics_many(
    t: np.ndarray, err: np.ndarray, sat: np.ndarray, weights_final: np.ndarray, weights_max: np.ndarray,
    m: Metrics, rate: float, block: int = 1000,
) -> list[dict[str, Any]]:
    """:func:`follower_metrics` of many runs of one follower at once (rows of ``err``, ``sat``:
    ``(runs, time)``; weights ``(runs, 2, 2)``), with the same numbers as for a single run."""
    out: list[dict[str, Any]] = []
    last = t >= t[-1] - m.last_window + 0.5 / rate
    n = err.shape[1]
    for start in range(0, err.shape[0], block):
        e = np.ascontiguousarray(err[start:start + block], dtype=float)
        sa = np.ascontiguousarray(sat[start:start + block], dtype=bool)
        ok = np.isfinite(e)
        e = np.where(ok, e, 0.0)  # gaps add nothing to the sums and are not counted
        n_all, n_last = np.sum(ok, axis=1), np.sum(ok[:, last], axis=1)
        rms_all = np.sqrt(_row_sums(e ** 2) / np.maximum(n_all, 1))
        rms_last = np.sqrt(_row_sums(e[:, last] ** 2) / np.maximum(n_last, 1))
        max_last = np.max(np.where(ok[:, last], e[:, last], -np.inf), axis=1)
        final = e[np.arange(e.shape[0]), n - 1 - np.argmax(ok[:, ::-1], axis=1)]
        sat_all, sat_last = np.mean(sa, axis=1), np.mean(sa[:, last], axis=1)
        fail = failure_times(t, e, sa, m, rate)
        for i in range(e.shape[0]):
            wf, wm = np.asarray(weights_final[start + i], dtype=float), np.asarray(weights_max[start + i], dtype=float)
            out.append({
                "final_weights": {"x": [float(v) for v in wf[0]], "y": [float(v) for v in wf[1]]},
                "max_weights": {"x": [float(v) for v in wm[0]], "y": [float(v) for v in wm[1]]},
                "rms_error_m": {"all": float(rms_all[i]) if n_all[i] else None,
                                "last_10s": float(rms_last[i]) if n_last[i] else None},
                "max_error_m_last_10s": float(max_last[i]) if n_last[i] else None,
                "final_error_m": float(final[i]) if n_all[i] else None,
                "saturation_fraction": {"all": float(sat_all[i]), "last_10s": float(sat_last[i])},
                "failure_time_s": fail[i],
            })
    return out


def _row_sums(x: np.ndarray) -> np.ndarray:
    # a sequential sum (cumsum) rather than numpy's pairwise SIMD one, whose rounding depends on
    # where a row starts in memory: a run's metrics are then the same alone and in any batch
    return np.cumsum(x, axis=1)[:, -1]


def failure_times(t: np.ndarray, err: np.ndarray, saturated: np.ndarray, m: Metrics, rate: float) -> list[float | None]:
    """:func:`failure_time` of many runs (rows of ``err`` and ``saturated``) at once: the one
    implementation of the definition."""
    B, n = err.shape
    below = err < m.converged_error
    converged = np.any(below, axis=1)
    k0 = np.argmax(below, axis=1)[:, None]
    win = max(1, int(round(m.saturation_window * rate)))
    csum = np.concatenate([np.zeros((B, 1)), np.cumsum(saturated.astype(float), axis=1)], axis=1)
    k = np.arange(n)
    full = k - win + 1 >= k0
    # csum[:, max(k + 1 - win, 0)] by slicing (a gather is several times slower)
    head = min(win - 1, n)
    lo = np.concatenate([np.repeat(csum[:, :1], head, axis=1), csum[:, :n - head]], axis=1)
    share = (csum[:, 1:] - lo) / win
    bad = (k >= k0) & ((err > m.failure_error) | (full & (share > m.saturation_share)))
    hit = converged & np.any(bad, axis=1)
    first = np.argmax(bad, axis=1)
    return [float(t[first[b]]) if hit[b] else None for b in range(B)]


def run_summary(followers: list[dict[str, Any]], s: Scenario, t: np.ndarray, valid: np.ndarray, truth: bool,
                min_distance: np.ndarray | None = None) -> dict[str, Any]:
    """The summary of a run: the first follower's metrics at top level, all of them in ``followers``;
    ``min_distance_m`` is the smallest distance between any two robots's centres over the run."""
    out: dict[str, Any] = dict(followers[0])
    if min_distance is not None and np.any(np.isfinite(min_distance)):
        out["min_distance_m"] = float(np.nanmin(min_distance))
    out.update(
        error_source="ground_truth" if truth else "measured",
        duration_s=float(t[-1] + 1.0 / s.camera.rate),
        frames_valid_fraction=float(np.mean(valid)),
        lam={"x": s.controller.neuron_x.lam, "y": s.controller.neuron_y.lam},
        followers=followers,
    )
    return out


def summarize(series: dict[str, np.ndarray], s: Scenario) -> dict[str, Any]:
    """Metrics of one run (one entry per follower in ``followers``; the first follower's are also at top level).

    Errors are the true formation errors (from the simulator's ground truth) when available, else
    the measured ones (a recording of a real run); ``error_source`` says which.
    """
    t = series["t"]
    truth = "e_x_true" in series and bool(np.all(np.isfinite(series["e_x_true"])))
    ex = series["e_x_true"] if truth else series["e_x"]
    ey = series["e_y_true"] if truth else series["e_y"]
    followers = []
    for j in range(ex.shape[1]):
        w = np.stack([series["weights_x"][:, j], series["weights_y"][:, j]], axis=1)  # (T, 2, 2)
        followers.append(follower_metrics(
            t, np.hypot(ex[:, j], ey[:, j]), series["saturated"][:, j], w[-1], w.max(axis=0), s.metrics, s.camera.rate))
    out = run_summary(followers, s, t, series["valid"], truth, series.get("min_distance"))
    form = formation_of(s)
    if any(p != 0 for p in form.parents):
        out["string_stability"] = string_stability(form.parents, t, np.hypot(ex, ey))
    return out


def string_stability(parents: tuple[int, ...], t: np.ndarray, err: np.ndarray) -> dict[str, Any]:
    """How the formation error grows along chains of followers.

    Per depth (1: follows the lead robot, 2: follows a depth-1 follower, ...): the largest RMS and
    peak error over the second half of the run (after the start transient) among the followers at
    that depth, and the ratio of each depth's values to the previous depth's. Ratios above 1 mean
    errors amplify down the chain (not string stable in this run)."""
    depth = []
    for j in range(len(parents)):
        k, dpt = j + 1, 0
        while k != 0:
            k, dpt = parents[k - 1], dpt + 1
        depth.append(dpt)
    late = t >= t[-1] / 2
    rms, peak = [], []
    depths = sorted(set(depth))
    for dpt in depths:
        cols = [j for j in range(len(parents)) if depth[j] == dpt]
        e = err[late][:, cols]
        rms.append(float(np.max(np.sqrt(np.nanmean(e**2, axis=0)))))
        peak.append(float(np.nanmax(e)))
    ratio = [rms[i + 1] / rms[i] if rms[i] > 0 else None for i in range(len(rms) - 1)]
    pratio = [peak[i + 1] / peak[i] if peak[i] > 0 else None for i in range(len(peak) - 1)]
    return {"depths": depths, "rms_error_m": rms, "peak_error_m": peak, "rms_ratio": ratio, "peak_ratio": pratio,
            "amplifies": bool(any(r is not None and r > 1.0 for r in ratio + pratio))}


def timeseries_columns(series: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    """Flatten the time series into named CSV columns (one row per control step)."""
    n_f = series["follower_pose"].shape[1]
    cols: list[tuple[str, np.ndarray]] = [
        ("t", series["t"]), ("valid", series["valid"].astype(float)),
    ]
    axes = ("x", "y", "theta")
    for i, a in enumerate(axes):
        cols.append((f"leader_{a}", series["leader_pose"][:, i]))
    for i, a in enumerate(axes):
        cols.append((f"leader_meas_{a}", series["leader_meas"][:, i]))
    cols += [("leader_v_cmd", series["leader_cmd"][:, 0]), ("leader_w_cmd", series["leader_cmd"][:, 1])]
    for j in range(n_f):
        sfx = "" if n_f == 1 else f"_{j + 1}"
        for i, a in enumerate(axes):
            cols.append((f"follower_{a}{sfx}", series["follower_pose"][:, j, i]))
        for i, a in enumerate(axes):
            cols.append((f"follower_meas_{a}{sfx}", series["follower_meas"][:, j, i]))
        if "follower_odom" in series:
            for i, a in enumerate(axes):
                cols.append((f"follower_odom_{a}{sfx}", series["follower_odom"][:, j, i]))
        for name in ("e_x", "e_y", "e_x_true", "e_y_true"):
            cols.append((name + sfx, series[name][:, j]))
        for axis in ("x", "y"):
            cols.append((f"w1_{axis}{sfx}", series[f"weights_{axis}"][:, j, 0]))
            cols.append((f"w2_{axis}{sfx}", series[f"weights_{axis}"][:, j, 1]))
            cols.append((f"P11_{axis}{sfx}", series[f"P_{axis}"][:, j, 0, 0]))
            cols.append((f"P22_{axis}{sfx}", series[f"P_{axis}"][:, j, 1, 1]))
        for name in ("u_x", "u_y", "v_raw", "w_raw", "v", "w"):
            cols.append((name + sfx, series[name][:, j]))
        cols.append(("saturated" + sfx, series["saturated"][:, j].astype(float)))
    names = [c[0] for c in cols]
    return names, np.column_stack([c[1] for c in cols])


def write_timeseries(path: Path, series: dict[str, np.ndarray]) -> None:
    names, data = timeseries_columns(series)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow(["" if not np.isfinite(v) else f"{v:.9g}" for v in row])


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``timeseries.csv`` back into named columns (empty cells become NaN)."""
    with Path(path).open(newline="") as fh:
        reader = csv.reader(fh)
        names = next(reader)
        rows = [[float(v) if v != "" else np.nan for v in row] for row in reader]
    data = np.array(rows, dtype=float).reshape(-1, len(names))
    return {n: data[:, i] for i, n in enumerate(names)}


def write_run(out_dir: str | Path, series: dict[str, np.ndarray], summary: dict[str, Any], config_yaml: str) -> Path:
    """Write one run folder: ``config.yaml``, ``timeseries.csv``, ``summary.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(config_yaml)
    write_timeseries(out / "timeseries.csv", series)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return out
