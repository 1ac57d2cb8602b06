"""Runs as a Rerun recording (the optional ``snpd[view]`` extra): the floor and the time series of
Figs 5-7 on the simulated time line ``t``, with a blueprint that lays them out side by side.

Works on plain data like the rest of :mod:`snpd.report`: each run is its ``timeseries.csv`` columns
(as :func:`snpd.experiments.records.read_timeseries` returns them) and a :class:`RunScene` of what the
columns do not say. ``rerun`` is imported inside the functions that need it, so this module imports
without it.

Entities of a run under its prefix ``/<label>`` (``/regularized``, ``/unregularized``, ``/run``):

* ``floor/<robot>``: the robot's pose as a transform (translation, yaw), with a box as wide as the
  wheel separation and an arrow along its heading; ``floor/trails/<robot>``: one segment per step,
  shown from the start up to the time cursor;
* ``floor/targets/follower_j``: where the follower's offset point should be (the formation target, in
  the world frame; under ``controller.kind: consensus`` its place in robot 0's frame);
  ``floor/offset_points/follower_j``: its offset point, ``d`` ahead of it (eq 2);
  ``floor/reference_tag``: the floor reference tag of a rendered camera;
* under consensus only, ``floor/links``: the communication graph's links at every step, a line
  between the two robots' positions (:func:`snpd.control.graphs.link_pairs`: one per pair of
  followers where one hears the other, one from robot 0, the leader, to each pinned follower), each
  from the robot heard to the one that hears it (both ways: from the lower-numbered), labelled
  ``"2 hears 1"`` or ``"1, 2 hear each other"``; ``floor/link_arrows``: an arrowhead halfway along
  each one-way link (every pinned one), pointing at the robot that hears;
* ``camera/image``: the rendered camera's frames kept by ``--rerun`` (JPEG; a run folder holds none),
  or a ROS recording's images (:mod:`snpd.ros.bag_view`), with ``camera/image/tags``: each detected
  tag's outline through its corners and its id and robot;
* ``errors/follower_j/{e_x,e_y,norm}`` (true errors, as Fig. 5; ``norm_measured`` what the controller
  saw), ``weights/follower_j/{x,y}/{w1,w2}`` (Fig. 6), ``commands/follower_j/{v,omega}`` and
  ``commands/limits/...`` (Fig. 7), ``flags/follower_j/saturated`` and ``flags/valid`` (frames valid).

A live stream logs the same entities batch by batch with :func:`log_run`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from snpd.control.formation import world_pose
from snpd.control.graphs import link_pairs
from snpd.errors import ParameterError

__all__ = ["RunScene", "recording", "log_run", "blueprint", "save", "spawn", "TIMELINE"]

TIMELINE = "t"
Columns = Mapping[str, np.ndarray]  # a run's timeseries.csv, name -> column
# one hue per run, in order (regularized blue and unregularized red as in the figures), a shade per follower
RUN_COLORS = ((31, 119, 180), (214, 39, 40), (44, 160, 44), (255, 127, 14), (148, 103, 189), (140, 86, 75))
LEADER_COLOR = (40, 40, 40)
LEADER_TAG_COLOR = (255, 190, 0)  # on the grey camera image, where the leader's dark grey would not show


@dataclass(frozen=True)
class RunScene:
    """What a run's time series do not say: ``parents`` (whom each follower follows: 0 the lead
    robot, ``k`` follower ``k``), ``d`` (the offset point's distance ahead of a follower, eq 2),
    the controller's limits ``v_max``, ``w_max``, the robots' ``wheel_separation`` (the width of the
    box drawn; the Waffle Pi's 281 x 306 mm footprint is within 2 cm of it) and the floor
    ``reference_tag`` ``(id, size, (x, y, yaw))`` or None; ``camera``: the run's kept camera frames
    (:class:`snpd.experiments.camera_frames.CameraFrames`: ``t``, ``jpeg``, ``tags``, ``width``,
    ``height``) or None; ``graph``: the consensus controller's
    :class:`~snpd.control.graphs.Graph` (its links are drawn), None under leader-follower."""

    parents: tuple[int, ...]
    d: float
    v_max: float
    w_max: float
    wheel_separation: float
    reference_tag: tuple[int, float, tuple[float, float, float]] | None = None
    camera: Any = None
    graph: Any = None


def _suffix(j: int, n: int) -> str:
    """Follower ``j``'s column suffix in timeseries.csv (as :func:`~snpd.experiments.records.timeseries_columns`)."""
    return "" if n == 1 else f"_{j + 1}"


def _column(cols: Columns, name: str, where: str) -> np.ndarray:
    if name not in cols:
        raise ParameterError(where, name, "is not a column of the run's timeseries.csv (written by another version?)")
    return np.asarray(cols[name], dtype=float)


def _robot_poses(cols: Columns, n: int, where: str) -> dict[str, np.ndarray]:
    """``name -> (steps, 3)`` true poses: ``leader``, ``follower_1``, ..."""
    poses = {"leader": np.column_stack([_column(cols, f"leader_{a}", where) for a in ("x", "y", "theta")])}
    for j in range(n):
        s = _suffix(j, n)
        poses[f"follower_{j + 1}"] = np.column_stack([_column(cols, f"follower_{a}{s}", where) for a in ("x", "y", "theta")])
    return poses


def _xyz(xy: np.ndarray, z: float = 0.0) -> np.ndarray:
    return np.column_stack([xy[:, 0], xy[:, 1], np.full(len(xy), z)])


def _shade(rgb: tuple[int, int, int], j: int) -> tuple[int, int, int]:
    """Follower ``j``'s shade of its run's colour (lighter for later followers)."""
    f = min(0.6, 0.2 * j)
    return tuple(int(c + (255 - c) * f) for c in rgb)


def _send(rec: Any, path: str, t: np.ndarray, columns: Any) -> None:
    import rerun as rr

    rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=t)], columns=columns)


