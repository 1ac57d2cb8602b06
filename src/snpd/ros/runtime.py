"""What every snpd node shares: settings from the config file + ROS parameters, a validating
set-parameters callback, rate-limited warnings, a ``main`` that shuts down safely, and how a node
logs what its own work cost.

A node process handles SIGINT and SIGTERM itself (rclpy's own handlers would shut the context down
before the node could publish its last, zero, command): the signal ends the spin loop, then
:meth:`SnpdNode.on_shutdown` runs with the middleware still up.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import Any, Callable, Sequence

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from snpd.experiments.config import ConfigError, merge, read_config_file
from snpd.errors import ParameterError
from snpd.ros import conversions as cv
from snpd.ros.safety import RateLimitedLog
from snpd.ros.settings import Settings, flatten, resolved_dict, settings_from_dict, unflatten

__all__ = ["SnpdNode", "run_node", "ensure_environment", "LATCHED"]

# the readiness topic: a node that joins late still gets each publisher's last word
LATCHED = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def ensure_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """Defaults the PyPI ROS wheels need: the RMW implementation they ship (FastDDS). The wheels'
    bootstrapper sets ``LD_LIBRARY_PATH`` itself by re-executing Python; no ``AMENT_PREFIX_PATH``
    or sourced setup file is needed. Discovery range and domain are left to the caller."""
    env = os.environ if env is None else env
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return env


class SnpdNode(Node):
    """Base node: ``self.settings`` (validated), ``self.warn(key, msg)`` rate-limited, ``self.now_s()``,
    ``self.announce(ready, waiting)`` on the readiness topic, ``self.refuse_second_publishers(...)``."""

    def __init__(self, name: str) -> None:
        super().__init__(name)
        path = self.declare_parameter("config", "").value
        self._file_data: dict[str, Any] = read_config_file(path) if path else {}
        base = os.path.dirname(os.path.abspath(path)) if path else None
        defaults = resolved_dict(settings_from_dict(self._file_data))
        self._flat: dict[str, Any] = {}
        for pname, value in flatten(defaults).items():
            p = self.declare_parameter(pname, value, ParameterDescriptor(dynamic_typing=True))
            self._flat[pname] = p.value
        from pathlib import Path

        self._base_dir = Path(base) if base else None
        self.settings: Settings = self._build(self._flat)
        self.exit_code = 0
        self.done = False
        self.warn = RateLimitedLog(self.get_logger().warning, self.settings.ros.log_period)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self._ready_pub = None
        self._announced: tuple[bool, str] | None = None

    def _build(self, flat: dict[str, Any]) -> Settings:
        data = merge(self._file_data, unflatten(flat))
        return settings_from_dict(data, self._base_dir)

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        flat = dict(self._flat)
        for p in params:
            if p.name == "config":
                return SetParametersResult(successful=False, reason="config: the file is read at start; restart the node to change it")
            if p.name in flat:  # node-specific parameters (e.g. the recorder's bag) are the node's business
                flat[p.name] = p.value
        try:
            new = self._build(flat)
        except (ParameterError, ValueError, TypeError) as exc:
            self.get_logger().warning(f"rejected parameter change: {exc}")
            return SetParametersResult(successful=False, reason=str(exc))
        self._flat, self.settings = flat, new
        self.on_settings(new)
        return SetParametersResult(successful=True)

    def on_settings(self, settings: Settings) -> None:
        """Called after an accepted parameter change (subclasses apply what they can live)."""

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def on_shutdown(self) -> None:
        """Called once on the way out (signal, exception, or ``done``), middleware still running."""

    def finish(self, code: int = 0) -> None:
        self.exit_code, self.done = code, True

    def announce(self, ready: bool, waiting: str = "") -> None:
        """Say on :data:`~snpd.ros.conversions.READY_TOPIC` whether this node is ready for the
        leader to start, and if not what it waits for; only a change is published."""
        if self._announced == (ready, waiting):
            return
        if self._ready_pub is None:
            self._ready_pub = self.create_publisher(cv.String, cv.READY_TOPIC, LATCHED)
        self._ready_pub.publish(cv.ready_msg(self.get_name(), ready, waiting))
        self._announced = (ready, waiting)

    def second_publisher(self, topics: dict[str, int]) -> str | None:
        """The first of ``topics`` (name -> publishers allowed, this node's own counted) that has
        more publishers, described with the other publishers' node names; None when all are alone."""
        own = f"{self.get_namespace().rstrip('/')}/{self.get_name()}"
        for topic, allowed in topics.items():
            infos = self.get_publishers_info_by_topic(topic)
            if len(infos) <= allowed:
                continue
            names = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]
            mine = own in names
            if mine:  # our own publisher is not the intruder
                names.remove(own)
            twin = " (named as this node: another graph on this ROS_DOMAIN_ID?)" if own in names else ""
            return f"{topic} has {len(infos)} publishers, {allowed} allowed; {'the other' if mine else 'they are'}: {', '.join(names)}{twin}"
        return None

    def refuse_second_publishers(self, topics: dict[str, int], why: str) -> bool:
        """:meth:`second_publisher`; on a find log it as an error and :meth:`finish` with code 1 (the
        spin loop ends, :meth:`on_shutdown` sends zero). True when found."""
        found = self.second_publisher(topics)
        if found is not None:
            self.get_logger().error(f"second publisher: {found}: {why}; stopping (zero sent)")
            self.finish(1)
        return found is not None


