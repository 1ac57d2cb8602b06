"""What every snpd node shares: settings from the config file + ROS parameters, a validating
set-parameters callback, rate-limited warnings, and a ``main`` that shuts down safely.

A node process handles SIGINT and SIGTERM itself (rclpy's own handlers would shut the context down
before the node could publish its last, zero, command): the signal ends the spin loop, then
:meth:`SnpdNode.on_shutdown` runs with the middleware still up.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from typing import Any, Callable

import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from snpd.experiments.config import ConfigError, merge, read_config_file
from snpd.errors import ParameterError
from snpd.ros.safety import RateLimitedLog
from snpd.ros.settings import Settings, flatten, resolved_dict, settings_from_dict, unflatten

__all__ = ["SnpdNode", "run_node", "ensure_environment"]


def ensure_environment(env: dict[str, str] | None = None) -> dict[str, str]:
    """Defaults the PyPI ROS wheels need: the RMW implementation they ship (FastDDS). The wheels'
    bootstrapper sets ``LD_LIBRARY_PATH`` itself by re-executing Python; no ``AMENT_PREFIX_PATH``
    or sourced setup file is needed. Discovery range and domain are left to the caller."""
    env = os.environ if env is None else env
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    return env


class SnpdNode(Node):
    """Base node: ``self.settings`` (validated), ``self.warn(key, msg)`` rate-limited, ``self.now_s()``."""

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


def run_node(factory: Callable[[], SnpdNode], args: list[str] | None = None) -> int:
    """Create the node and spin it until SIGINT/SIGTERM, an exception, or ``node.done``;
    then ``node.on_shutdown()``. Returns the process exit code."""
    ensure_environment()
    stop: list[int] = []

    def handler(signum, _frame):  # noqa: ANN001
        stop.append(signum)

    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    try:
        try:
            node = factory()
        except (ConfigError, ParameterError) as exc:
            print(f"snpd: bad parameter: {exc}", file=sys.stderr)
            return 2
        while not stop and not node.done and rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0.05)
        code = node.exit_code
    except Exception as exc:  # noqa: BLE001 - whatever happened, stop the robots first
        if node is not None:
            node.get_logger().error(f"exception, stopping: {exc!r}")
        code = 1
        raise
    finally:
        if node is not None:
            try:
                node.on_shutdown()
            finally:
                node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        for s, h in old.items():
            signal.signal(s, h)
    return code


def flush_wait(seconds: float) -> None:
    """Give the middleware time to deliver the last messages before the node goes away."""
    time.sleep(seconds)


def load_factory(spec: str, what: str) -> Callable[..., Any]:
    """Import ``package.module:function`` (the render-mode plug-ins). Raises :class:`ConfigError`."""
    import importlib

    if not spec:
        raise ConfigError(f"ros.{what}", spec, f"camera_kind 'render' needs ros.{what} = 'package.module:function' "
                          "(the default is snpd.ros.vision_plugins)")
    mod, _, fn = spec.partition(":")
    try:
        return getattr(importlib.import_module(mod), fn)
    except (ImportError, AttributeError) as exc:
        raise ConfigError(f"ros.{what}", spec, f"cannot be imported: {exc}") from exc