def _scalars(rec: Any, path: str, t: np.ndarray, values: np.ndarray, color: tuple[int, int, int], name: str,
             width: float = 1.5) -> None:
    """One time series, its NaN steps (no measurement yet) left out; nothing for a column of NaN."""
    import rerun as rr

    ok = np.isfinite(values)
    if not ok.any():
        return
    rec.log(path, rr.SeriesLines(colors=[color], names=[name], widths=[width]), static=True)
    _send(rec, path, t[ok], rr.Scalars.columns(scalars=values[ok]))


def _log_floor(rec: Any, p: str, t: np.ndarray, cols: Columns, scene: RunScene, color: tuple[int, int, int],
               label: str, where: str) -> tuple[list[str], np.ndarray]:
    """The robots, their trails, the targets and offset points, the reference tag; returns the trails'
    entity paths and every robot's floor positions ``(n, 2)``."""
    import rerun as rr

    n = len(scene.parents)
    poses = _robot_poses(cols, n, where)
    half = scene.wheel_separation / 2
    trails = []
    for name, pose in poses.items():
        j = None if name == "leader" else int(name.split("_")[1]) - 1
        c = LEADER_COLOR if j is None else _shade(color, j)
        yaw = pose[:, 2]
        quat = np.column_stack([np.zeros_like(yaw), np.zeros_like(yaw), np.sin(yaw / 2), np.cos(yaw / 2)])
        _send(rec, f"{p}/floor/{name}", t, rr.Transform3D.columns(translation=_xyz(pose[:, :2]), quaternion=quat))
        # flat, to show the footprint from above; outlines, as the runs of a reproduce folder drive
        # the same robots over one another
        rec.log(f"{p}/floor/{name}/body", rr.Boxes3D(centers=[[0, 0, 0.02]], half_sizes=[[half, half, 0.02]], colors=[c],
                                                     fill_mode="MajorWireframe", radii=[0.007],
                                                     labels=[f"{label} {name}"], show_labels=False), static=True)
        rec.log(f"{p}/floor/{name}/heading", rr.Arrows3D(origins=[[0, 0, 0.045]], vectors=[[1.6 * half, 0, 0]], colors=[c],
                                                        radii=[0.008]), static=True)
        xyz = _xyz(pose[:, :2], 0.002)
        trail = f"{p}/floor/trails/{name}"
        trails.append(trail)
        rec.log(trail, rr.LineStrips3D.from_fields(colors=[c], radii=[0.006]), static=True)
        _send(rec, trail, t[1:], rr.LineStrips3D.columns(strips=np.stack([xyz[:-1], xyz[1:]], axis=1)))
    for j in range(n):
        _log_target(rec, p, t, cols, scene, poses, j, _shade(color, j), where)
    if scene.graph is not None:
        _log_links(rec, p, t, list(poses.values()), scene.graph, _shade(color, 3))
    if scene.reference_tag is not None:
        tid, size, (x, y, yaw) = scene.reference_tag
        rec.log(f"{p}/floor/reference_tag", rr.Boxes3D(
            centers=[[x, y, 0.001]], half_sizes=[[size / 2, size / 2, 0.001]], colors=[(120, 120, 120)],
            rotation_axis_angles=[rr.RotationAxisAngle(axis=[0, 0, 1], radians=yaw)], labels=[f"reference tag {tid}"],
            fill_mode="solid"), static=True)
    return trails, np.concatenate([pose[:, :2] for pose in poses.values()])