def run_node(factory: Callable[[], SnpdNode | tuple[SnpdNode, ...]], args: list[str] | None = None) -> int:
    """Create the node (or the nodes of one process: ``factory`` may return a tuple, the first is shut
    down first) and spin them until SIGINT/SIGTERM, an exception, or a node's ``done``; then each
    node's ``on_shutdown()``. Returns the process exit code (the highest of the nodes')."""
    ensure_environment()
    stop: list[int] = []

    def handler(signum, _frame):  # noqa: ANN001
        stop.append(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    nodes: tuple[SnpdNode, ...] = ()
    executor = None
    code = 0
    try:
        try:
            made = factory()
        except (ConfigError, ParameterError) as exc:
            print(f"snpd: bad parameter: {exc}", file=sys.stderr)
            return 2
        nodes = made if isinstance(made, tuple) else (made,)
        # one executor for the process's nodes (the composed controller has two); against
        # rclpy.spin_once(node) per call, and the EventsExecutor: docs/benchmarks_ros.md
        executor = _executor()
        for n in nodes:
            executor.add_node(n)
        while not stop and not any(n.done for n in nodes) and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
        code = max(n.exit_code for n in nodes)
    except Exception as exc:  # noqa: BLE001 - whatever happened, stop the robots first
        for n in nodes:
            n.get_logger().error(f"exception, stopping: {exc!r}")
        code = 1
        raise
    finally:
        try:
            if executor is not None:  # first: a node's on_shutdown may spin it alone (the recorder drains)
                executor.shutdown()
            for n in nodes:
                try:
                    n.on_shutdown()
                finally:
                    n.destroy_node()
        finally:
            if rclpy.ok():
                rclpy.shutdown()
            for s, h in old.items():
                signal.signal(s, h)
    return code


def _executor():
    """rclpy's SingleThreadedExecutor (benchmarks/ros_latency.py replaces this to spin the same nodes
    with others)."""
    return SingleThreadedExecutor()


def flush_wait(seconds: float) -> None:
    """Give the middleware time to deliver the last messages before the node goes away."""
    time.sleep(seconds)


def spread_ms(seconds: Sequence[float], digits: int = 1, peak: bool = False) -> str:
    """``"median X ms, p99 Y ms"`` (``peak``: and ``", max Z ms"``) of durations in seconds: how the
    nodes log what their work cost them (tests and scripts/measure_ros_graph.py read these lines)."""
    a = np.asarray(seconds) * 1e3
    text = f"median {np.median(a):.{digits}f} ms, p99 {np.percentile(a, 99):.{digits}f} ms"
    return text + (f", max {a.max():.{digits}f} ms" if peak else "")
