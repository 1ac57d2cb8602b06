"""Image -> cmd_vel latency on the live ROS 2 graph: the graph in separate processes beside one change at a time.

    PYTHONPATH=src python benchmarks/ros_latency.py [--frames 600] [--repeats 3] [--quick] [--out docs/benchmarks_ros.md]

Separate processes on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, a ``ROS_DOMAIN_ID``
claimed with the tests' lock, tests/ros/ros_helpers.py), as ``snpd ros bringup`` starts them: the
``localizer`` and the ``formation_controller`` (``snpd.ros.*``, the config's defaults,
``camera_kind: render``: the twin's camera, calibrated from its rendered floor). This process plays
the camera and the leader driver: it publishes the twin's pre-rendered 640x480 mono images of two
robots driving (tb3_0 leading on a circle, tb3_1 behind it, both in view) at 30 Hz, each stamped
with the wall time just before ``publish``, and the leader's ``cmd_vel``. The controller's
``/tb3_1/formation_state`` carries, for each control step, the image's stamp and the time the
controller published the ``cmd_vel`` (the TwistStamped's stamp): their difference is the measured
image publish -> cmd_vel publish latency, on one clock. The poses' arrival here (image stamp ->
``/<robot>/pose`` received by this process) splits it into the localizer's part and the
controller's.

Side by side in one run, alternating, on the same images (:data:`MODES`): tracking in separate
processes (``run_node``'s kept executor); the localizer in the controller's process
(``ros.localizer_in_controller``, bringup's default); the nodes spun as before (``rclpy.spin_once(node)``) and by
rclpy's ``EventsExecutor`` (the same node code started through :func:`node_main`); asynchronous
publication; full-frame detection; ``/camera/detections`` watched. Then the floor under them, in
the same graph set-up: an ``echo`` process (this script, ``--echo``) that takes each image (the
localizer's subscription QoS), converts it as the localizer does and publishes a pose at once,
under each of the three executors. In-process timings (no graph) of the image conversion and of
``locate`` complete the breakdown.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tests" / "ros"))  # the domain-id lock lives with the ROS tests

from machine import basic_info, write_page  # noqa: E402

ROBOTS = ("tb3_0", "tb3_1")
RATE = 30.0
TARGET_MEDIAN, TARGET_P99 = 5.0, 10.0  # ms, issue 13
DETECTIONS = "tracking, /camera/detections every 10th image, watched"
COMPOSED = "tracking, localizer in the controller's process"
BEFORE = "tracking, nodes spun by `rclpy.spin_once(node)` (before)"
EVENTS = "tracking, nodes spun by a kept `EventsExecutor`"
ASYNC = "tracking, asynchronous publication (`RMW_FASTRTPS_PUBLICATION_MODE=ASYNCHRONOUS`)"
# label -> how measure_graph runs it; "tracking" is the graph in separate processes (run_node's kept
# SingleThreadedExecutor), COMPOSED what bringup starts by default; the others change one thing each
MODES = {
    "tracking": {},
    COMPOSED: {"composed": True},
    BEFORE: {"executor": "global"},
    EVENTS: {"executor": "events"},
    ASYNC: {"node_env": {"RMW_FASTRTPS_PUBLICATION_MODE": "ASYNCHRONOUS"}},
    "full frame": {"vision": {"tracking": False}},
    DETECTIONS: {"vision": {"detections_every": 10}, "detections": True},
}


def _sensor_qos():
    from rclpy.qos import QoSProfile, qos_profile_sensor_data

    # the localizer's image subscription (src/snpd/ros/localizer.py): newest frame, best effort
    return QoSProfile(depth=1, reliability=qos_profile_sensor_data.reliability, durability=qos_profile_sensor_data.durability)


def _reliable():
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


# --- the images ---------------------------------------------------------------------------------


def render_frames(n: int):
    """``n`` rendered frames of the default twin camera, the leader on a 0.5 m circle at 0.2 m/s and
    the follower 0.4 m behind it; played forwards then backwards so the loop has no jump."""
    from snpd.experiments.scenario import Scenario
    from snpd.ros.vision_plugins import make_render

    s = Scenario(camera_kind="render", render={"frame_loss": 0.0})
    render, k = make_render(s, ROBOTS)
    t = np.arange(n) / RATE
    a = 0.4 * t  # rad: 0.2 m/s on 0.5 m
    lead = np.stack([0.5 * np.cos(a), 0.75 + 0.5 * np.sin(a), a + np.pi / 2], axis=1)
    b = a - 0.8
    fol = np.stack([0.5 * np.cos(b), 0.75 + 0.5 * np.sin(b), b + np.pi / 2], axis=1)
    poses = np.stack([lead, fol], axis=1)
    vel = np.gradient(poses, 1 / RATE, axis=0)
    imgs = [render(p, v) for p, v in zip(poses, vel)]
    return imgs + imgs[::-1], k


# --- the echo node (a subprocess) -----------------------------------------------------------------


def echo_main(executor_kind: str) -> int:
    """Image in -> pose out at once, with the localizer's conversion: the graph's floor."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from snpd.ros import conversions as cv

    stop: list[int] = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    rclpy.init(signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
    node = Node("echo")
    pub = node.create_publisher(cv.PoseStamped, "/echo/pose", _reliable())

    def on_image(msg) -> None:
        img = cv.image_from_msg(msg)
        pub.publish(cv.pose_to_msg((float(img[0, 0]), 0.0, 0.0), cv.stamp_to_sec(msg.header.stamp)))

    node.create_subscription(cv.Image, "/camera/image_raw", on_image, _sensor_qos())
    if executor_kind == "events":
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor()
    else:
        ex = SingleThreadedExecutor()
    if executor_kind != "global":
        ex.add_node(node)
    while not stop and rclpy.ok():
        if executor_kind != "global":
            ex.spin_once(timeout_sec=0.05)
        else:  # as snpd.ros.runtime.run_node spun before: the global executor, its wait set built anew per call
            rclpy.spin_once(node, timeout_sec=0.05)
    ex.shutdown()
    node.destroy_node()
    rclpy.shutdown()
    return 0


# --- the probe: camera, leader driver and measurements -------------------------------------------------


class Probe:
    def __init__(self, images, intrinsics) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from snpd.ros import conversions as cv

        self.cv = cv
        rclpy.init()
        self.node = Node("latency_probe")
        self.msgs = [cv.image_msg(img, 0.0) for img in images]  # built once: the camera driver's work is not timed
        self.info = cv.camera_info_msg(intrinsics, 0.0)
        self.image_pub = self.node.create_publisher(cv.Image, "/camera/image_raw", _sensor_qos())
        self.info_pub = self.node.create_publisher(cv.CameraInfo, "/camera/camera_info", _reliable())
        self.lead_pub = self.node.create_publisher(cv.TwistStamped, f"/{ROBOTS[0]}/cmd_vel", _reliable())
        self.lock = threading.Lock()
        self.reset()
        for n in ROBOTS:
            self.node.create_subscription(cv.PoseStamped, f"/{n}/pose", lambda m, n=n: self._on_pose(n, m), _reliable())
        self.node.create_subscription(cv.PoseStamped, "/echo/pose", lambda m: self._on_pose("echo", m), _reliable())
        self.node.create_subscription(cv.Float64MultiArray, f"/{ROBOTS[1]}/formation_state", self._on_state, _reliable())
        self.ex = SingleThreadedExecutor()
        self.ex.add_node(self.node)
        self.spinning = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        while self.spinning:
            self.ex.spin_once(timeout_sec=0.05)

    def reset(self) -> None:
        with self.lock:
            self.sent: set[float] = set()
            self.pose = {n: {} for n in (*ROBOTS, "echo")}  # stamp -> receive - stamp (s)
            self.cmd: dict[float, float] = {}               # stamp -> cmd_vel publish - stamp (s)

    def _on_pose(self, name: str, msg) -> None:
        t = time.time()
        st = self.cv.stamp_to_sec(msg.header.stamp)
        with self.lock:
            self.pose[name][st] = t - st

    def _on_state(self, msg) -> None:
        d = self.cv.state_from_msg(msg.data)
        if d["valid"] == 1.0:
            with self.lock:
                self.cmd[d["stamp"]] = d["t"] - d["stamp"]

    def publish(self, k: int) -> float:
        msg = self.msgs[k % len(self.msgs)]
        t = time.time()
        self.cv.sec_to_stamp(t, msg.header.stamp)
        self.image_pub.publish(msg)
        st = self.cv.stamp_to_sec(msg.header.stamp)  # as the receivers read it back
        self.sent.add(st)
        if k % 10 == 0:
            self.cv.sec_to_stamp(t, self.info.header.stamp)
            self.info_pub.publish(self.info)
        self.lead_pub.publish(self.cv.make_twist("TwistStamped", 0.2, 0.4, t, f"{ROBOTS[0]}/base_footprint"))
        return st

    def play(self, n: int, until=None, timeout: float = 90.0) -> int:
        """Publish at RATE: ``n`` frames, or (``until``) until it returns True (at most ``timeout`` s)."""
        period, t0, k = 1.0 / RATE, time.monotonic(), 0
        while (until is None and k < n) or (until is not None and not until()):
            if until is not None and time.monotonic() - t0 > timeout:
                raise RuntimeError("the graph did not answer: see the node logs")
            self.publish(k)
            k += 1
            time.sleep(max(0.0, t0 + k * period - time.monotonic()))
        return k

    def close(self) -> None:
        import rclpy

        self.spinning = False
        self.thread.join(2.0)
        self.node.destroy_node()
        rclpy.shutdown()


# --- the graph -----------------------------------------------------------------------------------------


def _start(cmds: dict[str, list[str]], env: dict[str, str], logs: Path) -> dict[str, subprocess.Popen]:
    procs = {}
    for name, cmd in cmds.items():
        out = open(logs / f"{name}.log", "w")  # noqa: SIM115 - closed with the process
        procs[name] = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT)
    return procs