def _link_ends(A: np.ndarray, a: int, b: int) -> tuple[int, int, str, bool]:
    """Link ``(a, b)`` of :func:`~snpd.control.graphs.link_pairs` (``a < b``) as ``(heard, hearer,
    label, one way)``; a link both ways goes from ``a``."""
    if a == 0:
        return 0, b, f"{b} hears 0", True
    ab, ba = A[a - 1, b - 1] > 0, A[b - 1, a - 1] > 0
    if ab and ba:
        return a, b, f"{a}, {b} hear each other", False
    return (b, a, f"{a} hears {b}", True) if ab else (a, b, f"{b} hears {a}", True)


def _log_links(rec: Any, p: str, t: np.ndarray, poses: Sequence[np.ndarray], graph: Any,
               color: tuple[int, int, int]) -> None:
    """The consensus graph's links between the robots' positions at every step (``poses``: robot 0,
    then the followers, each ``(steps, 3)``); a link with an end without a position (a recording's
    gap row) is left out of that step."""
    import rerun as rr

    ends = [_link_ends(graph.adjacency, a, b) for a, b in link_pairs(graph)]
    if not ends:
        return
    heard, hearer, labels, one_way = zip(*ends)
    xy = np.stack([pose[:, :2] for pose in poses], axis=1)  # (steps, robots, 2)
    p0 = np.concatenate([xy[:, list(heard)], np.full((len(t), len(ends), 1), 0.005)], axis=2)
    p1 = np.concatenate([xy[:, list(hearer)], np.full((len(t), len(ends), 1), 0.005)], axis=2)
    ok = np.all(np.isfinite(p0), axis=2) & np.all(np.isfinite(p1), axis=2)  # (steps, links)
    rec.log(f"{p}/floor/links", rr.LineStrips3D.from_fields(colors=[color], radii=[0.004], show_labels=False), static=True)
    _send(rec, f"{p}/floor/links", t, rr.LineStrips3D.columns(
        strips=np.stack([p0[ok], p1[ok]], axis=1), labels=np.broadcast_to(np.array(labels), ok.shape)[ok].tolist(),
    ).partition(ok.sum(axis=1)))
    single = ok & np.array(one_way)[None, :]
    if single.any():
        # a short arrow ending halfway along the link: which way it goes, clear of the robots
        vec = p1 - p0
        rec.log(f"{p}/floor/link_arrows", rr.Arrows3D.from_fields(colors=[color], radii=[0.008]), static=True)
        _send(rec, f"{p}/floor/link_arrows", t, rr.Arrows3D.columns(
            origins=(p0 + 0.4 * vec)[single], vectors=(0.1 * vec)[single]).partition(single.sum(axis=1)))


