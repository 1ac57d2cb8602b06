"""Measure the render-and-detect pipeline's pose error and speed (numbers for docs/vision.md).

    PYTHONPATH=src python scripts/measure_vision.py [--frames 300] [--backend apriltag|pupil|both]

For each backend (each in its own process: the two AprilTag wrappers cannot be loaded together) it
renders random scenes of three robots (tags fully in view, robots moving at up to the Waffle Pi's
0.26 m/s and 1.82 rad/s so motion blur is on), detects and localizes them with the true camera
pose, and prints per-axis bias and standard deviation, the error quantiles, outliers (> 5 mm or
> 0.5 deg), the detection rate and the time per frame. Then it measures calibration from the
reference tag and the pose error when the calibrated ``world_from_camera`` is used.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "vision"))


def measure(backend: str, frames: int, seed: int) -> dict:
    from vision_helpers import random_scene  # the in-view scene sampler shared with the tests

    from snpd.checks import wrap_angle
    from snpd.sim.render import OverheadRenderer
    from snpd.vision import Localizer, TagDetector, calibrate_world_from_camera

    rng = np.random.default_rng(seed)
    r = OverheadRenderer(3, None, rng)
    det = TagDetector(backend=backend)
    rid, rsize, rpose = r.options.reference_tag
    cal = calibrate_world_from_camera([det.detect(r.render(None, None, rng)) for _ in range(30)], r.camera, rid, rsize, rpose)
    wTc = cal.world_from_camera
    dR = wTc[:3, :3] @ r.world_from_camera[:3, :3].T
    cal_err = {"position_mm": float(np.linalg.norm(wTc[:3, 3] - r.world_from_camera[:3, 3]) * 1e3),
               "angle_deg": float(math.degrees(math.acos(min(1.0, (np.trace(dR) - 1) / 2))))}
    results = {}
    for label, T in (("true_wTc", r.world_from_camera), ("calibrated_wTc", wTc)):
        loc = Localizer(r.camera, T, r.robots)
        errs, found, total, t_render, t_detect = [], 0, 0, 0.0, 0.0
        srng = np.random.default_rng(seed + 1)
        for _ in range(frames):
            poses = random_scene(r, srng)
            speed = srng.uniform(0, 0.26, 3)
            head = poses[:, 2]
            vel = np.column_stack([speed * np.cos(head), speed * np.sin(head), srng.uniform(-1.82, 1.82, 3)])
            t0 = time.perf_counter()
            img = r.render(poses, vel, srng)
            t1 = time.perf_counter()
            res = loc.locate(det.detect(img))
            t2 = time.perf_counter()
            t_render += t1 - t0
            t_detect += t2 - t1
            total += 3
            found += int(res.found.sum())
            for i in np.flatnonzero(res.found):
                e = res.poses[i] - poses[i]
                e[2] = float(wrap_angle(e[2]))
                errs.append(e)
        E = np.array(errs)
        pos = np.hypot(E[:, 0], E[:, 1]) * 1e3
        yaw = np.degrees(np.abs(E[:, 2]))
        results[label] = {
            "detected": f"{found}/{total}",
            "bias_x_mm": float(E[:, 0].mean() * 1e3), "bias_y_mm": float(E[:, 1].mean() * 1e3),
            "bias_theta_deg": float(np.degrees(E[:, 2].mean())),
            "std_x_mm": float(E[:, 0].std() * 1e3), "std_y_mm": float(E[:, 1].std() * 1e3),
            "std_theta_deg": float(np.degrees(E[:, 2].std())),
            "pos_median_mm": float(np.median(pos)), "pos_p99_mm": float(np.percentile(pos, 99)), "pos_max_mm": float(pos.max()),
            "yaw_median_deg": float(np.median(yaw)), "yaw_p99_deg": float(np.percentile(yaw, 99)), "yaw_max_deg": float(yaw.max()),
            "outliers": int(np.sum((pos > 5) | (yaw > 0.5))),
            "render_ms": t_render / frames * 1e3, "detect_localize_ms": t_detect / frames * 1e3,
        }
    return {"backend": backend, "frames": frames, "calibration_error": cal_err, **results}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--backend", default="both", choices=("apriltag", "pupil", "both"))
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.backend != "both":
        print(json.dumps(measure(args.backend, args.frames, args.seed), indent=1))
        return
    for b in ("apriltag", "pupil"):
        out = subprocess.run([sys.executable, __file__, "--backend", b, "--frames", str(args.frames), "--seed", str(args.seed)],
                             capture_output=True, text=True, check=True)
        print(out.stdout, end="")


if __name__ == "__main__":
    main()