def _stop(procs: dict[str, subprocess.Popen]) -> None:
    for p in procs.values():
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs.values():
        try:
            p.wait(10)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _node(name: str, config: Path, executor: str | None = None) -> list[str]:
    """As bringup starts a node; with ``executor`` through :func:`node_main`, spun another way."""
    run = [str(Path(__file__).resolve()), "--node", executor, name] if executor else ["-m", f"snpd.ros.{name}"]
    return [sys.executable, *run, "--ros-args", "-p", f"config:={config}"]


class _GlobalSpin:
    """What ``snpd.ros.runtime.run_node`` did before it kept an executor: ``rclpy.spin_once(node)``."""

    def __init__(self) -> None:
        self.nodes = []

    def add_node(self, node) -> None:
        self.nodes.append(node)

    def spin_once(self, timeout_sec: float) -> None:
        import rclpy

        rclpy.spin_once(self.nodes[0], timeout_sec=timeout_sec)

    def shutdown(self) -> None:
        pass


def node_main(executor: str, name: str) -> int:
    """Run ``snpd.ros.<name>`` with ``run_node``'s executor replaced (``global``: :class:`_GlobalSpin`,
    ``events``: ``rclpy.experimental.EventsExecutor``): the same node code, spun another way."""
    import importlib

    from snpd.ros import runtime

    if executor == "global":
        runtime._executor = _GlobalSpin
    else:
        from rclpy.experimental import EventsExecutor

        runtime._executor = EventsExecutor
    return importlib.import_module(f"snpd.ros.{name}").main()


