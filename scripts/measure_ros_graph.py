"""The live ROS graph's numbers for docs/ros.md: formation error, safety stops and latency on the twin.

    PYTHONPATH=src python scripts/measure_ros_graph.py [--runs 3] [--out docs/ros_measured.md] [--page-only]

Runs the graph tests that print what they measure (``pytest -v -s``, each run a new pytest process;
each test claims a ROS domain of its own and keeps DDS on loopback):

* ``tests/ros/test_graph.py``: the model camera's graph (the follower started 0.3 m off; true error
  from 20 s after the first control step; the recorder's pose -> cmd_vel latency), and the
  controller's stop when the poses stop (pose loss -> zero command);
* ``tests/ros/test_graph_render.py``: the rendered graph with the localizer in a process of its
  own (true error; the localizer stopped -> the first zero cmd_vel; exposure and image -> cmd_vel
  latency from the controller's state; the localizer's and the twin's time per frame, from their logs);
* ``tests/ros/test_consensus_ring.py``: consensus on the line 1 - 2 - 3, tb3_3's tag lost for good,
  with the localizer in the controller's process and apart (the followers that hear tb3_3 stop; tb3_1
  drives on);
* ``tests/ros/test_crash_stops_robots.py``: the controller killed (SIGKILL) in the model and the
  rendered graph: when bringup's zeros reach every robot's ``cmd_vel``.

The model graph's test also prints what the controller's ``/formation/markers`` cost it (its log).

The tests assert their requirements (the numbers below are what they measured while passing); a
run where any test fails writes nothing and exits 1. The page gives each number per run and the
range over the runs.
"""

from __future__ import annotations

import argparse
import ast
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import NamedTuple

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
sys.path.insert(0, str(ROOT / "src"))

MODEL = "tests/ros/test_graph.py::test_twin_holds_formation_and_sigterm_leaves_zero"
EDGES = "tests/ros/test_graph.py::test_controller_edges_nan_out_of_order_stale"
RENDER = "tests/ros/test_graph_render.py::test_render_graph_holds_formation_and_localizer_loss_stops_follower"
LOST = "tests/ros/test_consensus_ring.py::test_a_lost_robot_in_the_twin_stops_the_followers_that_hear_it"
CRASH = "tests/ros/test_crash_stops_robots.py::test_kill_9_of_the_controller_stops_every_robot"
TESTS = (MODEL, EDGES, RENDER, f"{LOST}[localizer_in_controller]", f"{LOST}[localizer_apart]", f"{CRASH}[model]",
         f"{CRASH}[render_composed]")


class Measure(NamedTuple):
    """One number a test prints: in test ``test``'s output, group ``group`` of ``pattern`` (a word: that
    key of the dict of seconds the first group holds, in ms)."""

    test: str
    what: str
    pattern: str
    group: int | str = 1
    unit: str = ""


