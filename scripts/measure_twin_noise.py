"""Pose error of the rendered camera in the loop, at the reproduction's camera placement.

    PYTHONPATH=src python scripts/measure_twin_noise.py [--duration 50] [--seed 0]

Runs the default scenario (the paper's experiment, regularized) with ``camera_kind: render``:
every frame is rendered, detected and localized while the robots drive. It compares each delivered
measurement with the true pose at its exposure time and prints per-robot bias, standard deviation,
quantiles and outliers as JSON. These numbers set the defaults of the fast noise model
(``snpd.sim.measurement``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from snpd.checks import wrap_angle  # noqa: E402
from snpd.experiments.config import scenario_from_dict, to_plain  # noqa: E402
from snpd.experiments.build import run_scenario  # noqa: E402


def pose_errors(series: dict, latency: int) -> dict[str, np.ndarray]:
    out = {}
    for name, meas, true in (("leader", series["leader_meas"], series["leader_pose"]),
                             ("follower", series["follower_meas"][:, 0], series["follower_pose"][:, 0])):
        m, t = meas[latency:], true[: len(true) - latency]
        ok = np.isfinite(m[:, 0])
        e = m[ok] - t[ok]
        e[:, 2] = wrap_angle(e[:, 2])
        out[name] = e
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=50.0)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    s = scenario_from_dict({"camera_kind": "render", "duration": args.duration, "seed": args.seed})
    series = run_scenario(s)
    report = {"duration_s": args.duration, "frames": int(len(series["t"])),
              "frames_valid_fraction": float(np.mean(series["valid"])), "render": to_plain(s.render)}
    for name, e in pose_errors(series, s.camera.latency_frames).items():
        pos = np.hypot(e[:, 0], e[:, 1])
        yaw = np.degrees(np.abs(e[:, 2]))
        report[name] = {
            "samples": int(len(e)),
            "bias_mm": [float(e[:, 0].mean() * 1e3), float(e[:, 1].mean() * 1e3)],
            "std_mm": [float(e[:, 0].std() * 1e3), float(e[:, 1].std() * 1e3)],
            "rms_mm": [float(np.sqrt(np.mean(e[:, 0] ** 2)) * 1e3), float(np.sqrt(np.mean(e[:, 1] ** 2)) * 1e3)],
            "yaw_bias_deg": float(np.degrees(e[:, 2].mean())),
            "yaw_std_deg": float(np.degrees(e[:, 2].std())),
            "yaw_rms_deg": float(np.degrees(np.sqrt(np.mean(e[:, 2] ** 2)))),
            "position_median_p99_max_mm": [float(np.median(pos) * 1e3), float(np.quantile(pos, 0.99) * 1e3), float(pos.max() * 1e3)],
            "yaw_median_p99_max_deg": [float(np.median(yaw)), float(np.quantile(yaw, 0.99)), float(yaw.max())],
            "outliers_5mm_or_0.5deg": int(np.sum((pos > 0.005) | (yaw > 0.5))),
        }
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