def _log_camera(rec: Any, p: str, frames: Any, color: tuple[int, int, int]) -> None:
    """The kept frames at their exposure times and, on them, each detected tag: its outline through
    the corners (closed), labelled with its id and robot. Corners are in OpenCV pixels (centres at
    integers); Rerun's image space has the top-left pixel's corner at 0, so they move by half a pixel."""
    import rerun as rr

    image, t = f"{p}/camera/image", np.asarray(frames.t, dtype=float)
    _send(rec, image, t, rr.EncodedImage.columns(blob=frames.jpeg, media_type=["image/jpeg"] * len(t)))
    tags = [tag for frame in frames.tags for tag in frame]
    rec.log(f"{image}/tags", rr.LineStrips2D.from_fields(radii=[1.0], show_labels=True), static=True)
    if not tags:
        return
    # a frame without tags has none: its row clears the last frame's outlines
    _send(rec, f"{image}/tags", t, rr.LineStrips2D.columns(
        strips=[np.vstack([c, c[:1]]) + 0.5 for _, _, c in tags],
        labels=[f"{tid} {name}" if name else f"{tid}" for tid, name, _ in tags],
        colors=[LEADER_TAG_COLOR if name == "leader" else color if name else (160, 160, 160) for _, name, _ in tags],
    ).partition([len(frame) for frame in frames.tags]))


def _log_target(rec: Any, p: str, t: np.ndarray, cols: Columns, scene: RunScene, poses: dict[str, np.ndarray], j: int,
                color: tuple[int, int, int], where: str) -> None:
    """Follower ``j``'s offset point, ``d`` ahead of it (eq 2), and its target: the errors are
    reference minus offset point in the followed robot's frame (eq 3 on the true poses), so the
    target is the error vector laid off from the offset point in that frame."""
    import rerun as rr

    s, name = _suffix(j, len(scene.parents)), f"follower_{j + 1}"
    pose, parent = poses[name], poses["leader" if scene.parents[j] == 0 else f"follower_{scene.parents[j]}"]
    offset = world_pose(pose, [scene.d, 0.0, 0.0])[:, :2]
    e = np.column_stack([_column(cols, f"e_x_true{s}", where), _column(cols, f"e_y_true{s}", where), np.zeros(len(t))])
    target = world_pose(np.column_stack([offset, parent[:, 2]]), e)[:, :2]
    ok = np.all(np.isfinite(target), axis=1)
    _send(rec, f"{p}/floor/offset_points/{name}", t, rr.Points3D.columns(positions=_xyz(offset, 0.05)))
    rec.log(f"{p}/floor/offset_points/{name}", rr.Points3D.from_fields(colors=[color], radii=[0.015]), static=True)
    if ok.any():
        _send(rec, f"{p}/floor/targets/{name}", t[ok], rr.Points3D.columns(positions=_xyz(target[ok], 0.05)))
        rec.log(f"{p}/floor/targets/{name}", rr.Points3D.from_fields(colors=[color], radii=[0.03]), static=True)


def _log_series(rec: Any, p: str, t: np.ndarray, cols: Columns, scene: RunScene, color: tuple[int, int, int],
                label: str, where: str) -> None:
    """Figs 5-7 and the flags, one entity per curve."""
    n = len(scene.parents)
    for j in range(n):
        s, f = _suffix(j, n), f"follower_{j + 1}"
        c = _shade(color, j)
        who = label if n == 1 else f"{label} {f}"
        ex, ey = _column(cols, f"e_x_true{s}", where), _column(cols, f"e_y_true{s}", where)
        _scalars(rec, f"{p}/errors/{f}/e_x", t, ex, c, f"{who} e_x", 1.2)
        _scalars(rec, f"{p}/errors/{f}/e_y", t, ey, _shade(c, 2), f"{who} e_y", 1.2)
        _scalars(rec, f"{p}/errors/{f}/norm", t, np.hypot(ex, ey), c, f"{who} |e|", 2.5)
        mx, my = _column(cols, f"e_x{s}", where), _column(cols, f"e_y{s}", where)
        _scalars(rec, f"{p}/errors/{f}/norm_measured", t, np.hypot(mx, my), _shade(c, 3), f"{who} |e| measured", 1.0)
        for axis in ("x", "y"):
            for k, w in enumerate(("w1", "w2")):
                _scalars(rec, f"{p}/weights/{f}/{axis}/{w}", t, _column(cols, f"{w}_{axis}{s}", where),
                         _shade(c, 2 * k + (axis == "y")), f"{who} {w} ({axis} neuron)")
        _scalars(rec, f"{p}/commands/{f}/v", t, _column(cols, f"v{s}", where), c, f"{who} v [m/s]")
        _scalars(rec, f"{p}/commands/{f}/omega", t, _column(cols, f"w{s}", where), _shade(c, 2), f"{who} ω [rad/s]")
        _scalars(rec, f"{p}/flags/{f}/saturated", t, _column(cols, f"saturated{s}", where), c, f"{who} saturated")
    _scalars(rec, f"{p}/flags/valid", t, _column(cols, "valid", where), _shade(color, 3), f"{label} frame valid")


