"""``formation_controller``: poses -> ``/<follower>/cmd_vel`` through :class:`snpd.control.formation.FormationController`
(one per follower) or, with ``controller.kind: consensus``, one
:class:`snpd.control.consensus.ConsensusController` for all (:mod:`snpd.ros.consensus_steps`).

Subscribes ``/<robot>/pose`` (PoseStamped, frame ``world``) for the leader and every follower (or,
with the node parameter ``with_localizer``, runs the localizer in its process and takes the poses
from it directly: ``ros.localizer_in_controller``) and,
with ``controller.leader_velocity: commanded``, the leader's ``cmd_vel`` (feedforward). One control
step per follower whenever a new follower pose pairs with a leader pose of the same camera frame
(consensus: once robot 0's, the follower's and its neighbours' poses of one frame are in; the
followers whose poses are in step together). The gates below hold per follower over the poses its
step uses (:attr:`FormationControllerNode.needs`).
Publishes ``/<follower>/cmd_vel`` (``ros.cmd_vel_type``) and ``/<follower>/formation_state``
(layout in :mod:`snpd.ros.conversions`), and at :data:`~snpd.ros.markers.MARKER_RATE` from its own
timer ``/formation/markers`` (visualization_msgs/MarkerArray, frame ``world``: robots, trails,
targets, offset points, links, each follower's error and gains; :mod:`snpd.ros.markers`) from the
newest accepted poses that are not stale; a DELETEALL when it stops.

Formations (``formation`` in the config, :mod:`snpd.control.shapes`): each follower pairs with its own
leader's pose (the lead robot or another follower) and, behind a follower, takes the command last
sent to that follower as its feedforward. The references follow the config's
``formation_switches`` (times from the controller's start), and a JSON message on ``/formation``
(std_msgs/String, e.g. ``{"shape": "line_abreast", "spacing": 0.5, "blend": 5}``) switches the shape
now, the references moving smoothly over ``blend`` seconds; a switch must keep who follows whom. A
message is checked whole (:func:`snpd.ros.safety.formation_message`, :func:`~snpd.ros.safety.with_switch`)
before the schedule is replaced: a rejected one changes nothing. Each message is answered on
``/formation/status`` (std_msgs/String, latched) with JSON ``{"message", "accepted", "reason"}``.

Safety (the TurtleBot3 keeps its last command forever): zero is published at start, when a pose is
non-finite or jumps impossibly, when the newest pose gets older than ``ros.stale_limit``, when the
controller raises, and on shutdown. Out-of-order and future stamps are dropped; a pose pair whose
stamp the watchdog would call stale (age by stamp, not arrival) makes no step and no non-zero
command. Every rejection is logged with its reason, each reason at most once per ``ros.log_period``.

Readiness: no follower is commanded (beyond the zeros) until a fresh pose (by stamp, within
``ros.stale_limit``) of every robot has arrived; the controller says so on
:data:`~snpd.ros.conversions.READY_TOPIC` (``"waiting": "no fresh pose of tb3_1"``, then
``"ready": true`` after its first control step), which the leader driver waits for. With
``controller.leader_velocity: commanded`` a leader command older than ``ros.stale_limit`` (by its
stamp for TwistStamped, by its arrival for Twist) is not used: the follower gets zero instead.
Every second it checks that it is the only publisher on each follower's ``cmd_vel`` and that each
``/<robot>/pose`` has one publisher (poses from two sources are not trustworthy); otherwise it logs
the topic and the other publisher, sends zero and exits with code 1. Commanding a follower to move
for 2 s while its ``/odom`` does not move logs an ERROR (:mod:`snpd.ros.ignored_commands`: a wrong
``ros.cmd_vel_type`` for the robot's node) and goes on.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import replace

import numpy as np
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.qos import QoSProfile, ReliabilityPolicy

from snpd.experiments.build import places_of, schedule_of
from snpd.control.formation import FormationController, saturate
from snpd.control.shapes import ReferenceSchedule
from snpd.errors import ParameterError
from snpd.ros import conversions as cv
from snpd.ros.consensus_steps import ConsensusSteps
from snpd.ros.ignored_commands import watch_odometry
from snpd.ros.markers import LIFETIME, MARKER_RATE, FormationMarkers
from snpd.ros.runtime import LATCHED, SnpdNode, flush_wait, run_node, spread_ms
from snpd.ros.safety import PoseGate, formation_message, is_stale, shorten, with_switch
from snpd.ros.settings import Settings

__all__ = ["FormationControllerNode", "main"]


def _controller_for(settings: Settings, j: int) -> FormationController:
    c = settings.scenario.controller
    ref = np.atleast_2d(np.asarray(c.reference, dtype=float))
    return FormationController(replace(c, reference=tuple(ref[j if ref.shape[0] > 1 else 0])))


def _schedule(settings: Settings) -> ReferenceSchedule | None:
    """The formation's reference schedule, or None without a formation (fixed references)."""
    if settings.scenario.formation is None:
        return None
    return schedule_of(settings.scenario)


