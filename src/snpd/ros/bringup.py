"""Start a graph of snpd nodes as separate processes, and stop it safely. No rclpy import.

``snpd ros bringup --twin`` = twin + leader_driver + formation_controller (+ localizer when
``camera_kind: render``) [+ recorder]; without ``--twin`` only what runs beside real robots:
localizer (unless ``--no-localizer``, e.g. with an external pose source), leader_driver,
formation_controller [+ recorder]. The run ends when the leader driver finishes its path
(``duration``), a node fails, or on Ctrl-C / SIGTERM; nodes then get SIGTERM in an order that
leaves the robots stopped: controller and leader driver first (they send zero), the recorder last.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from snpd.ros.settings import Settings, load_settings, resolved_dict

__all__ = ["NodeProcess", "Graph", "graph_nodes", "write_resolved_config", "node_env"]

STOP_ORDER = ("formation_controller", "leader_driver", "localizer", "twin", "recorder")


def node_env(base: dict[str, str] | None = None, local_only: bool = False) -> dict[str, str]:
    """Environment for node processes: the RMW of the PyPI wheels by default; with ``local_only``
    (the twin) discovery is limited to this machine unless the caller chose otherwise."""
    env = dict(os.environ if base is None else base)
    env.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    if local_only:
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


@dataclass
class NodeProcess:
    name: str
    params: dict[str, str] = field(default_factory=dict)
    proc: subprocess.Popen | None = None

    def command(self) -> list[str]:
        cmd = [sys.executable, "-m", f"snpd.ros.{self.name}", "--ros-args"]
        for k, v in self.params.items():
            cmd += ["-p", f"{k}:={v}"]
        return cmd

    def start(self, env: dict[str, str], log_dir: Path | None = None) -> None:
        out = open(log_dir / f"{self.name}.log", "w") if log_dir else None  # noqa: SIM115
        self.proc = subprocess.Popen(self.command(), env=env, stdout=out or None, stderr=subprocess.STDOUT if out else None,
                                     start_new_session=True)

    def stop(self, timeout: float = 5.0) -> int | None:
        p = self.proc
        if p is None or p.poll() is not None:
            return None if p is None else p.returncode
        p.send_signal(signal.SIGTERM)
        try:
            return p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            return p.wait(2.0)


def write_resolved_config(settings: Settings, path: Path) -> Path:
    path.write_text(yaml.safe_dump(resolved_dict(settings), sort_keys=False, default_flow_style=None))
    return path


def graph_nodes(settings: Settings, config_path: Path, twin: bool, record: Path | None = None,
                localizer: bool = True) -> list[NodeProcess]:
    cfg = {"config": str(config_path)}
    nodes: list[NodeProcess] = []
    if record is not None:
        nodes.append(NodeProcess("recorder", {**cfg, "bag": str(record)}))
    if twin:
        nodes.append(NodeProcess("twin", dict(cfg)))
        if settings.scenario.camera_kind == "render":
            nodes.append(NodeProcess("localizer", dict(cfg)))
    elif localizer:
        nodes.append(NodeProcess("localizer", dict(cfg)))
    nodes.append(NodeProcess("formation_controller", dict(cfg)))
    nodes.append(NodeProcess("leader_driver", dict(cfg)))
    return nodes


class Graph:
    """The processes of one bringup. ``start()``, then ``wait()`` (until the leader driver exits,
    a node dies, or a signal), then ``stop()``."""

    def __init__(self, nodes: list[NodeProcess], env: dict[str, str], log_dir: Path | None = None) -> None:
        self.nodes = {n.name: n for n in nodes}
        self.env = env
        self.log_dir = log_dir

    def start(self, settle: float = 1.0) -> None:
        order = sorted(self.nodes.values(), key=lambda n: {"recorder": 0, "twin": 1, "localizer": 2, "formation_controller": 3}.get(n.name, 4))
        for n in order:
            n.start(self.env, self.log_dir)
            if n.name in ("recorder", "twin"):
                time.sleep(settle)  # let recorder and twin come up before the robots move

    def wait(self, timeout: float | None = None) -> str:
        stop: list[int] = []
        old = {s: signal.signal(s, lambda signum, _f: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
        t0 = time.monotonic()
        try:
            while not stop:
                for n in self.nodes.values():
                    rc = n.proc.poll() if n.proc else None
                    if rc is not None:
                        return f"{n.name} exited ({rc})"
                if timeout is not None and time.monotonic() - t0 > timeout:
                    return "timeout"
                time.sleep(0.1)
            return f"signal {stop[0]}"
        finally:
            for s, h in old.items():
                signal.signal(s, h)

    def stop(self) -> dict[str, int | None]:
        codes = {}
        for name in STOP_ORDER:
            if name in self.nodes:
                if name == "recorder":
                    time.sleep(0.5)  # record the last zero commands
                codes[name] = self.nodes[name].stop()
        return codes


def bringup(config: str | None, twin: bool, record: str | None = None, duration: float | None = None,
            localizer: bool = True, log_dir: str | None = None, overrides: dict | None = None) -> int:
    ov = dict(overrides or {})
    if duration is not None:
        ov["duration"] = duration
    settings = load_settings(config, ov)
    if record is not None and Path(record).exists():
        print(f"snpd ros bringup: error: {record} exists already; the recorder does not overwrite", file=sys.stderr)
        return 2
    workdir = Path(tempfile.mkdtemp(prefix="snpd_bringup_"))
    cfg = write_resolved_config(settings, workdir / "config.yaml")
    logs = Path(log_dir) if log_dir else None
    if logs:
        logs.mkdir(parents=True, exist_ok=True)
    nodes = graph_nodes(settings, cfg, twin, Path(record) if record else None, localizer)
    graph = Graph(nodes, node_env(local_only=twin), logs)
    print(f"snpd ros bringup: {'twin + ' if twin else ''}{', '.join(n.name for n in nodes if n.name != 'twin')}; "
          f"{settings.scenario.duration:g} s; config {cfg}" + (f"; recording {record}" if record else ""))
    graph.start()
    try:
        why = graph.wait()
    finally:
        codes = graph.stop()
    print(f"snpd ros bringup: stopped ({why}); exit codes {codes}")
    failed = {k: v for k, v in codes.items() if v not in (0, None, -signal.SIGTERM)}
    ok = why == "leader_driver exited (0)" or why.startswith("signal")
    return 0 if ok and not failed else 1