def _log_limits(rec: Any, p: str, t: np.ndarray, scene: RunScene, who: str) -> None:
    """The controller's limits ``±v_max``, ``±w_max`` as lines over the run (``who`` starts the
    legend's names: empty when every run has the same limits, which are then logged once)."""
    for name, value, sym in (("v_max", scene.v_max, "v"), ("w_max", scene.w_max, "ω")):
        for sign, tag in ((1, ""), (-1, "minus_")):
            _scalars(rec, f"{p}/commands/limits/{tag}{name}", t[[0, -1]], np.full(2, sign * value), (0, 0, 0),
                     f"{who}{'-' if sign < 0 else '+'}{sym} limit", 1.0)


def _prefix(label: str) -> str:
    import rerun as rr

    return "/" + rr.escape_entity_path_part(label)


# a viewer window's panes' width over their height on a 16:9 screen (1600 x 900, less the viewer's
# top bar and collapsed time panel: 1600 x 760; measured on the web viewer's screenshots)
VIEWER_ASPECT = 1600 / 760


def blueprint(labels: Sequence[str], trails: Sequence[str], bounds: tuple[float, float, float, float],
              cameras: Sequence[str] = ()) -> Any:
    """The floor seen from above on the left; then the camera images of the runs in ``cameras`` (one
    tab each), when there are any; errors, weights, commands and flags stacked on the right.
    ``bounds`` ``(x_min, x_max, y_min, y_max)`` of the robots' paths place the eye over the floor."""
    import rerun.blueprint as rrb

    pad = 0.2  # the robots' bodies and heading arrows reach past their paths
    x0, x1, y0, y1 = bounds[0] - pad, bounds[1] + pad, bounds[2] - pad, bounds[3] + pad
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    shares = [1.0] * (2 if cameras else 1) + [1.2]  # the floor, the cameras' tabs, the plots
    # the floor pane's width over its height in a viewer filling a 16:9 screen (its bars take some
    # height): narrower beside a camera, where the paths' width sets how high the eye must be
    aspect = VIEWER_ASPECT * shares[0] / sum(shares)
    height = 1.2 * max((x1 - x0) / aspect, y1 - y0, 2.0)  # the view from there takes in the paths and 2 m at least
    from_start = rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                      end=rrb.TimeRangeBoundary.cursor_relative())
    floor = rrb.Spatial3DView(
        name="floor (world frame)", origin="/", contents=[f"{_prefix(x)}/floor/**" for x in labels],
        # from above and a little south (+y up on the screen, z up when orbiting; straight above
        # with z up the viewer turned the floor upside down)
        eye_controls=rrb.EyeControls3D(position=(cx, cy - 0.15 * height, height), look_target=(cx, cy, 0.0),
                                       eye_up=(0.0, 0.0, 1.0)),
        overrides={trail: from_start for trail in trails},
    )

    def plot(group: str, title: str) -> Any:
        return rrb.TimeSeriesView(name=title, origin="/", contents=[f"{_prefix(x)}/{group}/**" for x in labels],
                                  plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop))

    plots = rrb.Vertical(plot("errors", "errors [m] (Fig. 5)"), plot("weights", "weights w1, w2 (Fig. 6)"),
                         plot("commands", "commands v [m/s], ω [rad/s] and limits (Fig. 7)"),
                         plot("flags", "saturated, frame valid"), row_shares=[1.0, 1.0, 1.0, 0.6])
    views = [rrb.Spatial2DView(name=f"camera ({x})", origin=f"{_prefix(x)}/camera") for x in cameras]
    middle = [views[0] if len(views) == 1 else rrb.Tabs(*views)] if views else []
    return rrb.Blueprint(rrb.Horizontal(floor, *middle, plots, column_shares=shares),
                         rrb.TimePanel(timeline=TIMELINE, state="collapsed"), collapse_panels=True)


