"""What streaming a run to Rerun costs the control loop: the twin's rendered graph with and without
``snpd ros bringup --rerun FILE.rrd``.

    PYTHONPATH=src python benchmarks/rerun_live.py [--duration 20] [--repeats 3] [--quick] [--out docs/benchmarks_rerun.md]

Each run is ``snpd ros bringup --twin --config render.yaml --duration D --record BAG`` (``camera_kind:
render``: the twin renders, the localizer detects, the controller steps; the recorder records
everything, the raw images too, and with ``--record`` the localizer draws ``/camera/detections``
every 15th image), once as it is and once with ``--rerun live.rrd`` as well (the ``rerun_bridge``
streaming the series every 0.5 s and the detections at 2 Hz to a file, at nice 10). The two modes alternate,
the first mode of each repeat alternating too, so that the shared machine's load falls on both
alike. From each bag, as ``snpd analyze`` reports it (:func:`snpd.ros.analyze.latency`): the
image -> cmd_vel latency (the image's arrival at the recorder to the arrival of the cmd_vel computed
from it), median and p99. Not the pose -> cmd_vel latency ``snpd analyze`` also gives: in this graph
the controller takes the poses from the localizer in its own process before they are published
(``ros.localizer_in_controller``, the default), so a pose mostly reaches the recorder after its
cmd_vel: that latency is the order in which the recorder gets the two, not the loop's. Also the bridge's own time per batch (its log), the stream's size, and the control steps
recorded. ROS on loopback (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) in a ``ROS_DOMAIN_ID``
claimed with the tests' lock (tests/ros/ros_helpers.py).
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tests" / "ros"))  # the domain-id lock lives with the ROS tests

from machine import basic_info, write_page  # noqa: E402

MODES = ("without the stream", "with --rerun FILE.rrd")


def one_run(work: Path, env: dict, name: str, duration: float, stream: bool) -> dict:
    """One bringup; its latencies from the bag, the bridge's batch times, the stream's size."""
    from snpd.ros.analyze import latency, read_bag
    from snpd.ros.settings import load_settings

    run = work / name
    run.mkdir()
    (run / "render.yaml").write_text("camera_kind: render\n")
    cmd = [sys.executable, "-m", "snpd.cli", "ros", "bringup", "--twin", "--config", "render.yaml", "--duration",
           f"{duration:g}", "--record", "bag", "--log-dir", "logs"] + (["--rerun", "live.rrd"] if stream else [])
    p = subprocess.run(cmd, cwd=run, env=env, capture_output=True, text=True, timeout=600)
    if p.returncode != 0:
        raise RuntimeError(f"{name}: bringup exited {p.returncode}:\n{p.stdout[-1500:]}{p.stderr[-1500:]}")
    settings = load_settings(run / "bag" / "snpd_config.yaml")
    data = read_bag(run / "bag", settings)
    lat = latency(data, settings)
    out = {"image": lat.get("image", {"samples": 0}),
           "steps": int(sum((s[:, 3] == 1.0).sum() for s in data["state"].values()))}  # column 3: valid
    if stream:
        log = (run / "logs" / "rerun_bridge.log").read_text()
        m = re.search(r"(\d+) batches, \d+ series: per batch median ([\d.]+) ms, p99 ([\d.]+) ms", log)
        if m is None:
            raise RuntimeError(f"{name}: the bridge logged no batch times:\n{log[-1500:]}")
        out["batches"], out["batch_median_ms"], out["batch_p99_ms"] = int(m.group(1)), float(m.group(2)), float(m.group(3))
        out["rrd_bytes"] = (run / "live.rrd").stat().st_size
    shutil.rmtree(run)  # the raw images are 9 MB/s
    return out


def _ms(runs: list[dict], part: str, key: str) -> list[float]:
    return [1e3 * r[part][key] for r in runs if r[part].get("samples")]


def page(res: dict[str, list[dict]], duration: float, argline: str, loads: tuple[float, float]) -> str:
    from snpd.ros.rerun_bridge import SERIES_PERIOD

    info = basic_info()
    lines = ["## Streaming to Rerun while the graph runs (`benchmarks/rerun_live.py`)", "",
             f"`PYTHONPATH=src python benchmarks/rerun_live.py {argline}` on {info['CPU']} ({info['cores']} cores, "
             f"load average {loads[0]:.1f} before, {loads[1]:.1f} after; the machine is shared). Each run: the twin's "
             f"rendered graph (`camera_kind: render`) for {duration:g} s of the leader's path, recorded with "
             "`--record` (raw images included), without and with `--rerun FILE.rrd` (the `rerun_bridge` node), "
             "the two alternating. The latency as `snpd analyze` reports it from the bag: arrival at the "
             "recorder of the image to the arrival of the `cmd_vel` computed from it. (Not a follower pose's "
             "arrival: the controller takes the poses from the localizer in its own process before they are "
             "published, `ros.localizer_in_controller`, so they reach the recorder after the `cmd_vel`.)", "",
             "| run | mode | image -> cmd_vel median / p99 (ms) | control steps | "
             "bridge per batch median / p99 (ms) | stream |",
             "|---|---|---|---|---|---|"]
    order = sorted(((r["order"], mode, r) for mode, runs in res.items() for r in runs), key=lambda x: x[0])
    for k, mode, r in order:
        img = r["image"]
        bridge = (f"{r['batch_median_ms']:.1f} / {r['batch_p99_ms']:.1f} ({r['batches']} batches)"
                  if "batches" in r else "-")
        size = f"{r['rrd_bytes'] / 1e6:.1f} MB" if "rrd_bytes" in r else "-"
        lines.append(f"| {k + 1} | {mode} | {1e3 * img['median_s']:.1f} / {1e3 * img['p99_s']:.1f} | {r['steps']} | "
                     f"{bridge} | {size} |")
    a, b = (res[m] for m in MODES)

    def spread(mode: str, part: str, key: str) -> tuple[float, float, float]:
        v = _ms(res[mode], part, key)
        return float(np.median(v)), float(np.min(v)), float(np.max(v))

    def compare(part: str, key: str, what: str) -> str:
        (ma, la, ha), (mb, lb, hb) = spread(MODES[0], part, key), spread(MODES[1], part, key)
        where = "within" if lb <= ha and la <= hb else "outside"
        return (f"{what} {ma:.1f} ms without the stream (runs {la:.1f}-{ha:.1f}), {mb:.1f} ms with it ({lb:.1f}-{hb:.1f}; "
                f"{mb / ma:.2f}x, {where} the runs' spread)")

    batch = [r["batch_median_ms"] for r in b]
    lines += ["", "Over the runs (median of each run's figure, and the range of the runs): "
              + "; ".join([compare("image", "median_s", "image -> cmd_vel median"), compare("image", "p99_s", "p99")])
              + f". Control steps recorded: {np.mean([r['steps'] for r in a]):.0f} and {np.mean([r['steps'] for r in b]):.0f} "
              f"a run (a slowed loop would drop frames and steps). The bridge spends a median {np.median(batch):.1f} ms per "
              f"batch ({1 / SERIES_PERIOD:g} a second: {100 * np.median(batch) * 1e-3 / SERIES_PERIOD:.1f} % of a core) in "
              f"its own process at nice 10, plus the JPEG encoding of its images; the stream grows by "
              f"{np.median([r['rrd_bytes'] for r in b]) / 1e6 / duration:.2f} MB/s. The p99 figures come from a few "
              "control steps of each run and move most with the machine's load.", ""]
    return "\n".join(lines) + "\n"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=20.0, help="seconds of the leader's path per run (default 20)")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each mode, alternating (default 3)")
    ap.add_argument("--quick", action="store_true", help="8 s, one run each (a smoke test)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks_rerun.md"))
    args = ap.parse_args()
    duration, repeats = (8.0, 1) if args.quick else (args.duration, args.repeats)
    from ros_helpers import claimed_domain

    load0 = os.getloadavg()[0]
    res: dict[str, list[dict]] = {m: [] for m in MODES}
    with claimed_domain() as domain, tempfile.TemporaryDirectory(prefix="snpd_rerun_live_") as work:
        env = {**os.environ, "ROS_DOMAIN_ID": str(domain), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
               "RMW_IMPLEMENTATION": os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"), "MPLBACKEND": "Agg",
               "PYTHONPATH": os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")])}
        k = 0
        for i in range(repeats):
            for mode in (MODES if i % 2 == 0 else MODES[::-1]):
                r = one_run(Path(work), env, f"run{k}", duration, mode == MODES[1])
                r["order"] = k
                res[mode].append(r)
                k += 1
                print(f"run {k}/{2 * repeats} ({mode}): image -> cmd_vel median "
                      f"{1e3 * r['image'].get('median_s', np.nan):.1f} ms", flush=True)
    for mode, runs in res.items():  # a graph that measured nothing: say so, write nothing
        if any(not r["image"].get("samples") for r in runs):
            print(f"{mode}: a run without latency samples", file=sys.stderr)
            return 1
    argline = "--quick" if args.quick else f"--duration {duration:g} --repeats {repeats}"
    write_page(args.out, page(res, duration, argline, (load0, os.getloadavg()[0])))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