def measure_graph(probe: Probe, env, work: Path, label: str, frames: int, vision: dict | None = None,
                  detections: bool = False, composed: bool = False, executor: str | None = None,
                  node_env: dict | None = None) -> dict:
    """One run of localizer + controller; ``detections``: this process subscribes ``/camera/detections``
    (the localizer then draws and publishes every ``vision.detections_every``-th image); ``composed``:
    the localizer in the controller's process (``ros.localizer_in_controller``); ``executor``: see
    :func:`node_main`; ``node_env``: added to the nodes' environment."""
    cfg = work / f"{label}.yaml"
    cfg.write_text(yaml.safe_dump({"camera_kind": "render", **({"vision": vision} if vision else {}),
                                   **({"ros": {"localizer_in_controller": True}} if composed else {})}))
    logs = work / label
    logs.mkdir()
    # as snpd.ros.bringup.graph_nodes starts them
    cmds = ({"formation_controller": _node("formation_controller", cfg, executor) + ["-p", "with_localizer:=true"]} if composed else
            {"localizer": _node("localizer", cfg, executor), "formation_controller": _node("formation_controller", cfg, executor)})
    procs = _start(cmds, {**env, **(node_env or {})}, logs)
    got: list[tuple[int, int, str]] = []
    sub = (probe.node.create_subscription(probe.cv.Image, "/camera/detections",
                                          lambda m: got.append((m.width, m.height, m.encoding)), _sensor_qos())
           if detections else None)
    try:
        probe.reset()
        # the localizer draws an annotated image only once it sees a subscriber (discovery can take
        # longer than a short run): watched means an image has arrived before the timed frames
        probe.play(0, until=lambda: (len(probe.cmd) > 0 and (sub is None or len(got) > 0))
                   or any(p.poll() is not None for p in procs.values()))
        if any(p.poll() is not None for p in procs.values()):
            raise RuntimeError(f"{label}: a node exited; logs in {logs}")
        probe.play(int(RATE))  # 1 s more: tracks settled, every connection up
        probe.reset()
        got.clear()  # the annotated images of the timed frames alone
        probe.play(frames)
        time.sleep(0.5)  # the last answers
    finally:
        _stop(procs)
        if sub is not None:
            probe.node.destroy_subscription(sub)
    loc_log = (logs / ("formation_controller.log" if composed else "localizer.log")).read_text()
    m = re.search(r"locate time over the run: \d+ frames, median ([\d.]+) ms, p99 ([\d.]+) ms", loc_log)
    cb = re.search(r"image callback to poses published: median ([\d.]+) ms, p99 ([\d.]+) ms", loc_log)
    with probe.lock:
        return {"cmd": np.array([probe.cmd[s] for s in probe.sent if s in probe.cmd]) * 1e3,
                "pose": np.array([max(probe.pose[n][s] for n in ROBOTS) for s in probe.sent
                                  if all(s in probe.pose[n] for n in ROBOTS)]) * 1e3,
                "sent": len(probe.sent), "locate": (float(m[1]), float(m[2])) if m else None,
                "callback": (float(cb[1]), float(cb[2])) if cb else None,
                "detections": len(got), "detections_ok": all(g == (640, 480, "rgb8") for g in got)}


