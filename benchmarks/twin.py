"""Rendered-camera digital twin benchmark: simulated seconds per wall second.

    PYTHONPATH=src python benchmarks/twin.py [--duration 50] [--repeats 3] [--out docs/benchmarks_twin.md]

Runs the paper's experiment as ``snpd reproduce --camera render`` builds it (the default scenario,
the scenario's ``render:`` defaults, ``RenderSection``: camera 3.0 m above (0, 0.75), quad_decimate 1.5, camera at 30 Hz): every frame
rendered (floor texture, robots with their tag36h11 images, reference tag, lens distortion, optical
and motion blur, vignetting, exposure jitter, read + shot noise), detected and localized, and the
controller and robots simulated. Only the closed loop is timed (``run_formation``); building the
camera (pre-rendering the static scene, calibrating ``wT_c`` from 30 frames) is reported apart.

Side by side in one run, on the same scenario and seed:

* ``before``: the whole-frame renderer (``tests/vision/reference_renderer.py``, the region
  renderer's test oracle), fresh noise every frame (``noise_bank=0``) and a full-frame AprilTag
  search: the work the twin did per frame before the region renderer, the noise bank and tracking.
* ``region renderer``: only the robots' regions redrawn on the pre-rendered scene, full-frame search.
* ``region + tracking, fresh noise``: as the default but drawing new normals for every frame.
* ``default``: region renderer, noise from the pre-drawn bank, tracking (what ``rendered_camera``
  builds), timed ``--repeats`` times (median and best reported).

Then one profiled run of the default (time per frame in rendering, sensor model, detection,
localization, and the rest of the loop) shows where the time goes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(0, str(ROOT / "tests" / "vision"))  # the whole-frame renderer lives with its tests

from machine import write_page  # noqa: E402
from perception import machine_info, machine_table  # noqa: E402


def fresh_noise(r) -> None:
    """Make renderer ``r`` draw new normals for every frame (``noise_bank=0``)."""
    from snpd.sim.render.sensor import Sensor

    s = r.sensor
    r.sensor = Sensor(s.shape, read_noise=s.read_noise, shot_noise=s.shot_noise, exposure_jitter=s.exposure_jitter, noise_bank=0)


def build(duration: float, seed: int, config: str):
    from snpd.experiments.build import _make_camera
    from snpd.experiments.scenario import Scenario
    from snpd.control.formation import world_pose
    from snpd.sim.paths import make_path

    s = Scenario(duration=duration, camera_kind="render", seed=seed)
    path = make_path(s.path)
    rel0 = np.atleast_2d(np.asarray(s.follower_initial, dtype=float))
    f0 = world_pose(np.asarray(path.initial_pose), rel0)
    t0 = time.perf_counter()
    cam = _make_camera(s, 1 + rel0.shape[0], np.random.default_rng(s.seed))
    setup = time.perf_counter() - t0
    r = cam.renderer
    if config == "before":
        from reference_renderer import render_reference

        # the camera renders every frame through render_clean: the whole frame, every time
        r.render_clean = lambda poses, velocities=None, copy=True: render_reference(r, poses, velocities)
        fresh_noise(r)
        cam.detector = cam.detector.detector
    elif config == "regions":
        cam.detector = cam.detector.detector
    elif config == "fresh":
        fresh_noise(r)
    elif config == "pipelined":
        cam.pipeline = True
    elif config != "default":
        raise ValueError(config)
    cam.reset()
    return s, path, f0, cam, setup


def run(duration: float, seed: int, config: str) -> dict:
    from snpd.control.formation import FormationController
    from snpd.sim.loop import run_formation

    s, path, f0, cam, setup = build(duration, seed, config)
    t0 = time.perf_counter()
    out = run_formation(path, f0, FormationController(s.controller), cam, s.duration, s.camera.rate, s.robot)
    wall = time.perf_counter() - t0
    err = np.hypot(out["e_x"], out["e_y"]).reshape(len(out["t"]), -1)[:, 0]
    last = out["t"] >= out["t"][-1] - 10.0
    return {"config": config, "wall": wall, "setup": setup, "speed": s.duration / wall, "ms_per_frame": wall / len(out["t"]) * 1e3,
            "valid": float(np.mean(out["valid"])), "final_error_mm": float(np.nanmean(err[last]) * 1e3),
            "stats": dict(cam.stats), "tracker": dict(getattr(cam.detector, "stats", {}))}


def profile(duration: float, seed: int) -> dict:
    """Per-frame time of each stage in the default configuration (wall clock around each call)."""
    from snpd.control.formation import FormationController
    from snpd.sim.loop import run_formation

    s, path, f0, cam, _ = build(duration, seed, "default")
    r, det, loc = cam.renderer, cam.detector, cam.localizer
    acc = {"render: robots' regions": 0.0, "render: sensor (exposure, noise, 8 bit)": 0.0, "detection (tracking)": 0.0, "localization": 0.0}

    def timed(name, f):
        def g(*a, **k):
            t0 = time.perf_counter()
            out = f(*a, **k)
            acc[name] += time.perf_counter() - t0
            return out
        return g

    r._render_regions = timed("render: robots' regions", r._render_regions)
    r.sensor.apply = timed("render: sensor (exposure, noise, 8 bit)", r.sensor.apply)
    det.detect = timed("detection (tracking)", det.detect)
    loc.locate = timed("localization", loc.locate)
    t0 = time.perf_counter()
    out = run_formation(path, f0, FormationController(s.controller), cam, s.duration, s.camera.rate, s.robot)
    wall = time.perf_counter() - t0
    n = len(out["t"])

    class Perfect:  # the loop alone: controller, robots, records
        measures = "truth"

        def frame(self, p):
            return p.copy(), np.bool_(True)

    t0 = time.perf_counter()
    run_formation(path, f0, FormationController(s.controller), Perfect(), s.duration, s.camera.rate, s.robot)
    loop = time.perf_counter() - t0
    stages = {k: v / n * 1e3 for k, v in acc.items()}
    stages["loop without camera (controller, robots, records)"] = loop / n * 1e3
    stages["rest (frame bookkeeping, velocities, random draws, timing wrappers)"] = wall / n * 1e3 - sum(stages.values())
    return {"total_ms": wall / n * 1e3, "stages": stages, "duration": duration}


def markdown(results: dict, prof: dict, info: dict[str, str], args) -> str:
    d = results["default"]
    speeds = [x["speed"] for x in d]
    med, best = float(np.median(speeds)), float(np.max(speeds))
    budget = 1000.0 / 30.0 / 10.0
    lines = [
        "## Rendered-camera digital twin: simulated seconds per wall second",
        "",
        f"`PYTHONPATH=src python benchmarks/twin.py --duration {args.duration:g} --repeats {args.repeats}` — the paper's experiment "
        f"({args.duration:g} s, leader on the default circle, one follower) with `--camera render` options (the scenario's `render:` defaults, `RenderSection`: camera "
        "3.0 m above (0, 0.75), quad_decimate 1.5), camera at 30 Hz, every frame rendered (floor texture, robots with their "
        "tag36h11 images, reference tag, lens distortion, optical and motion blur, vignetting, exposure jitter, read + shot "
        "noise), detected and localized. Only the closed loop is timed. Target: ≥ 10× real time, i.e. ≤ "
        f"{budget:.2f} ms per frame for everything.",
        "",
        *machine_table(info),
        "",
        "| configuration | wall (s) | ms / frame | × real time | frames valid | formation error, last 10 s (mm) |",
        "|---|---|---|---|---|---|",
    ]
    names = {"before": "before: whole-frame renderer, fresh noise, full-frame detection",
             "regions": "region renderer, noise bank, full-frame detection",
             "fresh": "region renderer, fresh noise, tracking",
             "pipelined": "region renderer, noise bank, tracking, pipelined on a worker thread",
             "default": "**default**: region renderer, noise bank, tracking"}
    for key in ("before", "regions", "fresh", "pipelined", "default"):
        for x in results.get(key, []):
            lines.append(f"| {names[key]} | {x['wall']:.2f} | {x['ms_per_frame']:.2f} | {x['speed']:.1f}× | {x['valid']:.3f} | {x['final_error_mm']:.2f} |")
    before = results["before"][0]["speed"] if results.get("before") else float("nan")
    verdict = "met" if med >= 10 else ("met in the best run, not in the median" if best >= 10 else "**missed**")
    worst = float(np.min(speeds))
    lines += [
        "",
        f"Default: median {med:.1f}× real time (best {best:.1f}×, worst {worst:.1f}×) over {len(d)} runs — target ≥ 10× "
        f"(median): {verdict}. "
        f"Speed-up over `before` in the same run: {med / before:.1f}×. Building the camera (static scene, noise bank, "
        f"calibration from 30 frames) takes {d[0]['setup']:.2f} s once. The tracker ran {d[0]['tracker'].get('full_searches', 0)} "
        f"full-frame searches in {d[0]['tracker'].get('frames', 0)} frames (the follower is out of view for about 4 s: "
        "while it is missing the full frame is searched every second frame). `before` uses today's localizer "
        "(0.1 ms per tag; it was 0.5), so it is faster than the 1.7× measured with the original code.",
        "",
        f"### Where the time goes (default, one profiled run of {prof['duration']:g} s: {prof['total_ms']:.2f} ms per frame)",
        "",
        "| stage | ms / frame | share |",
        "|---|---|---|",
    ]
    for k, v in prof["stages"].items():
        lines.append(f"| {k} | {v:.3f} | {100 * v / prof['total_ms']:.0f} % |")
    lines += [
        "",
        "What makes it fast: the static scene (floor, reference tag) is rendered, remapped through the lens model, blurred "
        "and vignetted once; per frame only each robot's canvas rectangle (its box and tag over the exposure, with motion "
        "blur sub-exposures) is redrawn, and only the output pixels that depend on it are remapped and blurred (equal to "
        "the whole-frame renderer to 3e-7, tested). The sensor model still runs on every pixel; its normals come from a "
        "pre-drawn bank (`RenderOptions.noise_bank`, default 4 frames' worth, a random contiguous window per frame: every "
        "pixel's noise is N(0, 1) and independent of its neighbours; `noise_bank=0` draws fresh normals, the `fresh` row). "
        "Tags are detected in regions of interest predicted from the previous frame (`TagTracker`), localized as before. "
        "The optional camera pipeline (`pipeline=True`) runs the sensor model, detection and localization of each frame "
        "on a worker thread (the AprilTag library and OpenCV release the GIL) while the loop renders the next frame; its "
        "measurements are the sequential camera's, frame by frame (tested), but on this shared machine it was not faster "
        "(GIL hand-offs, and the second core is often busy), so it is off by default.",
        "",
        "The remaining time is spread: the robots' regions (two draws, a remap and a blur per robot, mostly Python "
        "overhead of small calls), the sensor model (four OpenCV passes over the full 640×480 float image, memory-bound), "
        "the AprilTag library's work per crop (about 0.1 ms), localization (PnP for the tilt check and the floor-plane "
        "fit, about 0.1 ms per tag), and the loop outside the camera (controller, robots, records: not vision code). "
        "The machine is shared: with other jobs on both cores every stage slows down together (runs of the same "
        "configuration vary from about 6× to 14×).",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks_twin.md"))
    args = ap.parse_args()
    info = machine_info()
    results: dict[str, list[dict]] = {}
    plan = ["default", "before", "pipelined", "default", "regions", "fresh"] + ["default"] * max(0, args.repeats - 2)
    for config in plan:
        x = run(args.duration, args.seed, config)
        results.setdefault(config, []).append(x)
        print(f"{config:8s}: {x['wall']:.2f} s wall for {args.duration:g} s simulated = {x['speed']:.1f}x real time "
              f"({x['ms_per_frame']:.2f} ms/frame), valid {x['valid']:.3f}, final error {x['final_error_mm']:.2f} mm", flush=True)
    prof = profile(min(args.duration, 10.0), args.seed)
    print("profile (ms/frame):", {k: round(v, 3) for k, v in prof["stages"].items()})
    info["load average (1 min) at end"] = f"{os.getloadavg()[0]:.2f}"
    text = markdown(results, prof, info, args)
    write_page(args.out, text)  # only now that everything was measured
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
