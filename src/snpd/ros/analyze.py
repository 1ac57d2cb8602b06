"""``snpd analyze BAG --out DIR``: a recording -> the figures and ``summary.json`` of ``snpd reproduce``.

Reads the bag with ``rosbags`` (no rclpy needed) and rebuilds the series dict of
:func:`snpd.sim.loop.run_formation`, one row per message on the first follower's
``formation_state`` (control steps and safety zeros) from its first recorded control step (time 0),
other followers and the ground truth held onto those rows. Nothing is made up where the recording
has no sample: before a series' first sample, after its last, and in a gap of more than
``GAP_PERIODS`` camera periods the values are NaN (empty in ``timeseries.csv``); a gap of the first
follower's own state gets one NaN row, so the figures' lines break there. ``summary.json`` lists
the gaps and each series' first and last sample (``recording``), and its metrics are computed from
the rows with real samples only (``metrics_window`` says which). Without ``/<robot>/ground_truth``
(only the twin has it) the true poses and errors are NaN and
:func:`snpd.experiments.metrics.summarize` uses the measured errors.
Also reports the graph's latency, from a pose's arrival at the recorder to the arrival of the
``cmd_vel`` computed from it (median, p99), and, when ``/camera/image_raw`` was recorded (render
mode, or a real camera), from an image's arrival to the arrival of the ``cmd_vel`` computed from it
(image, pose and controller state share the exposure stamp).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from snpd.experiments.build import formation_of
from snpd.experiments.config import ConfigError
from snpd.experiments.metrics import summarize
from snpd.experiments.records import check_out_folder, folder_written_whole, write_run
from snpd.control.formation import offset_point, relative_pose
from snpd.report.figures import write_figures
from snpd.ros.settings import Settings, load_settings
from snpd.ros.state_layout import STATE_FIELDS  # no ROS import: analysis runs anywhere

__all__ = ["read_bag", "check_bag", "series_from_bag", "with_gap_rows", "place_errors", "analyze", "GAP_PERIODS"]

# a series with no sample for longer than this many camera periods has a gap (chosen: one lost or
# skipped frame, two periods between samples, is normal; two in a row are not; the half period is
# for the jitter of the arrival times)
GAP_PERIODS = 2.5


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def _yaw(q: Any) -> float:
    return float(np.arctan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z)))


def _cdr_stamp(raw: bytes) -> float:
    """``header.stamp`` of a serialized message that starts with a std_msgs/Header (CDR), without
    deserializing the rest (an image is 300 kB)."""
    import struct

    order = "<" if raw[1] == 1 else ">"
    sec, nsec = struct.unpack_from(order + "iI", raw, 4)
    return sec + 1e-9 * nsec


def check_bag(bag: Path) -> None:
    """A rosbag2 recording folder, or :class:`ConfigError` naming it."""
    if not bag.exists():
        raise ConfigError("BAG", str(bag), "no such recording")
    if not bag.is_dir():
        raise ConfigError("BAG", str(bag), "is a file, not a recording folder (a rosbag2 recording is a folder with "
                          "metadata.yaml and .mcap files, as 'snpd ros bringup --record' writes it)")
    if not (bag / "metadata.yaml").is_file():
        raise ConfigError("BAG", str(bag), "is not a rosbag2 recording: it has no metadata.yaml")


def read_bag(bag: str | Path, settings: Settings) -> dict[str, Any]:
    """The topics snpd analyses, as arrays: per follower ``state`` (n, len(STATE_FIELDS)) with receive
    times, ``cmd`` receive times, (v, w) and stamps (NaN for a Twist), ``pose`` receive times and
    stamps; per robot ``truth``.
    A recording that cannot be read (damaged, truncated, of an unknown format) is a :class:`ConfigError`."""
    try:
        return _read_bag(Path(bag), settings)
    except ConfigError:
        raise
    except Exception as exc:  # noqa: BLE001 - whatever rosbags or the file's bytes raise, the bag is unreadable
        raise ConfigError("BAG", str(bag), f"cannot be read (damaged or truncated?): {type(exc).__name__}: {exc}") from exc


def _read_bag(bag: Path, settings: Settings) -> dict[str, Any]:
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    r = settings.ros
    want: dict[str, tuple[str, str]] = {}
    for f in r.followers:
        want[f"/{f}/formation_state"] = ("state", f)
        want[f"/{f}/cmd_vel"] = ("cmd", f)
        want[f"/{f}/pose"] = ("pose", f)
    for n in r.robots:
        want[f"/{n}/ground_truth"] = ("truth", n)
    want[f"/{r.leader}/pose"] = ("pose", r.leader)
    want["/camera/image_raw"] = ("image", "camera")
    out: dict[str, dict[str, list]] = {k: {} for k in ("state", "cmd", "pose", "truth", "image")}
    counts: dict[str, int] = {}
    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        conns = [c for c in reader.connections if c.topic in want]
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        for conn, t_ns, raw in reader.messages(connections=conns):
            kind, who = want[conn.topic]
            t = t_ns * 1e-9
            rows = out[kind].setdefault(who, [])
            if kind == "image":
                rows.append((t, _cdr_stamp(raw)))
                continue
            msg = reader.deserialize(raw, conn.msgtype)
            if kind == "state":
                rows.append((t, *[float(x) for x in msg.data]))
            elif kind == "cmd":
                tw = msg.twist if hasattr(msg, "twist") else msg
                rows.append((t, tw.linear.x, tw.angular.z, _stamp(msg) if hasattr(msg, "header") else np.nan))
            else:
                p = msg.pose.position
                rows.append((t, _stamp(msg), p.x, p.y, _yaw(msg.pose.orientation)))
    arrays = {k: {w: np.array(v, dtype=float) for w, v in d.items()} for k, d in out.items()}
    arrays["counts"] = counts
    return arrays


def _hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray, max_age: float) -> np.ndarray:
    """Latest ``values`` row at or before each ``t``; NaN before the first, and where the latest is
    older than ``max_age`` (a gap in the recording, or after its last sample)."""
    i = np.searchsorted(t_src, t, side="right") - 1
    out = values[np.clip(i, 0, None)].astype(float)
    out[(i < 0) | (t - t_src[np.clip(i, 0, None)] > max_age)] = np.nan
    return out


def _ffill(a: np.ndarray) -> np.ndarray:
    """Weights and covariance through safety-zero rows (NaN there: the neuron did not step, so they
    are unchanged); never before the first real value."""
    a = a.copy()
    for k in range(1, a.shape[0]):
        bad = ~np.isfinite(a[k])
        a[k][bad] = a[k - 1][bad]
    return a


def _gaps(name: str, t_src: np.ndarray, t0: float, t_end: float, max_age: float) -> list[dict[str, Any]]:
    """The stretches of ``[t0, t_end]`` (absolute times) without a sample of a series for longer than
    ``max_age``, relative to ``t0``: before its first sample, between samples, after its last."""
    edges = np.concatenate([[t0], t_src[(t_src >= t0) & (t_src <= t_end)], [t_end]])
    before = t_src[t_src < t0]
    if before.size:  # a sample before t0 covers the start
        edges[0] = before[-1]
    k = np.flatnonzero(np.diff(edges) > max_age)
    return [{"series": name, "start_s": round(float(max(edges[i], t0) - t0), 4), "end_s": round(float(edges[i + 1] - t0), 4)}
            for i in k]


def with_gap_rows(series: dict[str, np.ndarray], max_age: float) -> dict[str, np.ndarray]:
    """``series`` with one all-NaN row (``valid`` and ``saturated`` False) in each gap of its own
    time column, so that plotted lines break there."""
    t = series["t"]
    k = np.flatnonzero(np.diff(t) > max_age)
    if not k.size:
        return series
    at = k + 1
    out = {}
    for name, a in series.items():
        if name == "t":
            out[name] = np.insert(a, at, 0.5 * (t[k] + t[k + 1]))
        elif a.dtype == bool:
            out[name] = np.insert(a, at, False, axis=0)
        else:
            out[name] = np.insert(a.astype(float), at, np.nan, axis=0)
    return out


def series_from_bag(data: dict[str, Any], settings: Settings, bag: str = "BAG") -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The series (one row per recorded message of the first follower's state) and what
    ``summary.json``'s ``recording`` says about them (gaps, first and last samples, latency).
    ``bag``: the recording's name, for the messages."""
    r = settings.ros
    F = {name: i + 1 for i, name in enumerate(STATE_FIELDS)}  # +1: column 0 is the receive time
    f0 = r.followers[0]
    if f0 not in data["state"] or data["state"][f0].size == 0:
        raise ConfigError("BAG", bag, f"its topic /{f0}/formation_state has no messages: was the controller running and recorded?")
    base = data["state"][f0]
    first = np.flatnonzero(base[:, F["valid"]] == 1.0)
    if first.size == 0:
        raise ConfigError("BAG", bag, f"its topic /{f0}/formation_state has no control step (only safety zeros): did poses arrive?")
    base = base[first[0]:]  # from the first recorded control step on (before it the robots stand still)
    t_abs = base[:, F["t"]]
    max_age = GAP_PERIODS / settings.scenario.camera.rate
    n, n_f = t_abs.size, len(r.followers)
    states = [base] + [_hold(data["state"][f][:, F["t"]], data["state"][f], t_abs, max_age) if f in data["state"] else np.full_like(base, np.nan)
                       for f in r.followers[1:]]

    def col(name: str) -> np.ndarray:
        return np.stack([s[:, F[name]] for s in states], axis=1)

    series: dict[str, np.ndarray] = {"t": t_abs - t_abs[0], "valid": base[:, F["valid"]] == 1.0}
    series["leader_meas"] = base[:, [F["leader_x"], F["leader_y"], F["leader_theta"]]]
    series["follower_meas"] = np.stack([s[:, [F["follower_x"], F["follower_y"], F["follower_theta"]]] for s in states], axis=1)
    series["leader_cmd"] = np.nan_to_num(base[:, [F["leader_v"], F["leader_w"]]])
    for name in ("e_x", "e_y", "u_x", "u_y", "v_raw", "w_raw", "v", "w"):
        series[name] = col(name)
    series["saturated"] = np.nan_to_num(col("saturated")) > 0.5
    for axis in ("x", "y"):
        series[f"weights_{axis}"] = _ffill(np.stack([col(f"w1_{axis}"), col(f"w2_{axis}")], axis=-1))
        series[f"P_{axis}"] = _ffill(np.stack([np.stack([col(f"P11_{axis}"), col(f"P12_{axis}")], -1),
                                               np.stack([col(f"P12_{axis}"), col(f"P22_{axis}")], -1)], -2))
    t0, t_end = float(t_abs[0]), float(t_abs[-1])
    sources = {f"/{f}/formation_state": data["state"][f][:, F["t"]] for f in r.followers if f in data["state"]}
    truth = data["truth"]
    have_truth = all(name in truth and truth[name].size for name in r.robots)
    if have_truth:
        sources.update({f"/{name}/ground_truth": truth[name][:, 1] for name in r.robots})

        def true_pose(name: str) -> np.ndarray:
            tr = truth[name]
            return _hold(tr[:, 1], tr[:, 2:5], t_abs, max_age)  # by stamp: the exposure the state's poses share

        series["leader_pose"] = true_pose(r.leader)
        series["follower_pose"] = np.stack([true_pose(f) for f in r.followers], axis=1)
        series["e_x_true"], series["e_y_true"] = place_errors(settings, series["leader_pose"], series["follower_pose"])
    else:
        series["leader_pose"] = np.full((n, 3), np.nan)
        series["follower_pose"] = np.full((n, n_f, 3), np.nan)
        series["e_x_true"] = series["e_y_true"] = np.full((n, n_f), np.nan)
    gaps = [g for name, ts in sources.items() for g in _gaps(name, ts, t0, t_end, max_age)]
    first_last = {name: {"first_s": round(float(ts[0] - t0), 4), "last_s": round(float(ts[-1] - t0), 4), "samples": int(ts.size)}
                  for name, ts in sources.items() if ts.size}
    extra = {"ground_truth": have_truth, "time_origin": f"the first recorded control step of /{f0}/formation_state",
             "samples": first_last, "gap_threshold_s": round(max_age, 6), "gaps": gaps, "latency": latency(data, settings)}
    return series, extra