def measure_echo(probe: Probe, kind: str, env, work: Path, frames: int) -> dict:
    logs = work / f"echo_{kind}"
    logs.mkdir(parents=True)
    procs = _start({"echo": [sys.executable, str(Path(__file__).resolve()), "--echo", kind]}, env, logs)
    try:
        probe.reset()
        probe.play(0, until=lambda: len(probe.pose["echo"]) > 0 or procs["echo"].poll() is not None)
        probe.play(int(RATE))
        probe.reset()
        probe.play(frames)
        time.sleep(0.5)
    finally:
        _stop(procs)
    with probe.lock:
        return {"pose": np.array([probe.pose["echo"][s] for s in probe.sent if s in probe.pose["echo"]]) * 1e3,
                "sent": len(probe.sent)}


# --- in-process parts ----------------------------------------------------------------------------------


def in_process(images, intrinsics, n: int) -> dict[str, float]:
    """Median ms per frame of the localizer's steps without the graph: deserialize + convert the image,
    locate (tracking, full frame), make the pose message."""
    from rclpy.serialization import deserialize_message, serialize_message

    from snpd.experiments.scenario import Scenario
    from snpd.ros import conversions as cv
    from snpd.ros.vision_plugins import make_locate

    s = Scenario(camera_kind="render")
    out: dict[str, float] = {}
    raw = serialize_message(cv.image_msg(images[0], 0.0))
    ts = []
    for _ in range(50):
        t0 = time.perf_counter()
        msg = deserialize_message(raw, cv.Image)
        ts.append(time.perf_counter() - t0)
    out["deserialize"] = float(np.median(ts)) * 1e3
    ts = []
    for _ in range(50):
        t0 = time.perf_counter()
        cv.image_from_msg(msg, intrinsics)
        ts.append(time.perf_counter() - t0)
    out["convert"] = float(np.median(ts)) * 1e3
    for label, vision in (("tracking", None), ("full frame", {"tracking": False})):
        loc = make_locate(s, ROBOTS, vision)
        loc.log = lambda _m: None
        ts = []
        for k in range(n + 2):
            t0 = time.perf_counter()
            loc(images[k % len(images)], intrinsics, k / RATE)
            ts.append(time.perf_counter() - t0)
        ts = ts[2:]  # the start's two full-frame searches (first image, the tracker's first)
        out[f"locate {label}"] = float(np.median(ts)) * 1e3
        out[f"locate {label} p99"] = float(np.percentile(ts, 99)) * 1e3
    ts = []
    for k in range(200):
        t0 = time.perf_counter()
        cv.pose_to_msg((0.1, 0.2, 0.3), k / RATE)
        ts.append(time.perf_counter() - t0)
    out["pose msg"] = float(np.median(ts)) * 1e3
    ts = []
    for k in range(50):
        t0 = time.perf_counter()
        cv.image_msg(loc.annotate(images[k % len(images)]), k / RATE)
        ts.append(time.perf_counter() - t0)
    out["/camera/detections: draw + message, per annotated image (after the poses)"] = float(np.median(ts)) * 1e3
    return out


