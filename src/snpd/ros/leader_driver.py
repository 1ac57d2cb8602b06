"""``leader_driver``: publishes the configured path's ``(v, omega)`` on ``/<leader>/cmd_vel``.

The path is :func:`snpd.sim.paths.make_path` of the config's ``path`` (the simulator's paths), open
loop, time measured from the node's start. After ``duration`` seconds it commands zero and exits
(``snpd ros bringup`` then stops the graph). Zero also on shutdown: the robot keeps its last command.
"""

from __future__ import annotations

import sys

from rclpy.qos import QoSProfile, ReliabilityPolicy

from snpd.ros import conversions as cv
from snpd.ros.runtime import SnpdNode, flush_wait, run_node
from snpd.sim.paths import make_path

__all__ = ["LeaderDriverNode", "main"]


class LeaderDriverNode(SnpdNode):
    def __init__(self) -> None:
        super().__init__("leader_driver")
        s = self.settings
        self.path = make_path(s.scenario.path, s.base_dir)
        self.topic = f"/{s.ros.leader}/cmd_vel"
        self.pub = self.create_publisher(cv.twist_type(s.ros.cmd_vel_type), self.topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        self.t0 = self.now_s()
        self.create_timer(1.0 / s.ros.leader_rate, self._tick)
        self.get_logger().info(f"driving {s.ros.leader} along {s.scenario.path} for {s.scenario.duration:g} s")

    def _send(self, v: float, w: float) -> None:
        self.pub.publish(cv.make_twist(self.settings.ros.cmd_vel_type, v, w, self.now_s(), f"{self.settings.ros.leader}/base_footprint"))

    def _tick(self) -> None:
        t = self.now_s() - self.t0
        if t >= self.settings.scenario.duration:
            self.get_logger().info(f"path finished after {t:.2f} s")
            self.finish(0)
            return
        v, w = self.path.command(t)
        self._send(float(v), float(w))

    def on_shutdown(self) -> None:
        for _ in range(3):
            self._send(0.0, 0.0)
            flush_wait(0.02)
        flush_wait(0.2)


def main(args: list[str] | None = None) -> int:
    return run_node(LeaderDriverNode, args)


if __name__ == "__main__":
    sys.exit(main())