class FormationControllerNode(SnpdNode):
    def __init__(self) -> None:
        super().__init__("formation_controller")
        r = self.settings.ros
        self.leader, self.followers = r.leader, list(r.followers)
        self.leader_of = self.settings.leader_of()
        graph = self.settings.graph()
        # controller.kind consensus: one controller for all followers; leader-follower: one per follower
        self.consensus = None if graph is None else ConsensusSteps(self.settings.scenario, graph, self.leader, self.followers)
        self.controllers = [] if self.consensus else [_controller_for(self.settings, j) for j in range(len(self.followers))]
        # the robots whose poses of one frame a follower's step uses: its leader's and its own, or
        # (consensus) robot 0's, its own and those of the followers it hears
        self.needs = self.consensus.needs if self.consensus else {f: (self.leader_of[f], f) for f in self.followers}
        self.dependents = {n: [f for f in self.followers if n in self.needs[f]] for n in r.robots}
        self.schedule = _schedule(self.settings)
        self.t0 = self.now_s()
        self.last_cmd = {f: np.zeros(2) for f in self.followers}
        self.gates = {n: PoseGate(n, r.max_speed, r.jump_tolerance, r.max_future) for n in r.robots}
        self.last_step_stamp = {f: -math.inf for f in self.followers}
        self.stopped = {f: True for f in self.followers}
        self.last_zero = {f: -math.inf for f in self.followers}
        self.leader_cmd: np.ndarray | None = None
        self.leader_cmd_time = -math.inf  # its stamp (TwistStamped) or arrival (Twist)
        self.ready = False
        qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
        tw = cv.twist_type(r.cmd_vel_type)
        self.cmd_pub = {f: self.create_publisher(tw, f"/{f}/cmd_vel", qos) for f in self.followers}
        self.state_pub = {f: self.create_publisher(cv.Float64MultiArray, f"/{f}/formation_state", qos) for f in self.followers}
        # with_localizer (bringup sets it from ros.localizer_in_controller): main() runs the localizer in
        # this process and it hands the poses to _on_pose; subscribing as well would deliver each twice
        self.with_localizer = bool(self.declare_parameter("with_localizer", False, ParameterDescriptor(read_only=True)).value)
        if not self.with_localizer:
            for n in r.robots:
                self.create_subscription(cv.PoseStamped, f"/{n}/pose", lambda m, n=n: self._on_pose(n, m), qos)
        if self.settings.scenario.controller.leader_velocity == "commanded":
            self.create_subscription(tw, f"/{self.leader}/cmd_vel", self._on_leader_cmd, qos)
        self.create_subscription(cv.String, "/formation", self._on_formation, qos)  # without a formation: to say so
        self.formation_status = self.create_publisher(cv.String, "/formation/status", LATCHED)
        self.ignored = watch_odometry(self, self.followers, r.cmd_vel_type)
        self.marker_times: list[float] = []  # seconds per array (build, convert, publish): logged at shutdown
        self.markers = FormationMarkers(r.robots, self.leader_of, self.settings.scenario.controller.d,
                                        self.consensus.links if self.consensus else None)
        self.marker_pub = self.create_publisher(cv.MarkerArray, cv.MARKERS_TOPIC, QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE))
        self.create_timer(1.0 / MARKER_RATE, self._publish_markers)
        self.create_timer(1.0 / r.watchdog_rate, self._watchdog)
        self.create_timer(1.0, self._check_publishers)
        for f in self.followers:
            self._zero(f, "start: no pose yet", log=False)
        self.announce(False, self._waiting_for(self.now_s()))
        self.get_logger().info(
            f"controlling {self.followers} behind {self.leader}"
            f"{f' by consensus on the links {self.consensus.links}' if self.consensus else ''}: {r.cmd_vel_type} on /<follower>/cmd_vel, "
            f"stale limit {r.stale_limit} s, feedforward {self.settings.scenario.controller.leader_velocity}"
        )

    # --- inputs ---------------------------------------------------------------------------------

    def _on_leader_cmd(self, msg) -> None:
        v = cv.twist_from_msg(msg)
        if not np.all(np.isfinite(v)):
            self.warn("leader_cmd", f"leader cmd_vel non-finite {v.tolist()}: ignored")
            return
        self.leader_cmd = v
        self.leader_cmd_time = cv.stamp_to_sec(msg.header.stamp) if hasattr(msg, "header") else self.now_s()

    def _on_pose(self, robot: str, msg) -> None:
        pose, stamp = cv.pose_from_msg(msg)
        if msg.header.frame_id not in ("world", ""):
            self.warn(f"frame:{robot}", f"{robot}: pose in frame {msg.header.frame_id!r}, expected 'world': ignored")
            return
        verdict = self.gates[robot].check(pose, stamp, self.now_s())
        if not verdict.ok:
            self.warn(f"{verdict.reason}:{robot}", f"rejected pose: {verdict.detail}")
            if verdict.unsafe:
                for f in self._affected(robot):
                    self._zero(f, f"bad pose of {robot} ({verdict.reason})")
            return
        # before the first step any robot's pose may be the one readiness waited for: try them all
        self._try_step(self.dependents[robot] if self.ready else self.followers)

    def _affected(self, robot: str) -> list[str]:
        """Followers whose control uses this robot's pose: itself and, down the chains, the ones behind it
        (consensus: itself and those that hear it; a follower that hears them only uses valid poses)."""
        if self.consensus:
            return list(self.dependents[robot])
        out, todo = [], [robot]
        while todo:
            n = todo.pop()
            for f in self.dependents.get(n, []):
                if f not in out:
                    out.append(f)
                    if f != n:
                        todo.append(f)
        return out

    def _on_formation(self, msg) -> None:
        # checked whole, on a new schedule, before anything changes: a rejected message changes nothing
        try:
            if self.schedule is None:
                raise ParameterError("/formation", msg.data, "ignored: the config has no formation (add a formation: section)")
            formation, blend = formation_message(msg.data, len(self.followers))
            if self.consensus:  # the shape's places in robot 0's frame, as the schedule holds them
                formation = places_of(formation)
            schedule = with_switch(self.schedule, self.now_s() - self.t0, formation, blend)
        except ParameterError as exc:
            # rate-limited per reason (a fixed set), not per key: a flood of made-up keys stays bounded
            self.warn(f"formation_msg:{exc.reason.split(':')[0][:60]}", f"rejected /formation {shorten(msg.data)!r}: {shorten(str(exc), 400)}")
            self._formation_reply(msg.data, False, shorten(str(exc), 400))
            return
        self.schedule = schedule
        self.get_logger().info(f"formation switch: {shorten(msg.data)} (blend {blend:g} s)")
        self._formation_reply(msg.data, True, f"switching now, blend {blend:g} s")

    def _formation_reply(self, text: str, accepted: bool, reason: str) -> None:
        """The answer to a /formation message on /formation/status (latched: a later echo sees the last)."""
        self.formation_status.publish(cv.String(data=json.dumps({"message": shorten(text), "accepted": accepted, "reason": reason})))

    # --- control ----------------------------------------------------------------------------------

    def _try_step(self, candidates: list[str]) -> None:
        """Step the ``candidates`` whose poses of one frame are in: under the leader-follower
        controller one after another (a follower behind another takes the command just sent to
        it), under consensus together."""
        if self.consensus:
            self._step_some(candidates)
        else:
            for f in candidates:
                self._step_some([f])

    def _gate(self, f: str) -> np.ndarray | None:
        """The feedforward ``(v, omega)`` for a step of ``f`` now, or None: no step (the poses it needs
        are not of one new frame, they are stale, readiness lacks a robot, or the leader's command is
        stale; zeros are sent where the safety rules say so)."""
        stamps = [self.gates[n].stamp for n in self.needs[f]]
        fg = self.gates[f]
        if any(st is None for st in stamps) or fg.stamp <= self.last_step_stamp[f]:
            return None
        tol = self.settings.ros.pair_tolerance or 0.5 / self.settings.scenario.camera.rate
        if max(stamps) - min(stamps) > tol:
            return None
        s = self.settings
        now, r, newest = self.now_s(), s.ros, min(stamps)
        # age by the stamp, not by arrival: frames a stopped source exposed long ago must not command
        if is_stale(newest, now, r.stale_limit, 1.0 / r.watchdog_rate):
            self.warn(f"stale:{f}", f"{f}: no control step from poses stamped {now - newest:.3f} s ago "
                      f"(stale limit {r.stale_limit} s; a paused source, or clocks not synchronised?)")
            if not self.stopped[f]:
                self._zero(f, f"stale pose: {now - newest:.3f} s old (stale limit {r.stale_limit} s)")
            return None
        if not self.ready and self._waiting_for(now):
            return None  # not before a fresh pose of every robot: the leader waits for the same
        if self.leader_of[f] != self.leader:
            return self.last_cmd[self.leader_of[f]]  # what the follower in front executes now
        if s.scenario.controller.leader_velocity != "commanded":
            return np.zeros(2)  # not used: the controller estimates it from robot 0's poses
        lv = self.leader_cmd
        if lv is None:
            self.warn("no_leader_cmd", f"no {self.leader}/cmd_vel received yet: feedforward (0, 0)")
            lv = np.zeros(2)
        elif now - self.leader_cmd_time > r.stale_limit:
            # a stopped or paused leader driver: its last command is no longer what the leader does
            self._zero(f, f"stale leader cmd_vel: newest is {now - self.leader_cmd_time:.3f} s old "
                       f"(stale limit {r.stale_limit} s; by its {'stamp' if r.cmd_vel_type == 'TwistStamped' else 'arrival'})")
            return None
        return lv

    def _step_some(self, candidates: list[str]) -> None:
        ready = {f: lv for f in candidates if (lv := self._gate(f)) is not None}
        if not ready:
            return
        becomes_ready = not self.ready
        refs = None if self.schedule is None else self.schedule.at(self.now_s() - self.t0)
        try:
            steps = self._steps(ready, refs)
        except (ValueError, FloatingPointError) as exc:
            for f in ready:
                self._zero(f, f"controller rejected the input: {exc}")
            return
        lim = self.settings.scenario.controller.limits
        for f, (out, stamp) in steps.items():
            v, w, sat = saturate(out.v, out.w, lim.v_max, lim.w_max)  # current limits, always
            first = self.last_step_stamp[f] == -np.inf
            self.last_step_stamp[f] = stamp
            now = self.now_s()
            self._publish_cmd(f, float(v), float(w), now)
            if first:
                self.get_logger().info(f"first control step for {f}")
            self.stopped[f] = False
            lp, fp = self.gates[self.leader_of[f]].pose, self.gates[f].pose
            (w1x, w2x), (w1y, w2y), Px, Py = self._neurons(f)
            self.state_pub[f].publish(cv.state_msg({
                "t": now, "stamp": stamp, "valid": 1.0,
                "leader_x": lp[0], "leader_y": lp[1], "leader_theta": lp[2],
                "follower_x": fp[0], "follower_y": fp[1], "follower_theta": fp[2],
                "leader_v": out.leader_velocity[0], "leader_w": out.leader_velocity[1],
                "e_x": out.e_x, "e_y": out.e_y,
                "w1_x": w1x, "w2_x": w2x, "w1_y": w1y, "w2_y": w2y,
                "P11_x": Px[0, 0], "P12_x": Px[0, 1], "P22_x": Px[1, 1], "P11_y": Py[0, 0], "P12_y": Py[0, 1], "P22_y": Py[1, 1],
                "u_x": out.u_x, "u_y": out.u_y, "v_raw": out.v_raw, "w_raw": out.w_raw, "v": v, "w": w,
                "saturated": float(bool(sat) or bool(out.saturated)),
            }))
        if becomes_ready:  # after the first step's state: the leader starts after it
            self.ready = True
            self.announce(True)
            self.get_logger().info("ready: fresh poses of every robot")

    def _steps(self, ready: dict[str, np.ndarray], refs: np.ndarray | None) -> dict:
        """``{follower: (its step's output, stamp)}`` of one control step of the ``ready`` followers
        (each with its feedforward), the references ``refs`` (N, 2) from the schedule (None: fixed)."""
        if self.consensus:
            if refs is not None:
                self.consensus.set_references(refs)
            poses = {n: self.gates[n].pose for f in ready for n in self.needs[f]}
            stamp = self.gates[self.leader].stamp
            return {f: (out, stamp) for f, out in self.consensus.step(list(ready), poses, ready, stamp).items()}
        (f, lv), = ready.items()
        j = self.followers.index(f)
        if refs is not None:
            self.controllers[j].reference = refs[j]
        fg = self.gates[f]
        return {f: (self.controllers[j].step(self.gates[self.leader_of[f]].pose, fg.pose, lv, fg.stamp), fg.stamp)}

    def _neurons(self, f: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Follower ``f``'s ``(w_x, w_y, P_x, P_y)``."""
        j = self.followers.index(f)
        if self.consensus:
            return self.consensus.neurons(j)
        c = self.controllers[j]
        return c.neuron_x.w, c.neuron_y.w, c.neuron_x.P, c.neuron_y.P

    def _waiting_for(self, now: float) -> str:
        """What readiness still lacks ("no fresh pose of tb3_1"), or "" when every robot's newest pose
        is fresh by the watchdog's test."""
        r = self.settings.ros
        old = [n for n in r.robots if is_stale(self.gates[n].stamp, now, r.stale_limit, 1.0 / r.watchdog_rate)]
        return f"no fresh pose of {', '.join(old)}" if old else ""

    def _check_publishers(self) -> None:
        if not self.refuse_second_publishers({f"/{f}/cmd_vel": 1 for f in self.followers}, "two drivers on one robot"):
            self.refuse_second_publishers({f"/{n}/pose": 1 for n in self.settings.ros.robots},
                                          "poses from two sources are not trustworthy")

    def _publish_cmd(self, f: str, v: float, w: float, now: float) -> None:
        self.last_cmd[f] = np.array([v, w])
        self.ignored[f].commanded(now, v, w)
        self.cmd_pub[f].publish(cv.make_twist(self.settings.ros.cmd_vel_type, v, w, now, f"{f}/base_footprint"))

    def _zero(self, f: str, reason: str, log: bool = True) -> None:
        now = self.now_s()
        if log:
            self.warn(f"zero:{f}:{reason.split(':')[0]}", f"{f}: commanding zero velocity: {reason}")
        self._publish_cmd(f, 0.0, 0.0, now)
        self.state_pub[f].publish(cv.state_msg({"t": now, "valid": 0.0, "v": 0.0, "w": 0.0, "saturated": 0.0}))
        self.stopped[f] = True
        self.last_zero[f] = now

    def _watchdog(self) -> None:
        r = self.settings.ros
        now = self.now_s()
        period = 1.0 / r.watchdog_rate
        if not self.ready:
            self.announce(False, self._waiting_for(now))
        for f in self.followers:
            stamps = [self.gates[n].stamp for n in self.needs[f]]
            newest = None if any(st is None for st in stamps) else min(stamps)
            if not is_stale(newest, now, r.stale_limit, period):
                continue
            if not self.stopped[f]:
                age = math.inf if newest is None else now - newest
                self._zero(f, f"stale pose: newest is {age:.3f} s old (stale limit {r.stale_limit} s)")
            elif now - self.last_zero[f] >= 0.2:  # keep repeating zero at 5 Hz while stale
                self._publish_cmd(f, 0.0, 0.0, now)
                self.last_zero[f] = now

    def _publish_markers(self) -> None:
        """The formation as markers, from the newest poses the watchdog does not call stale."""
        started = time.perf_counter()
        r, now = self.settings.ros, self.now_s()
        poses = {n: (g.pose, g.stamp) for n, g in self.gates.items()
                 if not is_stale(g.stamp, now, r.stale_limit, 1.0 / r.watchdog_rate)}
        if not poses:
            return
        refs = {f: self.consensus.reference(j) if self.consensus else self.controllers[j].reference
                for j, f in enumerate(self.followers)}
        gains = {f: (*self._neurons(f)[0], *self._neurons(f)[1]) for f in self.followers}
        try:
            msg = cv.marker_array_msg(self.markers.build(poses, refs, gains), now, LIFETIME)
        except Exception as exc:  # noqa: BLE001 - a drawing fault must not stop the control loop
            self.warn("markers", f"/formation/markers not published: {exc!r}")
            return
        self.marker_pub.publish(msg)
        self.marker_times.append(time.perf_counter() - started)

    def on_shutdown(self) -> None:
        for _ in range(3):
            for f in self.followers:
                self._publish_cmd(f, 0.0, 0.0, self.now_s())
            flush_wait(0.02)
        self.get_logger().info("shutdown: zero velocity sent to " + ", ".join(self.followers))
        if self.marker_times:  # what drawing the formation costs the loop (its callbacks share one thread)
            self.get_logger().info(f"markers: {len(self.marker_times)} arrays, per array {spread_ms(self.marker_times, 2)}")
        self.marker_pub.publish(cv.delete_markers_msg())  # after the zeros: those come first
        flush_wait(0.25)


def _nodes() -> FormationControllerNode | tuple[FormationControllerNode, SnpdNode]:
    """The controller; with ``with_localizer`` the controller and the localizer, which hands it each
    pose in process (it still publishes ``/<robot>/pose``). The controller comes first: it is shut
    down first (its zeros)."""
    ctrl = FormationControllerNode()
    if not ctrl.with_localizer:
        return ctrl
    from snpd.ros.localizer import LocalizerNode

    try:
        loc = LocalizerNode()
    except BaseException:  # a bad vision config: the controller's zeros, then the error
        ctrl.on_shutdown()
        ctrl.destroy_node()
        raise
    loc.pose_sinks.append(ctrl._on_pose)
    return ctrl, loc


def main(args: list[str] | None = None) -> int:
    return run_node(_nodes, args)


if __name__ == "__main__":
    sys.exit(main())