# --- the page ------------------------------------------------------------------------------------------


ECHO_KINDS = {"global": "`rclpy.spin_once(node)` (the global executor; `snpd.ros.runtime.run_node` before)",
              "single": "one `SingleThreadedExecutor` kept, `spin_once` in a loop (`run_node` now)",
              "events": "one `rclpy.experimental.EventsExecutor` kept, `spin_once` in a loop"}


def _cat(runs: list[dict], key: str) -> np.ndarray:
    return np.concatenate([r[key] for r in runs])


def _q(a: np.ndarray) -> tuple[float, float, float]:
    return float(np.median(a)), float(np.percentile(a, 99)), float(a.max())


def page(res: dict, echo: dict, parts: dict, frames: int, args_line: str, load: tuple[float, float], image_kb: float) -> str:
    info = {**basic_info(), "load average (1 min) at start / end": f"{load[0]:.1f} / {load[1]:.1f}"}
    lines = ["## ROS 2 graph: image publish -> cmd_vel publish", "",
             f"`PYTHONPATH=src python benchmarks/ros_latency.py {args_line}` — {frames} images per run at 30 Hz, "
             "640x480 mono from the twin's camera (3 m over (0, 0.75)), two robots in view and driving; the localizer and "
             "the formation controller as `snpd ros bringup` starts them (`python -m snpd.ros.*`, config defaults, "
             "`camera_kind: render`; separate processes unless the mode says otherwise), "
             "Fast DDS on loopback (`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`, a claimed `ROS_DOMAIN_ID`). Image stamped with "
             "the wall time just before `publish`; cmd_vel publish time from the controller's `formation_state` "
             "(`t - stamp`, one clock). Runs alternate between the modes, in an order rotated from one repeat to the next. "
             f"Target (issue 13): median ≤ {TARGET_MEDIAN:g} ms, p99 ≤ {TARGET_P99:g} ms.", "",
             "| machine | |", "|---|---|", *(f"| {k} | {v} |" for k, v in info.items()), "",
             "| mode | answered / sent | image → cmd_vel publish: median / p99 / max (ms) | image → both poses received: median / p99 (ms) "
             "| locate in the localizer (its log): median / p99 (ms) | its image callback to poses published: median / p99 (ms) "
             "| target met |",
             "|---|---|---|---|---|---|---|"]
    for label, runs in res.items():
        cmd = np.concatenate([r["cmd"] for r in runs])
        pose = np.concatenate([r["pose"] for r in runs])
        sent = sum(r["sent"] for r in runs)
        loc = [r["locate"] for r in runs if r["locate"]]
        lm = f"{np.mean([x[0] for x in loc]):.1f} / {np.mean([x[1] for x in loc]):.1f}" if loc else "—"
        cbs = [r["callback"] for r in runs if r["callback"]]
        lm += f" | {np.mean([x[0] for x in cbs]):.1f} / {np.mean([x[1] for x in cbs]):.1f}" if cbs else " | —"
        c = _q(cmd)
        p = _q(pose)
        met = "yes" if c[0] <= TARGET_MEDIAN and c[1] <= TARGET_P99 else "no"
        if label == DETECTIONS:
            label += f" ({sum(r['detections'] for r in runs)} annotated images received)"
        lines.append(f"| {label} | {cmd.size} / {sent} | {c[0]:.2f} / {c[1]:.2f} / {c[2]:.2f} | {p[0]:.2f} / {p[1]:.2f} | {lm} | {met} |")
    lines += ["", "The floor: the same images to an `echo` process that converts each one as the localizer does and "
              "publishes a pose at once (no detection, no controller).", "",
              "| echo spun with | answered / sent | image → pose received: median / p99 / max (ms) |", "|---|---|---|"]
    for kind, runs in echo.items():
        pose = _cat(runs, "pose")
        e = _q(pose)
        lines.append(f"| {ECHO_KINDS[kind]} | {pose.size} / {sum(r['sent'] for r in runs)} | {e[0]:.2f} / {e[1]:.2f} / {e[2]:.2f} |")
    lines += ["", "In-process parts (no graph, back to back on the same images), median ms per image:", "",
              "| step | ms |", "|---|---|",
              *(f"| {k} | {v:.3f} |" for k, v in parts.items()), ""]
    lines += breakdown(res, echo, parts, image_kb)
    return "\n".join(lines) + "\n"


