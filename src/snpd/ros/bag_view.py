"""A recording of ``snpd ros bringup --record`` as the runs of a Rerun recording (``snpd view BAG``),
and the pieces the live stream (:mod:`snpd.ros.rerun_bridge`) shares with it. No rclpy: rosbags.

The series are :func:`snpd.ros.analyze.series_from_bag`'s, with the rows ``snpd analyze`` writes
(one per recorded control step of the first follower, its time 0; a row of NaN in each gap), as
``timeseries.csv`` columns for :func:`snpd.report.rerun_view.recording`. A recording without
ground truth (real robots) has no true poses: the floor and the errors are then the measured ones,
what the controller saw (in ``timeseries.csv`` the true columns stay empty; under consensus the errors
of the measured poses from the places, :func:`run_columns`). The camera, when
recorded: ``/camera/detections/compressed`` (the localizer's annotated image, JPEG already: its bytes
are shown as they are), else ``/camera/image_raw``, at most :data:`MAX_RATE` frames a second, each
at its stamp (exposure) on the run's time line, as JPEG (:func:`jpeg`: by Pillow, which rerun-sdk
depends on; a 640x480 RGB frame is 0.9 MB raw, some 50 kB so) in the rendered runs'
:class:`~snpd.experiments.camera_frames.CameraFrames`, with no tag outlines of their own (the
detections have theirs drawn in).
"""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from snpd.experiments.camera_frames import JPEG_QUALITY, CameraFrames
from snpd.experiments.config import ConfigError
from snpd.experiments.records import timeseries_columns
from snpd.ros.analyze import check_bag, place_errors, read_bag, series_from_bag, with_gap_rows
from snpd.ros.settings import Settings, load_settings
from snpd.ros.state_layout import STATE_FIELDS

__all__ = ["is_bag", "bag_runs", "run_columns", "scene_of", "time_origin", "camera_frames", "jpeg", "log_image",
           "log_jpeg", "compressed_jpeg", "CAMERA_TOPICS", "MAX_RATE"]

# in order of preference; the first is snpd.ros.localizer.DETECTIONS_TOPIC (not imported: no rclpy here)
CAMERA_TOPICS = ("/camera/detections/compressed", "/camera/image_raw")
# chosen: enough to follow the tags (the robots move 2-5 cm in 0.2 s); the raw camera's 30 Hz would
# make a minute's recording 1800 frames
MAX_RATE = 5.0


