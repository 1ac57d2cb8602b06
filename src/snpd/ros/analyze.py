"""``snpd analyze BAG --out DIR``: a recording -> the figures and ``summary.json`` of ``snpd reproduce``.

Reads the bag with ``rosbags`` (no rclpy needed) and rebuilds the series dict of
:func:`snpd.sim.loop.run_formation`, one row per message on the first follower's
``formation_state`` (control steps and safety zeros), other followers zero-order held onto those
rows. What a real recording lacks is NaN: without ``/<robot>/ground_truth`` (only the twin has it)
the true poses and errors are NaN and :func:`snpd.experiments.metrics.summarize` uses the measured errors.
Also reports the graph's latency, from a pose's arrival at the recorder to the arrival of the
``cmd_vel`` computed from it (median, p99), and, when ``/camera/image_raw`` was recorded (render
mode, or a real camera), from an image's arrival to the arrival of the ``cmd_vel`` computed from it
(image, pose and controller state share the exposure stamp).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from snpd.experiments.config import ConfigError
from snpd.experiments.metrics import summarize
from snpd.experiments.records import write_run
from snpd.control.formation import offset_point, relative_pose
from snpd.report.figures import write_figures
from snpd.ros.settings import Settings, load_settings
from snpd.ros.state_layout import STATE_FIELDS  # no ROS import: analysis runs anywhere

__all__ = ["read_bag", "series_from_bag", "analyze"]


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


def read_bag(bag: str | Path, settings: Settings) -> dict[str, Any]:
    """The topics snpd analyses, as arrays: per follower ``state`` (n, len(STATE_FIELDS)) with receive
    times, ``cmd`` receive times and (v, w), ``pose`` receive times and stamps; per robot ``truth``."""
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
                rows.append((t, tw.linear.x, tw.angular.z))
            else:
                p = msg.pose.position
                rows.append((t, _stamp(msg), p.x, p.y, _yaw(msg.pose.orientation)))
    arrays = {k: {w: np.array(v, dtype=float) for w, v in d.items()} for k, d in out.items()}
    arrays["counts"] = counts
    return arrays


def _hold(t_src: np.ndarray, values: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Latest ``values`` row at or before each ``t`` (NaN before the first)."""
    i = np.searchsorted(t_src, t, side="right") - 1
    out = values[np.clip(i, 0, None)].astype(float)
    out[i < 0] = np.nan
    return out


def _ffill(a: np.ndarray) -> np.ndarray:
    a = a.copy()
    for k in range(1, a.shape[0]):
        bad = ~np.isfinite(a[k])
        a[k][bad] = a[k - 1][bad]
    return a


