"""``twin``: the digital twin as a node — simulated TurtleBot3s obeying ``/<robot>/cmd_vel``.

Physics at ``ros.physics_rate`` in fixed steps, locked to the ROS clock; each robot is a
:class:`snpd.sim.turtlebot3.TurtleBot3` (firmware quantization and limits, wheel lag, encoder
odometry). Like the real robot it has no command timeout. Publishes per robot:

* ``/<robot>/odom`` (nav_msgs/Odometry from the wheel encoders) at ``ros.odom_rate`` (20 Hz, as
  turtlebot3_node: ROBOTIS-GIT/turtlebot3, jazzy, ``turtlebot3_node/src/turtlebot3.cpp``'s 50 ms
  timer), in the robot's frame ``<robot>/odom`` (child ``<robot>/base_footprint``, as
  ``turtlebot3_node/src/odometry.cpp`` names them under a namespace), starting at (0, 0, 0) where
  the robot starts. The scenario's ``odometry`` section says how it is computed
  (:class:`snpd.sim.odometry.OdometryParams`): ``model: turtlebot3_node`` as the robot does it,
  with the IMU's heading under ``heading: imu``; ``continuous`` the exact encoder odometry;
* ``/<robot>/ground_truth`` (PoseStamped, frame ``world``) every camera frame, stamped at exposure;
* camera, by ``camera_kind``: ``model`` — ``/<robot>/pose`` straight from
  :class:`snpd.sim.measurement.NoisyPoses` (noise, ``latency_frames`` delay and its
  ``latency_jitter_frames``, dropped frames), stamped with the exposure time of the frame delivered,
  standing in for camera + localizer; ``render`` —
  ``/camera/image_raw`` (mono8, or rgb8 for colour frames; sensor-data QoS) + ``/camera/camera_info``
  from the ``ros.renderer`` plug-in (default :func:`snpd.ros.vision_plugins.make_render`)
  ``make_render(scenario, robots[, vision=]) -> (render, Intrinsics)`` (``vision``: the config's
  ``vision:`` section, passed when there is one: the floor reference tag lies where it says), ``render(poses (n, 3), velocities (n, 3))
  -> image array`` (``None``: frame lost in transport); velocities are the world-frame rates of the
  poses over the last frame period (motion blur). Each frame is rendered at its exposure time and
  published ``camera.latency_frames - 1`` periods later (66.7 ms by default), stamped with the
  exposure time, for the ``localizer`` node to turn into poses. ``latency_frames`` (3) is the budget
  of the whole loop from exposure to the wheels (:mod:`snpd.sim.measurement`): about two frames of
  camera glass-to-host latency plus one for detection, transport and the firmware. In model mode the
  twin applies all three; here the last one is spent for real by the localizer (detection, 13 ms)
  and the middleware, so the loop delay matches the model's.
"""

from __future__ import annotations

import sys
import time
from collections import deque

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data

from snpd.checks import wrap_angle
from snpd.ros import conversions as cv
from snpd.ros.runtime import SnpdNode, run_node, spread_ms
from snpd.ros.settings import load_factory
from snpd.experiments.build import wire
from snpd.sim.measurement import NoisyPoses
from snpd.sim.odometry import TurtleBot3NodeOdometry, odom_from_world
from snpd.sim.turtlebot3 import TurtleBot3, body_velocity

__all__ = ["TwinNode", "initial_poses", "main"]


def initial_poses(settings) -> np.ndarray:
    """World start poses ``(1 + n_followers, 3)``, the leader first: where the simulator starts the
    scenario's robots (:func:`snpd.experiments.build.wire`)."""
    return wire(settings.scenario, settings.base_dir).initial_poses[0]