def recording(runs: Mapping[str, tuple[Columns, RunScene]], application_id: str = "snpd", where: str = "RUN_DIR") -> tuple[Any, Any]:
    """A Rerun recording of ``runs`` (``label -> (timeseries columns, scene)``) and its blueprint.

    Returns ``(rec, blueprint)``: the recording stream holds everything in memory (its default sink)
    until the caller gives it a sink (``rec.save(path, default_blueprint=blueprint)`` writes an .rrd,
    :meth:`~rerun.RecordingStream.spawn` opens the viewer). ``where`` names the input in errors."""
    import rerun as rr

    if not runs:
        raise ParameterError(where, "", "holds no run")
    rec = rr.RecordingStream(application_id, recording_id=None, send_properties=False)
    rec.log("/", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    trails: list[str] = []
    floor = []
    cameras: list[str] = []  # the runs with camera frames
    limits: dict[tuple[float, float], tuple] = {}  # once per distinct pair, under the last run with it
    for i, (label, (cols, scene)) in enumerate(runs.items()):
        p, color, at = _prefix(label), RUN_COLORS[i % len(RUN_COLORS)], f"{where} ({label})"
        t = _column(cols, "t", at)
        if t.size < 2:
            raise ParameterError(at, f"{t.size} steps", "has too short a time series to show")
        run_trails, xy = log_run(rec, label, i, cols, scene, at)
        trails += run_trails
        floor.append(xy)
        if scene.camera is not None and scene.camera.t:
            _log_camera(rec, p, scene.camera, color)
            cameras.append(label)
        limits[(scene.v_max, scene.w_max)] = (p, t, scene, label)
    for p, t, scene, label in limits.values():
        _log_limits(rec, p, t, scene, f"{label} " if len(limits) > 1 else "")
    xy = np.concatenate(floor)
    bounds = (np.nanmin(xy[:, 0]), np.nanmax(xy[:, 0]), np.nanmin(xy[:, 1]), np.nanmax(xy[:, 1]))
    return rec, blueprint(list(runs), trails, tuple(float(b) for b in bounds), cameras)


def log_run(rec: Any, label: str, index: int, cols: Columns, scene: RunScene, where: str,
            limits: bool = False) -> tuple[list[str], np.ndarray]:
    """Run ``label`` (the ``index``-th, for its colour) on ``rec``: floor, Figs 5-7 and flags, and
    with ``limits`` the controller's limits over its rows (not its camera: :func:`recording` logs a
    scene's frames, a live stream its images as they come). Returns its trails' entity paths and every
    robot's floor positions ``(n, 2)``."""
    p, color = _prefix(label), RUN_COLORS[index % len(RUN_COLORS)]
    t = _column(cols, "t", where)
    trails, xy = _log_floor(rec, p, t, cols, scene, color, label, where)
    _log_series(rec, p, t, cols, scene, color, label, where)
    if limits:
        _log_limits(rec, p, t, scene, "")
    return trails, xy


def save(runs: Mapping[str, tuple[Columns, RunScene]], path: str | Path, where: str = "RUN_DIR") -> Path:
    """Write ``runs`` as an .rrd file with its blueprint."""
    rec, bp = recording(runs, where=where)
    out = Path(path)
    rec.save(out, default_blueprint=bp)
    rec.flush()
    rec.disconnect()
    return out


def spawn(runs: Mapping[str, tuple[Columns, RunScene]], where: str = "RUN_DIR") -> None:
    """Open ``runs`` in the native viewer (a new process; it stays open when we exit)."""
    rec, bp = recording(runs, where=where)
    rec.spawn(default_blueprint=bp)
    rec.flush(timeout_sec=60)
    rec.disconnect()