def series_from_bag(data: dict[str, Any], settings: Settings) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    r = settings.ros
    F = {name: i + 1 for i, name in enumerate(STATE_FIELDS)}  # +1: column 0 is the receive time
    f0 = r.followers[0]
    if f0 not in data["state"] or data["state"][f0].size == 0:
        raise ConfigError("BAG", f"/{f0}/formation_state", "has no messages: was the controller running and recorded?")
    base = data["state"][f0]
    first = np.flatnonzero(base[:, F["valid"]] == 1.0)
    if first.size == 0:
        raise ConfigError("BAG", f"/{f0}/formation_state", "has no control step (only safety zeros): did poses arrive?")
    base = base[first[0]:]  # from the first control step on (before it the robots stand still)
    t_abs = base[:, F["t"]]
    n, n_f = t_abs.size, len(r.followers)
    states = [base] + [_hold(data["state"][f][:, F["t"]], data["state"][f], t_abs) if f in data["state"] else np.full_like(base, np.nan)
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
    w0x = np.asarray(settings.scenario.controller.neuron_x.w0, dtype=float)
    w0y = np.asarray(settings.scenario.controller.neuron_y.w0, dtype=float)
    for axis, w0 in (("x", w0x), ("y", w0y)):
        w = np.stack([col(f"w1_{axis}"), col(f"w2_{axis}")], axis=-1)
        w[0][~np.isfinite(w[0])] = np.broadcast_to(w0, w[0].shape)[~np.isfinite(w[0])]
        series[f"weights_{axis}"] = _ffill(w)
        P = np.stack([np.stack([col(f"P11_{axis}"), col(f"P12_{axis}")], -1), np.stack([col(f"P12_{axis}"), col(f"P22_{axis}")], -1)], -2)
        P0 = np.asarray(settings.scenario.controller.neuron_x.P0 if axis == "x" else settings.scenario.controller.neuron_y.P0)
        P[0][~np.isfinite(P[0])] = np.broadcast_to(P0, P[0].shape)[~np.isfinite(P[0])]
        series[f"P_{axis}"] = _ffill(P)
    truth = data["truth"]
    have_truth = all(name in truth and truth[name].size for name in r.robots)
    if have_truth:
        def true_pose(name: str) -> np.ndarray:
            tr = truth[name]
            held = _hold(tr[:, 1], tr[:, 2:5], t_abs)
            held[~np.isfinite(held[:, 0])] = tr[0, 2:5]  # before the first recorded sample
            return held

        series["leader_pose"] = true_pose(r.leader)
        series["follower_pose"] = np.stack([true_pose(f) for f in r.followers], axis=1)
        ref = np.atleast_2d(np.asarray(settings.scenario.controller.reference, dtype=float))
        ref = np.broadcast_to(ref, (n_f, 2))
        xh, yh = offset_point(relative_pose(series["leader_pose"][:, None, :], series["follower_pose"]), settings.scenario.controller.d)
        series["e_x_true"], series["e_y_true"] = ref[:, 0] - xh, ref[:, 1] - yh
    else:
        series["leader_pose"] = np.full((n, 3), np.nan)
        series["follower_pose"] = np.full((n, n_f, 3), np.nan)
        series["e_x_true"] = series["e_y_true"] = np.full((n, n_f), np.nan)
    return series, {"ground_truth": have_truth, "latency": latency(data, settings)}


def latency(data: dict[str, Any], settings: Settings) -> dict[str, Any]:
    """Arrival of a follower pose at the recorder -> arrival of the cmd_vel computed from it; with
    recorded images, ``image``: arrival of the image -> arrival of that cmd_vel."""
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
        for row in st[st[:, F["valid"]] == 1.0]:
            t_pose = by_stamp.get(round(row[F["stamp"]], 6))
            if t_pose is None:
                continue
            k = np.searchsorted(cmd[:, 0], t_pose, side="left")  # the first cmd_vel after the pose
            if k < cmd.shape[0] and cmd[k, 0] - t_pose < 1.0:
                lat.append(cmd[k, 0] - t_pose)
    if not lat:
        return {"samples": 0}
    a = np.array(lat)
    return {"samples": int(a.size), "median_s": float(np.median(a)), "p99_s": float(np.percentile(a, 99)), "max_s": float(a.max())}


def analyze(bag: str | Path, out_dir: str | Path, config: str | Path | None = None) -> dict[str, Any]:
    bag = Path(bag)
    if not bag.exists():
        raise ConfigError("BAG", str(bag), "no such recording")
    cfg = config or (bag / "snpd_config.yaml" if (bag / "snpd_config.yaml").is_file() else None)
    settings = load_settings(cfg)
    data = read_bag(bag, settings)
    series, extra = series_from_bag(data, settings)
    s = settings.scenario
    summary = summarize(series, s)
    summary["recording"] = {"bag": str(bag), "topics": data["counts"], **extra}
    out = Path(out_dir)
    write_run(out, series, summary, (Path(cfg).read_text() if cfg else "# defaults\n"))
    write_figures({"recorded": (series, summary)}, out, (s.controller.limits.v_max, s.controller.limits.w_max), s.metrics)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