class TwinNode(SnpdNode):
    def __init__(self) -> None:
        super().__init__("twin")
        s, r = self.settings.scenario, self.settings.ros
        self.names = list(r.robots)
        poses = initial_poses(self.settings)
        # robot i of the per-robot geometry errors is the i-th of (leader, *followers), as in the simulator
        self.robots = {n: TurtleBot3(p, s.robot, robots=i) for i, (n, p) in enumerate(zip(self.names, poses))}
        self.starts = {n: np.array(p, dtype=float) for n, p in zip(self.names, poses)}  # frame odom's origin
        self.node_odometry: dict[str, TurtleBot3NodeOdometry] = {}
        if s.odometry.model == "turtlebot3_node":
            for n, robot in self.robots.items():
                self.node_odometry[n] = TurtleBot3NodeOdometry(s.odometry, s.robot)
                self.node_odometry[n].start(robot)
        self.dt = 1.0 / r.physics_rate
        self.sim_time = self.now_s()
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        tw = cv.twist_type(r.cmd_vel_type)
        for n in self.names:
            self.create_subscription(tw, f"/{n}/cmd_vel", lambda m, n=n: self._on_cmd(n, m), qos)
        self.odom_pub = {n: self.create_publisher(cv.Odometry, f"/{n}/odom", qos) for n in self.names}
        self.truth_pub = {n: self.create_publisher(cv.PoseStamped, f"/{n}/ground_truth", qos) for n in self.names}
        self.camera_kind = s.camera_kind
        if self.camera_kind == "model":
            self.camera = NoisyPoses(s.camera, np.random.default_rng(s.seed))
            cam = s.camera  # a delivered frame is at most latency + jitter frames old
            self.exposures: deque[float] = deque(maxlen=cam.latency_frames + cam.latency_jitter_frames + 1)
            self._frame = -1
            self.pose_pub = {n: self.create_publisher(cv.PoseStamped, f"/{n}/pose", qos) for n in self.names}
        else:
            make = load_factory(r.renderer, "renderer")
            # the config's vision section (its floor reference tag) only when there is one: a renderer
            # plug-in without the parameter keeps working for configs without it
            vision = {} if self.settings.vision is None else {"vision": self.settings.vision}
            self.render, self.intrinsics = make(s, tuple(self.names), **vision)
            self.frames: deque[tuple[float, object]] = deque()
            self.prev: tuple[float, np.ndarray] | None = None
            self.render_times: list[float] = []
            self.image_pub = self.create_publisher(cv.Image, "/camera/image_raw", qos_profile_sensor_data)
            self.info_pub = self.create_publisher(cv.CameraInfo, "/camera/camera_info", qos)
        self.create_timer(self.dt, self._physics)
        self.create_timer(1.0 / s.camera.rate, self._camera)
        self.create_timer(1.0 / r.odom_rate, self._odom)
        self.get_logger().info(f"twin: robots {self.names}, physics {r.physics_rate:g} Hz, camera '{self.camera_kind}' {s.camera.rate:g} Hz")

    def _on_cmd(self, robot: str, msg) -> None:
        v, w = cv.twist_from_msg(msg)
        if not (np.isfinite(v) and np.isfinite(w)):
            self.warn(f"cmd:{robot}", f"{robot}: non-finite cmd_vel ({v}, {w}) ignored (the firmware would reject it)")
            return
        self.robots[robot].command(v, w)

    def _physics(self) -> None:
        now = self.now_s()
        n = 0
        while self.sim_time + self.dt <= now and n < 1000:
            for name, robot in self.robots.items():
                robot.advance(self.dt)
                if self.node_odometry:
                    self.node_odometry[name].advance(robot, self.dt)
            self.sim_time += self.dt
            n += 1
        if self.sim_time + self.dt <= now:  # more than 5 s behind: the host is overloaded; jump
            self.warn("physics_lag", f"physics fell {now - self.sim_time:.2f} s behind the clock; skipping ahead")
            self.sim_time = now

    def true_poses(self) -> np.ndarray:
        return np.stack([self.robots[n].state.pose for n in self.names])

    def _camera(self) -> None:
        self._physics()
        now = self.now_s()
        true = self.true_poses()
        for n, p in zip(self.names, true):
            self.truth_pub[n].publish(cv.pose_to_msg(p, now))
        if self.camera_kind == "model":
            meas, valid = self.camera.frame(true)
            self._frame += 1
            self.exposures.append(now)  # the exposures of frames _frame - maxlen + 1 .. _frame
            if bool(valid):  # stamped with the exposure of the frame delivered (latency and its jitter)
                age = self._frame - int(self.camera.batch.delivered[0])
                stamp = self.exposures[-1 - age]
                for n, p in zip(self.names, meas):
                    self.pose_pub[n].publish(cv.pose_to_msg(p, stamp))
        else:
            vel = None
            if self.prev is not None and now > self.prev[0]:
                d = true - self.prev[1]
                d[:, 2] = wrap_angle(d[:, 2])
                vel = d / (now - self.prev[0])
            self.prev = (now, true.copy())
            delay = max(0, self.settings.scenario.camera.latency_frames - 1)
            if delay and len(self.frames) >= delay:  # publish the due frame first, then render this one
                self._publish_frame(*self.frames.popleft())
            t0 = time.perf_counter()
            img = self.render(true, vel)
            self.render_times.append(time.perf_counter() - t0)
            self.frames.append((now, img))
            if not delay:
                self._publish_frame(*self.frames.popleft())

    def _publish_frame(self, stamp: float, img) -> None:  # noqa: ANN001
        if img is not None:  # None: lost in transport
            self.info_pub.publish(cv.camera_info_msg(self.intrinsics, stamp))
            self.image_pub.publish(cv.image_msg(img, stamp))

    def on_shutdown(self) -> None:
        if self.camera_kind == "render" and self.render_times:
            self.get_logger().info(f"render time: {len(self.render_times)} frames, {spread_ms(self.render_times)}")

    def _odom(self) -> None:
        self._physics()
        now = self.now_s()
        for n in self.names:
            if self.node_odometry:  # the latest update of turtlebot3_node's odometry
                odo = self.node_odometry[n]
                pose, (v, w) = odo.pose, odo.velocity
            else:
                r = self.robots[n]
                v, w = body_velocity(r.state.wheel, r.params)  # encoders: no slip
                pose = odom_from_world(r.state.odom, self.starts[n])
            self.odom_pub[n].publish(cv.odometry_msg(pose, (float(v), float(w)), now, n))


def main(args: list[str] | None = None) -> int:
    return run_node(TwinNode, args)


if __name__ == "__main__":
    sys.exit(main())