MEASURES = (
    Measure(MODEL, "model camera: true formation error from 20 s after the first control step, max",
            r"true formation error >= 20 s: max ([\d.]+) cm", unit="cm"),
    Measure(MODEL, "model camera: pose -> cmd_vel at the recorder, median",
            r"latency pose->cmd_vel: (\{.*\})", "median_s", "ms"),
    Measure(MODEL, "model camera: pose -> cmd_vel at the recorder, p99",
            r"latency pose->cmd_vel: (\{.*\})", "p99_s", "ms"),
    Measure(MODEL, "model camera: the controller's markers (build, convert, publish an array), median",
            r"markers: \d+ arrays, per array median ([\d.]+) ms", unit="ms"),
    Measure(MODEL, "model camera: the controller's markers, p99",
            r"markers: \d+ arrays, per array median [\d.]+ ms, p99 ([\d.]+) ms", unit="ms"),
    Measure(EDGES, "model camera: poses stop -> zero command (stale limit 500 ms)",
            r"pose loss -> zero command: (\d+) ms", unit="ms"),
    Measure(RENDER, "rendered: true formation error from 20 s after the first control step, max",
            r"render mode: true formation error >= 20 s: max ([\d.]+) cm", unit="cm"),
    Measure(RENDER, "rendered: localizer stopped -> zero cmd_vel, after the last pose's stamp (stale limit 500 ms)",
            r"localizer stop -> zero cmd_vel: (\d+) ms after the last pose's stamp", unit="ms"),
    Measure(RENDER, "rendered: localizer stopped -> zero cmd_vel, after the last pose's arrival",
            r"localizer stop -> zero cmd_vel: \d+ ms after the last pose's stamp, (\d+) ms after its arrival", unit="ms"),
    Measure(RENDER, "rendered: exposure -> cmd_vel computed, median",
            r"latency exposure->cmd_vel: median ([\d.]+) ms", unit="ms"),
    Measure(RENDER, "rendered: image publication -> cmd_vel computed, median",
            r"image publication->cmd_vel \(nominal [\d.]+ ms image delay\): median ([\d.]+)", unit="ms"),
    Measure(RENDER, "rendered: image publication -> cmd_vel computed, p99",
            r"image publication->cmd_vel \(nominal [\d.]+ ms image delay\): median [\d.]+, p99 ([\d.]+) ms", unit="ms"),
    Measure(RENDER, "rendered: localizer's detect + locate per frame, median",
            r"localizer per frame: \d+ frames, median ([\d.]+) ms", unit="ms"),
    Measure(RENDER, "rendered: localizer's detect + locate per frame, p99",
            r"localizer per frame: \d+ frames, median [\d.]+ ms, p99 ([\d.]+) ms", unit="ms"),
    Measure(RENDER, "rendered: the twin's render per frame, median",
            r"twin: \d+ frames, median ([\d.]+) ms", unit="ms"),
    *(Measure(f"{LOST}[{mode}]", f"consensus, line 1 - 2 - 3, {where}: tb3_3 lost -> {robot} zero (stale limit 500 ms)",
              rf"{robot}: zero (\d+) ms after tb3_3's last pose", unit="ms")
      for mode, where in (("localizer_in_controller", "localizer in the controller"), ("localizer_apart", "localizer apart"))
      for robot in ("tb3_2", "tb3_3")),
    *(Measure(f"{LOST}[{mode}]", f"consensus, {where}: tb3_1 (does not hear tb3_3) after the loss, {end} speed",
              r"tb3_1 after tb3_3 was lost: \d+ commands in 5 s, v ([\d.]+)\.\.([\d.]+) m/s", group, "m/s")
      for mode, where in (("localizer_in_controller", "localizer in the controller"), ("localizer_apart", "localizer apart"))
      for end, group in (("least", 1), ("greatest", 2))),
    *(Measure(f"{CRASH}[{mode}]", f"{where}: kill -9 of the controller -> zero on every robot's cmd_vel (bringup's stop_robots)",
              r"zero on every cmd_vel (\d+) ms after kill -9", unit="ms")
      for mode, where in (("model", "model camera"), ("render_composed", "rendered, localizer in the controller"))),
)


def outputs(text: str) -> dict[str, str]:
    """Each test's printed output in a ``pytest -v -s`` log, by node id (its first appearance: the
    summary's FAILED lines name the test again)."""
    names = "|".join(re.escape(t) for t in sorted(TESTS, key=len, reverse=True))  # a parametrized id before its stem
    marks = [(m.start(), m.group(0)) for m in re.finditer(names, text)]
    out: dict[str, str] = {}
    for (start, test), (end, _) in zip(marks, marks[1:] + [(len(text), "")]):
        out.setdefault(test, text[start + len(test):end])
    return out


def value(m: Measure, out: str) -> float:
    found = re.search(m.pattern, out, re.MULTILINE)
    if found is None:
        raise ValueError(f"{m.test}: no line matches {m.pattern!r} in its output:\n{out[-2000:]}")
    if isinstance(m.group, str):  # a key of the latency dict test_graph.py prints (seconds), in ms
        return 1e3 * ast.literal_eval(found.group(1))[m.group]
    return float(found.group(m.group))


def one_run(env: dict[str, str]) -> dict[str, float]:
    """The tests once, in a new pytest process: every measure's number."""
    cmd = [sys.executable, "-m", "pytest", "-v", "-s", "-p", "no:cacheprovider", *TESTS]
    p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=1800)
    if p.returncode != 0:
        raise RuntimeError(f"the tests failed (exit {p.returncode}):\n{p.stdout[-4000:]}{p.stderr[-2000:]}")
    out = outputs(p.stdout)
    missing = [t for t in TESTS if t not in out]
    if missing:  # e.g. skipped for a missing package: no numbers of its own
        raise ValueError(f"no output of {', '.join(missing)} in the tests' log:\n{p.stdout[-3000:]}")
    return {m.what: value(m, out[m.test]) for m in MEASURES}