def place_errors(settings: Settings, leader: np.ndarray, followers: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(e_x, e_y)`` ``(n, n_f)``: each follower's offset point from its place, in its own
    leader's frame (:func:`_parents_and_places`), from the lead robot's poses ``(n, 3)`` and the
    followers' ``(n, n_f, 3)`` (true or measured)."""
    parents, ref = _parents_and_places(settings, followers.shape[1])
    robots = np.concatenate([leader[:, None, :], followers], axis=1)
    xh, yh = offset_point(relative_pose(robots[:, list(parents), :], followers), settings.scenario.controller.d)
    return ref[:, 0] - xh, ref[:, 1] - yh


def _parents_and_places(settings: Settings, n_f: int) -> tuple[tuple[int, ...], np.ndarray]:
    """Each follower's leader (0 the lead robot, k follower k) and its reference ``(n_f, 2)`` in
    that leader's frame, against which the true errors are taken, as the simulator measures them:
    the formation's parents and references (chains and trees measured against their own leader),
    under ``controller.kind: consensus`` the places of the formation in the lead robot's frame,
    without a formation ``controller.reference`` against the lead robot."""
    s = settings.scenario
    if s.formation is not None or s.controller.kind == "consensus":
        form = formation_of(s)
        return form.parents, np.asarray(form.references, dtype=float)
    return (0,) * n_f, np.broadcast_to(np.atleast_2d(np.asarray(s.controller.reference, dtype=float)), (n_f, 2))


def _metric_rows(series: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The rows the metrics are computed from: those with every robot's ground truth (all rows of a
    recording without it). Weights are filled from the follower's nearest real sample: they enter
    only as the final and the largest value, which that does not change."""
    keep = np.all(np.isfinite(series["e_x_true"]), axis=1) | ~np.any(np.isfinite(series["e_x_true"]))
    rows = {k: v[keep] for k, v in series.items()}
    for axis in ("x", "y"):
        w = _ffill(rows[f"weights_{axis}"])
        rows[f"weights_{axis}"] = _ffill(w[::-1])[::-1]
    t = rows["t"]
    window = {"start_s": float(t[0]) if t.size else None, "end_s": float(t[-1]) if t.size else None,
              "rows": int(keep.sum()), "rows_left_out": int((~keep).sum()),
              "note": "metrics from recorded samples only: rows without every robot's ground truth are left out"}
    return rows, window


def latency(data: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Arrival of a follower pose at the recorder -> arrival of the cmd_vel computed from it
    (negative where the cmd_vel was sent before the pose was published: the localizer in the
    controller's process); with recorded images, ``image``: arrival of the image -> arrival of that
    cmd_vel."""
    out = _latency(data, settings, lambda f: data["pose"].get(f))
    img = data.get("image", {}).get("camera")
    if img is not None and img.size:
        out["image"] = _latency(data, settings, lambda f: img)
    return out


def _latency(data: dict[str, Any], settings: Settings, source) -> dict[str, Any]:  # noqa: ANN001
    F = {name: i + 1 for i, name in enumerate(STATE_FIELDS)}
    lat = []
    for f in settings.ros.followers:
        st, cmd, pose = data["state"].get(f), data["cmd"].get(f), source(f)
        if st is None or cmd is None or pose is None or not (st.size and cmd.size and pose.size):
            continue
        by_stamp = {round(s, 6): t for t, s in pose[:, :2]}
        # a TwistStamped carries the step's time (the state's t): the cmd_vel of that step exactly
        # (with the localizer in the controller's process it goes out before the pose is published)
        cmd_at = {round(s, 6): t for t, s in cmd[:, [0, 3]] if np.isfinite(s)}
        for row in st[st[:, F["valid"]] == 1.0]:
            t_pose = by_stamp.get(round(row[F["stamp"]], 6))
            if t_pose is None:
                continue
            t_cmd = cmd_at.get(round(row[F["t"]], 6))
            if t_cmd is None:  # a Twist: the first cmd_vel after the pose
                k = np.searchsorted(cmd[:, 0], t_pose, side="left")
                t_cmd = cmd[k, 0] if k < cmd.shape[0] else None
            if t_cmd is not None and abs(t_cmd - t_pose) < 1.0:
                lat.append(t_cmd - t_pose)
    if not lat:
        return {"samples": 0}
    a = np.array(lat)
    return {"samples": int(a.size), "median_s": float(np.median(a)), "p99_s": float(np.percentile(a, 99)), "max_s": float(a.max())}


def analyze(bag: str | Path, out_dir: str | Path, config: str | Path | None = None) -> dict[str, Any]:
    """Write the figures, ``summary.json``, ``timeseries.csv`` and ``config.yaml`` of recording ``bag``
    to ``out_dir`` (whole or not at all). Raises :class:`ConfigError` naming the bag or ``--out``."""
    bag = Path(bag)
    check_out_folder(out_dir)  # before the work: a bad --out is said at once
    check_bag(bag)
    cfg = config or (bag / "snpd_config.yaml" if (bag / "snpd_config.yaml").is_file() else None)
    settings = load_settings(cfg)
    data = read_bag(bag, settings)
    series, extra = series_from_bag(data, settings, str(bag))
    s = settings.scenario
    rows, window = _metric_rows(series)
    if not rows["t"].size:
        raise ConfigError("BAG", str(bag), "has no control step with every robot's ground truth: nothing to measure")
    summary = summarize(rows, s)
    summary["metrics_window"] = window
    summary["recording"] = {"bag": str(bag), "topics": data["counts"], **extra}
    shown = with_gap_rows(series, extra["gap_threshold_s"])
    with folder_written_whole(out_dir) as out:
        write_run(out, shown, summary, (Path(cfg).read_text() if cfg else "# defaults\n"))
        write_figures({"recorded": (shown, summary)}, out, (s.controller.limits.v_max, s.controller.limits.w_max), s.metrics)
    return summary
