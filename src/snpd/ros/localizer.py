"""``localizer``: ``/camera/image_raw`` + ``/camera/camera_info`` -> ``/<robot>/pose``.

The image work is a plug-in, ``ros.locator = "package.module:make_locate"`` (default
:func:`snpd.ros.vision_plugins.make_locate`: snpd.vision's AprilTag detector and floor-plane
localizer), called as ``make_locate(scenario, robots, vision, base_dir)`` (``vision``: the config's
``vision:`` mapping or None) and returning ``locate(image, intrinsics, stamp) -> {robot: (x, y, theta)}``
(``image``: ``(h, w)`` mono or ``(h, w, 3)`` RGB uint8; ``intrinsics``: :class:`snpd.ros.images.Intrinsics`;
``stamp``: the image's time, s). This node only checks and converts: wrong encoding or size, empty
images, missing or invalid camera_info (zero focal length), a failing or non-finite ``locate`` —
each is logged (rate-limited) and produces no pose, so the controller's stale limit stops the
robots. A :class:`~snpd.experiments.config.ConfigError` from ``locate`` says the config cannot
work (the default plug-in's :class:`~snpd.ros.vision_plugins.CalibrationFailed`: the floor
reference tag not found within ``vision.calibration_timeout``): it is logged as an error and the
node exits with code 1. Poses are published in frame ``world`` with the image's stamp; each
function in ``pose_sinks`` (the controller, when it runs this node in its process) gets them first. The time ``locate`` takes
per frame is logged every ``STATS_PERIOD`` seconds and at shutdown (median, p99, max); at shutdown
also the time from the image callback's start to its last pose published (conversion, ``locate``, publishing).

Tracking: a plug-in with an ``audit(image)`` method (the default: the TagTracker's periodic
full-frame search, ``vision.full_search_every``) has it called after the image's poses are
published, so the full search is not in the image -> pose path.

Annotated image: when ``locate`` has an ``annotate(image) -> RGB array`` method (the default plug-in:
tag outlines, ids and robot names), every ``vision.detections_every``-th image (default 0: never)
is published on :data:`DETECTIONS_TOPIC` (sensor_msgs/CompressedImage, JPEG, the input's stamp and
frame; ``format`` as image_transport's compressed plug-in writes it, so RViz2, Foxglove and
``image_transport`` read it as the ``compressed`` transport of ``/camera/detections``) only while
that topic has a subscriber, and only after the poses are published: the drawing never delays a
pose. Compressed: an rgb8 image (0.9 MB) is larger than FastDDS's default 512 kB shared-memory
segment, goes in UDP fragments, and best effort most were lost before the recorder; a JPEG of it
(some 60 kB) fits. The raw image (sensor_msgs/Image, rgb8) still goes on :data:`RAW_DETECTIONS_TOPIC`
while something subscribes to that (image_transport's raw transport; the recorder does not): each
form is made only while it has a subscriber. The count of JPEGs published is logged at shutdown.
"""

from __future__ import annotations

import sys
import time
from typing import Callable

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CompressedImage

from snpd.experiments.config import ConfigError
from snpd.ros import conversions as cv
from snpd.ros.images import BadInput, Intrinsics
from snpd.ros.runtime import SnpdNode, run_node, spread_ms
from snpd.ros.settings import load_factory
from snpd.vision.settings import VisionSettings

__all__ = ["LocalizerNode", "main", "STATS_PERIOD", "DETECTIONS_TOPIC", "RAW_DETECTIONS_TOPIC", "compressed_msg"]

STATS_PERIOD = 10.0
RAW_DETECTIONS_TOPIC = "/camera/detections"
DETECTIONS_TOPIC = RAW_DETECTIONS_TOPIC + "/compressed"  # image_transport's name: base topic + /compressed
JPEG_QUALITY = 90  # chosen: tag outlines and ids stay sharp; image_transport's default is 95