def _format(unit: str, values: list[float]) -> str:
    """How a measure's numbers are written: as the tests print them (whole milliseconds stay whole)."""
    if unit == "m/s":
        return "{:.3f}"
    if unit == "cm":
        return "{:.2f}"
    return "{:.0f}" if all(v == round(v) for v in values) else "{:.1f}"


def page(runs: list[dict[str, float]], argline: str, loads: tuple[float, float], day: str | None = None) -> str:
    from machine import basic_info

    from snpd.experiments.scenario import Scenario

    cam = Scenario().camera
    delay = 1e3 * (cam.latency_frames - 1) / cam.rate  # the twin publishes an image that long after its exposure
    info = basic_info()
    lines = ["# The live ROS graph, measured (`scripts/measure_ros_graph.py`)", "",
             f"`PYTHONPATH=src python scripts/measure_ros_graph.py {argline}` on {info['CPU']} ({info['cores']} cores, "
             f"load average {loads[0]:.1f} before, {loads[1]:.1f} after; Fast DDS on loopback), "
             f"{day or time.strftime('%Y-%m-%d')}: the graph tests that print what they measure, {len(runs)} times, each "
             "in a new pytest process with the twin's robot as the TurtleBot3 firmware drives it. Every test passed "
             "its own requirement in every run (formation under 3 cm, a zero within the stale limit, the "
             "healthy follower driving on). The twin renders 640 × 480 mono8 at 30 Hz; the localizer detects "
             "with apriltag-python (tests/ros/test_graph_render.py and test_consensus_ring.py say how each is set up). "
             "Exposure -> cmd_vel includes the camera's latency (the twin publishes an image "
             f"{cam.latency_frames - 1} frame{'' if cam.latency_frames == 2 else 's'} after its exposure, {delay:.1f} ms); "
             "image publication -> cmd_vel is that "
             "less the nominal delay. The numbers of each run are in ros_measured.json beside this page.", "",
             "| what | " + " | ".join(f"run {k + 1}" for k in range(len(runs))) + " | range |",
             "|---|" + "---|" * (len(runs) + 1)]
    for m in MEASURES:
        v = [r[m.what] for r in runs]
        fmt = _format(m.unit, v)
        cells = " | ".join(fmt.format(x) for x in v)
        lines.append(f"| {m.what} [{m.unit}] | {cells} | {fmt.format(min(v))}–{fmt.format(max(v))} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="measure_ros_graph.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=3, help="times to run the tests (default 3)")
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "ros_measured.md",
                    help="the page to write (the runs' numbers go beside it, as the same name .json)")
    ap.add_argument("--page-only", action="store_true", help="write the page again from the .json beside it; run nothing")
    args = ap.parse_args(argv)
    if args.runs < 1:
        ap.error(f"--runs={args.runs}: must be >= 1")
    numbers = args.out.with_suffix(".json")
    if args.page_only:
        kept = json.loads(numbers.read_text())
        args.out.write_text(page(kept["runs"], kept["argline"], tuple(kept["loads"]), kept["day"]))
        print(f"wrote {args.out} from {numbers}")
        return 0
    env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
           "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
    load0, runs = os.getloadavg()[0], []
    for k in range(args.runs):
        try:
            runs.append(one_run(env))
        except (RuntimeError, ValueError) as exc:
            print(f"run {k + 1}: {exc}\nnothing written", file=sys.stderr)
            return 1
        print(f"run {k + 1}/{args.runs} done", flush=True)
    kept = {"argline": f"--runs {args.runs}", "loads": [load0, os.getloadavg()[0]], "day": time.strftime("%Y-%m-%d"),
            "runs": runs}
    numbers.write_text(json.dumps(kept, indent=1) + "\n")
    args.out.write_text(page(runs, kept["argline"], tuple(kept["loads"]), kept["day"]))
    print(f"wrote {args.out} and {numbers}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