def jpeg(image: np.ndarray) -> bytes:
    """``image`` (``(h, w)`` mono or ``(h, w, 3)`` RGB uint8) as JPEG bytes, at the rendered runs' quality."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(image)).save(buf, format="JPEG", quality=JPEG_QUALITY)
    return buf.getvalue()


def log_image(rec: Any, prefix: str, t: float, image: np.ndarray) -> None:
    """One image at time ``t`` on ``rec``, on the camera entity of the run ``prefix`` (``/<label>``)."""
    log_jpeg(rec, prefix, t, jpeg(image))


def log_jpeg(rec: Any, prefix: str, t: float, data: bytes) -> None:
    """:func:`log_image` of an image that is JPEG already (``data``: its bytes)."""
    import rerun as rr

    from snpd.report.rerun_view import TIMELINE

    rec.set_time(TIMELINE, duration=t)
    rec.log(f"{prefix}/camera/image", rr.EncodedImage(contents=data, media_type="image/jpeg"))
    rec.reset_time()


def compressed_jpeg(fmt: str, data: Any) -> tuple[bytes, tuple[int, int]] | None:
    """A sensor_msgs/CompressedImage's JPEG bytes and ``(width, height)`` (read from the JPEG
    header), or None when it is not a readable JPEG (another ``format``, damaged data)."""
    from PIL import Image, UnidentifiedImageError

    if "jpeg" not in fmt.lower() and "jpg" not in fmt.lower():
        return None
    raw = bytes(data)
    try:
        with Image.open(io.BytesIO(raw)) as im:
            return (raw, im.size) if im.format == "JPEG" else None
    except (UnidentifiedImageError, OSError):
        return None


def is_bag(folder: str | Path) -> bool:
    """Whether ``folder`` is an MCAP rosbag2 recording (``metadata.yaml`` and ``.mcap`` files)."""
    d = Path(folder)
    return d.is_dir() and (d / "metadata.yaml").is_file() and any(d.glob("*.mcap"))


def time_origin(data: Mapping[str, Any], settings: Settings) -> float | None:
    """The time 0 of :func:`~snpd.ros.analyze.series_from_bag` (the first follower's first control
    step, absolute s), or None before there is one."""
    state = data["state"].get(settings.ros.followers[0])
    if state is None or not state.size:
        return None
    valid = np.flatnonzero(state[:, 1 + STATE_FIELDS.index("valid")] == 1.0)  # +1: column 0 is the receive time
    return float(state[valid[0], 1 + STATE_FIELDS.index("t")]) if valid.size else None


def run_columns(series: Mapping[str, np.ndarray], measured: bool | None = None,
                settings: Settings | None = None) -> dict[str, np.ndarray]:
    """``timeseries.csv``'s columns of ``series``; without ground truth (``measured``; None: when
    ``series`` has none) the true poses and errors are the measured ones (the floor then shows where
    the controller saw the robots). Under ``controller.kind: consensus`` (``settings``) the
    controller's errors are consensus errors, not a follower's distance from its place: the errors
    shown are then those of the measured poses from the places in robot 0's frame, as the true
    ones are taken (:func:`snpd.ros.analyze.series_from_bag`)."""
    if measured if measured is not None else not np.isfinite(series["e_x_true"]).any():
        ex, ey = series["e_x"], series["e_y"]
        if settings is not None and settings.scenario.controller.kind == "consensus":
            ex, ey = place_errors(settings, series["leader_meas"], series["follower_meas"])
        series = {**series, "leader_pose": series["leader_meas"], "follower_pose": series["follower_meas"],
                  "e_x_true": ex, "e_y_true": ey}
    names, data = timeseries_columns(dict(series))
    return {n: data[:, i] for i, n in enumerate(names)}


def scene_of(settings: Settings, camera: Any = None) -> Any:
    """The :class:`~snpd.report.rerun_view.RunScene` of a graph's settings: its formation, limits,
    robots, the consensus graph (under ``controller.kind: consensus``) and the floor reference tag (the ``vision:`` section's, else the twin's rendered one)."""
    from snpd.experiments.build import formation_of, graph_of
    from snpd.report.rerun_view import RunScene

    s = settings.scenario
    tag = None
    ref = (settings.vision or {}).get("reference_tag")
    if isinstance(ref, dict) and {"id", "size", "pose"} <= set(ref):
        tag = (int(ref["id"]), float(ref["size"]), tuple(float(v) for v in ref["pose"]))
    elif s.camera_kind == "render":
        try:
            from snpd.ros.vision_plugins import render_options
        except ImportError:  # the vision extra; the view goes without the tag
            pass
        else:
            tag = render_options(s, settings.vision).reference_tag
    lim = s.controller.limits
    return RunScene(parents=formation_of(s).parents,
                    d=s.controller.d, v_max=lim.v_max, w_max=lim.w_max, wheel_separation=s.robot.wheel_separation,
                    reference_tag=tag, camera=camera, graph=graph_of(s))


def camera_frames(bag: str | Path, t0: float, topic: str | None = None) -> Any:
    """The recorded camera (``topic``, or the first of :data:`CAMERA_TOPICS` with messages) as
    :class:`~snpd.experiments.camera_frames.CameraFrames` at ``stamp - t0``, at most :data:`MAX_RATE`
    a second; None without camera images."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from snpd.ros.images import BadInput, image_array

    with AnyReader([Path(bag)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        counts = {}
        for c in reader.connections:
            counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
        topic = topic or next((name for name in CAMERA_TOPICS if counts.get(name)), None)
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            return None
        frames = None
        last = -np.inf
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            t = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec - t0
            if t < last + 1.0 / MAX_RATE - 1e-6:
                continue
            if hasattr(msg, "format"):  # CompressedImage
                found = compressed_jpeg(msg.format, msg.data)
                if found is None:
                    continue
                data, size = found
            else:
                try:
                    image = image_array(msg.height, msg.width, msg.encoding, msg.step, msg.data, msg.is_bigendian)
                except BadInput:  # what the localizer would reject is not shown either
                    continue
                data, size = jpeg(image), (image.shape[1], image.shape[0])
            frames = frames or CameraFrames(*size)
            frames.t.append(t)
            frames.jpeg.append(data)
            frames.tags.append([])
            last = t
    return frames


def bag_runs(bag: str | Path, where: str = "BAG") -> dict[str, tuple[dict[str, np.ndarray], Any]]:
    """``{bag folder name: (timeseries columns, scene)}`` of a recording, with its camera. Raises
    :class:`ConfigError` naming ``where`` for a folder that is not a readable recording of a run."""
    bag = Path(bag)
    check_bag(bag)
    cfg = bag / "snpd_config.yaml"
    try:
        settings = load_settings(cfg if cfg.is_file() else None)
    except ConfigError as exc:
        raise ConfigError(f"{where} ({cfg.name}): {exc.name}", exc.value, exc.reason) from exc
    data = read_bag(bag, settings)
    series, extra = series_from_bag(data, settings, str(bag))
    shown = with_gap_rows(series, extra["gap_threshold_s"])  # the rows of snpd analyze's timeseries.csv
    try:
        camera = camera_frames(bag, time_origin(data, settings))
    except Exception as exc:  # noqa: BLE001 - as read_bag: whatever rosbags raises, the bag is unreadable
        raise ConfigError(where, str(bag), f"its camera images cannot be read: {type(exc).__name__}: {exc}") from exc
    return {bag.resolve().name or "recording": (run_columns(shown, settings=settings), scene_of(settings, camera))}