def compressed_msg(rgb: np.ndarray, stamp: float, frame_id: str, quality: int = JPEG_QUALITY):
    """``rgb`` (``(h, w, 3)`` uint8) as a sensor_msgs/CompressedImage, JPEG. ``format`` as
    compressed_image_transport's publisher writes it (ros-perception/image_transport_plugins,
    compressed_image_transport/src/compressed_publisher.cpp: the source encoding, "; jpeg compressed ",
    then the target bgr8: OpenCV encodes BGR input, a standard JPEG)."""
    import cv2

    ok, data = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise ValueError("cv2.imencode could not encode the image as JPEG")
    msg = CompressedImage()
    cv.sec_to_stamp(stamp, msg.header.stamp)
    msg.header.frame_id = frame_id
    msg.format = "rgb8; jpeg compressed bgr8"
    msg.data = data.tobytes()
    return msg


class LocalizerNode(SnpdNode):
    def __init__(self) -> None:
        super().__init__("localizer")
        r = self.settings.ros
        self.names = list(r.robots)
        t0 = time.perf_counter()
        self.locate = load_factory(r.locator, "locator")(self.settings.scenario, tuple(self.names),
                                                          self.settings.vision, self.settings.base_dir)
        if hasattr(self.locate, "log"):
            self.locate.log = self.get_logger().info
        self.intrinsics: Intrinsics | None = None
        self.pose_sinks: list[Callable[[str, object], None]] = []  # (robot, PoseStamped) in this process
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        self.pose_pub = {n: self.create_publisher(cv.PoseStamped, f"/{n}/pose", qos) for n in self.names}
        self.create_subscription(cv.CameraInfo, "/camera/camera_info", self._on_info, qos)
        # depth 1: when detection falls behind the camera, work on the newest frame, never on a queue
        self.create_subscription(cv.Image, "/camera/image_raw", self._on_image, QoSProfile(
            depth=1, reliability=qos_profile_sensor_data.reliability, durability=qos_profile_sensor_data.durability))
        self.annotate = getattr(self.locate, "annotate", None)
        self.audit = getattr(self.locate, "audit", None)
        self.detections_every = int((self.settings.vision or {}).get("detections_every", VisionSettings.detections_every))
        drawn = QoSProfile(depth=1, reliability=qos_profile_sensor_data.reliability, durability=qos_profile_sensor_data.durability)
        self.detections_pub, self.raw_detections_pub = ((self.create_publisher(CompressedImage, DETECTIONS_TOPIC, drawn),
                                                         self.create_publisher(cv.Image, RAW_DETECTIONS_TOPIC, drawn))
                                                        if self.annotate is not None and self.detections_every > 0 else (None, None))
        self.images = 0
        self.published = 0
        self.detections_published = 0
        self.times: list[float] = []     # s per locate call, since the last stats line
        self.all_times: list[float] = []
        self.callback_times: list[float] = []  # s from the image callback's start to its poses published
        self.create_timer(STATS_PERIOD, self._stats)
        self.get_logger().info(f"localizer: robots {self.names}, locator {r.locator} (ready in {time.perf_counter() - t0:.2f} s)")

    def _on_info(self, msg) -> None:
        try:
            self.intrinsics = cv.intrinsics_from_msg(msg)
        except BadInput as exc:
            self.intrinsics = None
            self.warn(f"info:{exc.key}", f"rejected camera_info: {exc}")

    def _on_image(self, msg) -> None:
        t_in = time.perf_counter()
        if self.intrinsics is None:
            self.warn("no_info", "image dropped: no valid camera_info received yet")
            return
        try:
            img = cv.image_from_msg(msg, self.intrinsics)
        except BadInput as exc:
            self.warn(f"image:{exc.key}", f"rejected image: {exc}")
            return
        stamp = cv.stamp_to_sec(msg.header.stamp)
        t0 = time.perf_counter()
        try:
            found = self.locate(img, self.intrinsics, stamp)
        except ConfigError as exc:  # cannot work as configured: say why once, and stop
            self.get_logger().error(str(exc))
            self.finish(1)
            return
        except Exception as exc:  # noqa: BLE001 - a plug-in failure must not kill the node
            self.warn("locate_error", f"locate failed: {exc!r}")
            return
        finally:
            self.times.append(time.perf_counter() - t0)
        out = []
        for name, pose in (found or {}).items():
            if name not in self.pose_pub:
                self.warn(f"unknown:{name}", f"locate returned unknown robot {name!r}: ignored")
                continue
            p = np.asarray(pose, dtype=float)
            if p.shape != (3,) or not np.all(np.isfinite(p)):
                self.warn(f"nonfinite:{name}", f"locate returned a bad pose for {name}: {p.tolist()}: not published")
                continue
            out.append((name, cv.pose_to_msg(p, stamp)))
        for sink in self.pose_sinks:  # in process (the controller beside it): before the DDS publishes
            for name, pose_msg in out:
                sink(name, pose_msg)
        for name, pose_msg in out:
            self.pose_pub[name].publish(pose_msg)
            self.published += 1
        self.callback_times.append(time.perf_counter() - t_in)
        missing = [n for n in self.names if n not in (found or {})]
        if missing and getattr(self.locate, "calibrating", False):
            self.warn("calibrating", "calibrating camera-to-world from the floor reference tag: no poses yet")
        elif missing:
            why = ""
            res = getattr(self.locate, "last_result", None)
            if res is not None and hasattr(res, "status"):
                why = "; ".join(f"{n}: {st}" for n, st in zip(self.names, res.status) if n in missing)
            self.warn("missing", f"no pose for {', '.join(missing)}" + (f" ({why})" if why else ""))
        if self.audit is not None:  # the tracker's periodic full search, after the poses are out
            try:
                self.audit(img)
            except Exception as exc:  # noqa: BLE001 - as a locate failure
                self.warn("audit_error", f"full-frame audit failed: {exc!r}")
        self.images += 1
        if self.detections_pub is not None and (self.images - 1) % self.detections_every == 0:  # the 1st, N+1th, ...
            self._publish_detections(img, stamp, msg.header.frame_id)

    def _publish_detections(self, img: np.ndarray, stamp: float, frame_id: str) -> None:
        jpeg, raw = (p.get_subscription_count() > 0 for p in (self.detections_pub, self.raw_detections_pub))
        if not (jpeg or raw):  # nobody looks: no drawing, no encoding
            return
        frame_id = frame_id or "camera"
        try:
            out = np.ascontiguousarray(self.annotate(img), dtype=np.uint8)
            msg = compressed_msg(out, stamp, frame_id) if jpeg else None
        except Exception as exc:  # noqa: BLE001 - a drawing failure must not stop the poses
            self.warn("annotate_error", f"drawing {DETECTIONS_TOPIC} failed: {exc!r}")
            return
        if msg is not None:
            self.detections_pub.publish(msg)
            self.detections_published += 1
        if raw:
            self.raw_detections_pub.publish(cv.image_msg(out, stamp, frame_id))

    @staticmethod
    def _summary(times: list[float]) -> str:
        return f"{len(times)} frames, {spread_ms(times, peak=True)}"

    def _stats(self) -> None:
        if self.times:
            self.get_logger().info(f"locate time: {self._summary(self.times)}")
            self.all_times += self.times
            self.times = []

    def on_shutdown(self) -> None:
        self.all_times += self.times
        if self.all_times:
            cb = (f"; image callback to poses published: {spread_ms(self.callback_times, peak=True)}"
                  if self.callback_times else "")
            self.get_logger().info(f"locate time over the run: {self._summary(self.all_times)}{cb}; {self.published} poses published")
        if self.detections_pub is not None:
            self.get_logger().info(f"{self.detections_published} annotated images published on {DETECTIONS_TOPIC}")


def main(args: list[str] | None = None) -> int:
    return run_node(LocalizerNode, args)


if __name__ == "__main__":
    sys.exit(main())