def breakdown(res: dict, echo: dict, parts: dict, image_kb: float) -> list[str]:
    """Where the median goes, each change beside the default, and what is left to the floor: every
    number from the tables above."""
    def cat(label, key="cmd"):
        return np.concatenate([r[key] for r in res[label]])

    def med(label, key="cmd"):
        return float(np.median(cat(label, key)))

    def p99(label):
        return float(np.percentile(cat(label), 99))

    def logged(label, key):
        vals = [r[key][0] for r in res[label] if r[key]]
        return float(np.mean(vals)) if vals else float("nan")

    def runs(data: list[dict], key: str) -> list[float]:
        return [float(np.median(r[key])) for r in data]

    def vs(a: list[dict], b: list[dict], key: str = "cmd") -> str:
        """Medians of two modes, their runs' medians, and whether the difference is more than the
        runs of one mode differ by (all that a shared machine lets one conclude)."""
        ma, mb = float(np.median(_cat(a, key))), float(np.median(_cat(b, key)))
        ra, rb = runs(a, key), runs(b, key)
        spread = max(np.ptp(ra), np.ptp(rb)) if len(ra) > 1 else float("nan")
        clear = (f"more than the runs of one mode differ by ({spread:.2f} ms)" if abs(ma - mb) > spread else
                 f"within what the runs of one mode differ by ({spread:.2f} ms): no difference this run can show")
        return (f"{ma:.2f} against {mb:.2f} ms ({ma - mb:+.2f} ms; runs {', '.join(f'{x:.2f}' for x in ra)} against "
                f"{', '.join(f'{x:.2f}' for x in rb)}), " + (clear if len(ra) > 1 else "one run each"))

    now = med("tracking")
    comp = med(COMPOSED)
    cb, cb_comp = logged("tracking", "callback"), logged(COMPOSED, "callback")
    loc_node = logged("tracking", "locate")
    pose, pose_comp = med("tracking", "pose"), med(COMPOSED, "pose")
    best = min((m for m in MODES if m not in ("full frame", DETECTIONS)), key=med)
    met = {m: med(m) <= TARGET_MEDIAN and p99(m) <= TARGET_P99 for m in MODES}
    say = {True: "met", False: "not met"}
    ech = float(np.median(_cat(echo["single"], "pose")))
    tail_echo = float(np.percentile(_cat(echo["single"], "pose"), 99))
    left = comp - parts["locate tracking"]
    return [
        "Each change against `tracking` (separate processes, `ros.localizer_in_controller: false`, each node spun by "
        "`snpd.ros.runtime.run_node`'s kept `SingleThreadedExecutor`), medians of image → cmd_vel publish:", "",
        f"* **localizer in the controller's process** (`ros.localizer_in_controller: true`): {vs(res[COMPOSED], res['tracking'])}; "
        f"p99 {p99(COMPOSED):.2f} against {p99('tracking'):.2f} ms. The controller gets the poses from the localizer's "
        "callback before they are published (`/<robot>/pose` still goes out, to the recorder and this probe): no second "
        f"DDS hop and one process fewer to wait for a core. Its callback, now with the controller's step inside, "
        f"{cb_comp:.1f} ms against {cb:.1f} ms; the poses reach this probe in {pose_comp:.2f} against {pose:.2f} ms. "
        "It is bringup's default: in one process a crash of the image code (native AprilTag or OpenCV) takes the "
        "controller with it, and bringup's guard then commands every robot zero (the TurtleBot3 keeps its last command; "
        "tests/ros/test_crash_stops_robots.py); in separate processes the controller outlives the localizer and "
        "commands zero when the poses go stale.",
        f"* **executor**: the kept `SingleThreadedExecutor` (now) against `rclpy.spin_once(node)` (before, which builds "
        f"the global executor's wait set anew on every call): {vs(res['tracking'], res[BEFORE])}; on the echo "
        f"{vs(echo['single'], echo['global'], 'pose')}. `rclpy.experimental.EventsExecutor` against the kept "
        f"`SingleThreadedExecutor`: {vs(res[EVENTS], res['tracking'])}; on the echo {vs(echo['events'], echo['single'], 'pose')}. "
        "`run_node` keeps one `SingleThreadedExecutor`, rclpy's own (it also spins the composed mode's two nodes). Not "
        "the `EventsExecutor`: the timers, watchdogs, signals and zeros on shutdown pass the ROS tests with it too, but "
        "it is experimental in this rclpy, with open crash reports (ros2/rclpy#1644: a segfault as publishers and "
        "subscriptions come and go), and a crashed controller leaves the robot driving on its last command.",
        f"* **asynchronous publication** (every node's publishers, rmw_fastrtps' `RMW_FASTRTPS_PUBLICATION_MODE`): "
        f"{vs(res[ASYNC], res['tracking'])}. A publish then hands the message to Fast DDS's sending thread instead of "
        "writing it itself; kept synchronous (rmw_fastrtps' default). QoS as it was: images best effort, newest only (a lost "
        f"frame is harmless: the next comes {1e3 / RATE:.0f} ms later), poses and commands reliable (and every "
        "subscriber of them reliable: each pair matches).",
        f"* **the floor**: an image hop and a pose hop with nothing in between (the echo, kept executor) {ech:.2f} ms; "
        f"converting the image costs almost nothing (deserializing the {image_kb:.0f} kB `sensor_msgs/Image` "
        f"{parts['deserialize']:.3f} ms, a view on its buffer {parts['convert']:.3f} ms). Separate processes: image → "
        f"both poses here {pose:.2f} ms, of it the localizer's callback {cb:.1f} ms (`locate` {loc_node:.1f} ms there, "
        f"{parts['locate tracking']:.2f} ms in process back to back).",
        f"* full-frame detection instead of tracking adds {med('full frame') - now:.2f} ms to the median.", "",
        f"Target (median ≤ {TARGET_MEDIAN:g} ms, p99 ≤ {TARGET_P99:g} ms): " +
        "; ".join(f"{m}: {med(m):.2f} / {p99(m):.2f} ms, **{say[met[m]]}**" for m in ("tracking", COMPOSED)) +
        f". The fastest mode in this run: {best}. On this shared {os.cpu_count()}-core machine (its load average "
        f"above) the tails come from scheduling: the echo alone has a p99 of {tail_echo:.1f} ms. What is left to the "
        f"physical limit (about {parts['locate tracking']:.2f} ms for two tracked tags, in process) in the composed mode "
        f"is {left:.2f} ms: the image's hop through Fast DDS ({image_kb:.0f} kB, serialized and copied between "
        "processes), the Python callbacks around `locate` and the controller's step (the neuron's EKF in numpy), and "
        "the waits for a core. Next: the image without serializing and copying it (loaned messages and Fast DDS data "
        "sharing need a bounded message type, which `sensor_msgs/Image` is not; a camera driver in the localizer's "
        "process would avoid the hop), and the controller's step in compiled code.", ""]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600, help="images measured per run (default 600: 20 s)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each mode, alternating (default 3)")
    ap.add_argument("--quick", action="store_true", help="60 images, one run each (a smoke test)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks_ros.md"))
    ap.add_argument("--echo", choices=["global", "single", "events"], help=argparse.SUPPRESS)
    if sys.argv[1:2] == ["--node"]:  # a node process of measure_graph (its --ros-args follow)
        executor, name = sys.argv[2:4]
        del sys.argv[1:4]
        return node_main(executor, name)
    args = ap.parse_args()
    if args.echo:
        return echo_main(args.echo)
    frames, repeats = (60, 1) if args.quick else (args.frames, args.repeats)
    from ros_helpers import claimed_domain

    images, k = render_frames(150)
    load0 = os.getloadavg()[0]
    parts = in_process(images, k, 60 if args.quick else 300)
    with claimed_domain() as domain, tempfile.TemporaryDirectory(prefix="snpd_ros_latency_") as work:
        os.environ.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
        os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
        env = {**os.environ, "PYTHONUNBUFFERED": "1",
               "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
        probe = Probe(images, k)
        try:
            res: dict[str, list[dict]] = {label: [] for label in MODES}
            for i in range(repeats):
                order = list(MODES.items())
                for j, (label, how) in enumerate(order[i:] + order[:i]):  # rotated: no mode always runs first
                    res[label].append(measure_graph(probe, env, Path(work), f"mode{j}_{i}", frames, **how))
                print(f"run {i + 1}/{repeats}: " + ", ".join(f"{k} median {np.median(v[-1]['cmd']):.2f} ms" for k, v in res.items()),
                      flush=True)
            echo: dict[str, list[dict]] = {"global": [], "single": [], "events": []}
            for i in range(repeats):  # alternating and rotated, as the graph's modes
                kinds = list(echo)
                for kind in kinds[i % 3:] + kinds[:i % 3]:
                    echo[kind].append(measure_echo(probe, kind, env, Path(work) / f"{i}", frames))
        finally:
            probe.close()
    for label, runs in res.items():  # a graph that did not work measured nothing: say so, write nothing
        if any(r["cmd"].size == 0 for r in runs):
            print(f"{label}: no cmd_vel answered an image", file=sys.stderr)
            return 1
    if not all(r["detections"] > 0 and r["detections_ok"] for r in res[DETECTIONS]):
        print("/camera/detections: no 640x480 rgb8 annotated image received while subscribed", file=sys.stderr)
        return 1
    argline = "--quick" if args.quick else f"--frames {frames} --repeats {repeats}"
    write_page(args.out, page(res, echo, parts, frames, argline, (load0, os.getloadavg()[0]), images[0].nbytes / 1e3))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
