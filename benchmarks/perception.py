"""Perception benchmark: ms per 640x480 frame for detection + pose of 2 and 5 tags,
full-frame search against tracking (regions of interest predicted from the previous frame), on the
same recorded frames, with the accuracy of both and the tracker's lost-tag behaviour.

    PYTHONPATH=src python benchmarks/perception.py [--frames 300] [--repeats 3] [--out docs/benchmarks_perception.md]

For each case (number of tags x camera set-up) it renders one sequence of moving robots (Waffle Pi
speeds, motion blur, sensor noise, exposure changes) once, then runs the full-frame pipeline
(``TagDetector`` + ``Localizer``) and the tracking pipeline (``TagTracker`` + ``Localizer``) over the
same frames, alternating, ``--repeats`` times; the reported time is the median over repeats of the
mean per frame (rendering is not timed). Accuracy is the error of the accepted poses against the
true poses; "lost" counts robot-frames that full-frame detection localized and tracking did not.
Speed targets are checked here, never in the tests (the machine is shared and noisy).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "benchmarks"))

from machine import basic_info, write_page  # noqa: E402


def machine_info() -> dict[str, str]:
    """CPU model, cores, Python and library versions (for the benchmark pages)."""
    import importlib.metadata as md

    import cv2

    def version(dist: str) -> str:
        try:
            return md.version(dist)
        except md.PackageNotFoundError:
            return "not installed"

    return {
        **{k: v for k, v in basic_info().items() if k != "platform"},
        "opencv": cv2.__version__, "apriltag-python": version("apriltag-python"),
        "OpenCV threads": str(cv2.getNumThreads()), "load average (1 min) at start": f"{os.getloadavg()[0]:.2f}",
    }


def machine_table(info: dict[str, str]) -> list[str]:
    return ["| machine | |", "|---|---|", *[f"| {k} | {v} |" for k, v in info.items()]]


CASES = {
    # name: (render options, detector options, description)
    "2m": (dict(), dict(), "camera 2.0 m up (renderer default), tags about 33 px, quad_decimate 2 (detector default)"),
    "3m": (dict(camera_height=3.0, center=(0.0, 0.75)), dict(quad_decimate=1.5),
           "camera 3.0 m up over (0, 0.75) (the twin's `snpd reproduce --camera render` set-up), tags about 22 px, quad_decimate 1.5"),
    "exit": (dict(), dict(), "camera 2.0 m up, quad_decimate 2, robots on a wider ellipse that leaves the field of view "
             "(tags lost and found again: the tracker's fallbacks at work)"),
}
SCALE = {"2m": 1.0, "3m": 1.45, "exit": 1.55}


def record(n: int, case: str, frames: int, seed: int):
    """Render ``frames`` frames of ``n`` robots driving on a shared ellipse (all tags in view)."""
    from snpd.sim.render import OverheadRenderer, RenderOptions

    ropts, _, _ = CASES[case]
    opts = RenderOptions(**{k: v for k, v in ropts.items() if k != "center"}).over(ropts.get("center"))
    rng = np.random.default_rng(seed)
    r = OverheadRenderer(n, opts, rng)
    cx, cy = opts.center
    scale = SCALE[case]
    ax, ay = 0.55 * scale, 0.38 * scale
    omega = 0.2 / max(ax, ay)  # about 0.2 m/s along the ellipse, turning ~0.3 rad/s, plus a wiggle
    imgs, truth = [], []
    for k in range(frames):
        t = k / 30.0
        a = omega * t + np.arange(n) * 2 * np.pi / n
        wig = 0.4 * np.sin(1.5 * t + np.arange(n))
        p = np.column_stack([cx + ax * np.cos(a), cy + ay * np.sin(a), a + np.pi / 2 + wig])
        v = np.column_stack([-ax * omega * np.sin(a), ay * omega * np.cos(a), omega + 0.6 * np.cos(1.5 * t + np.arange(n))])
        imgs.append(r.render(p, v, rng))
        truth.append(p)
    return r, imgs, np.array(truth)


def run_pipeline(imgs, finder, localizer) -> tuple[float, np.ndarray, np.ndarray]:
    """Mean seconds per frame of detect + locate, and the poses (F, n, 3) and found flags (F, n)."""
    if hasattr(finder, "reset"):
        finder.reset()
    localizer.reset()
    poses, found = [], []
    t0 = time.perf_counter()
    for k, img in enumerate(imgs):
        res = localizer.locate(finder.detect(img), t=k / 30.0)
        poses.append(res.poses)
        found.append(res.found)
    dt = (time.perf_counter() - t0) / len(imgs)
    return dt, np.array(poses), np.array(found)


def accuracy(poses: np.ndarray, found: np.ndarray, truth: np.ndarray) -> dict[str, float]:
    from snpd.checks import wrap_angle

    e = poses[found] - truth[found]
    pos = np.hypot(e[:, 0], e[:, 1]) * 1e3
    yaw = np.degrees(np.abs(wrap_angle(e[:, 2])))
    return {"found": int(found.sum()), "total": int(found.size),
            "pos_median_mm": float(np.median(pos)), "pos_p99_mm": float(np.percentile(pos, 99)), "pos_max_mm": float(pos.max()),
            "yaw_median_deg": float(np.median(yaw)), "yaw_p99_deg": float(np.percentile(yaw, 99)), "yaw_max_deg": float(yaw.max())}


def lost_runs(full_found: np.ndarray, trk_found: np.ndarray) -> tuple[int, int]:
    """(robot-frames localized by full-frame but not by tracking, longest run of consecutive such frames)."""
    lost = full_found & ~trk_found
    longest = 0
    for i in range(lost.shape[1]):
        run = 0
        for v in lost[:, i]:
            run = run + 1 if v else 0
            longest = max(longest, run)
    return int(lost.sum()), longest


def bench_case(n: int, case: str, frames: int, repeats: int, seed: int) -> dict:
    from snpd.vision import Localizer, TagDetector
    from snpd.vision.track import TagTracker

    _, dopts, _ = CASES[case]
    r, imgs, truth = record(n, case, frames, seed)
    det = TagDetector(**dopts)
    trk = TagTracker(TagDetector(**dopts), tag_ids=[rob.tag_id for rob in r.robots])
    loc = Localizer(r.camera, r.world_from_camera, r.robots)
    t_full, t_trk = [], []
    for _ in range(repeats):
        dt, pf, ff = run_pipeline(imgs, det, loc)
        t_full.append(dt)
        dt, pt, ft = run_pipeline(imgs, trk, loc)
        t_trk.append(dt)
    both = ff & ft
    diff = np.abs(pf[both] - pt[both]).max(axis=0) if both.any() else np.full(3, np.nan)
    lost, longest = lost_runs(ff, ft)
    full_ms, trk_ms = float(np.median(t_full)) * 1e3, float(np.median(t_trk)) * 1e3
    return {"n": n, "case": case, "frames": frames, "full_ms": full_ms, "track_ms": trk_ms, "ratio": full_ms / trk_ms,
            "full_ms_all": [x * 1e3 for x in t_full], "track_ms_all": [x * 1e3 for x in t_trk],
            "acc_full": accuracy(pf, ff, truth), "acc_track": accuracy(pt, ft, truth),
            "max_pose_diff": (float(diff[0] * 1e3), float(diff[1] * 1e3), float(math.degrees(diff[2]))),
            "lost": lost, "longest_lost_run": longest, "tracker": dict(trk.stats)}


def markdown(results: list[dict], info: dict[str, str], args) -> str:
    lines = [
        "## Perception: full-frame detection vs tracking",
        "",
        f"`PYTHONPATH=src python benchmarks/perception.py --frames {args.frames} --repeats {args.repeats}` — detection + pose "
        "(`Localizer.locate`) per 640×480 frame, on the same pre-rendered frames (rendering not timed): robots driving on "
        "an ellipse at about 0.2 m/s, turning up to 1 rad/s, motion blur, sensor noise and exposure jitter on, true `wT_c`. "
        f"Times are the median over {args.repeats} alternating passes of the mean per frame. Target: tracking ≥ 4× faster, equal "
        "accuracy, no tag lost for more than one frame.",
        "",
        *machine_table(info),
        "",
    ]
    for case, (_, _, desc) in CASES.items():
        rows = [r for r in results if r["case"] == case]
        if not rows:
            continue
        lines += [f"### {desc}", "",
                  "| tags | full frame (ms) | tracking (ms) | speed-up | target ≥ 4× | lost robot-frames (longest run) | full searches by the tracker |",
                  "|---|---|---|---|---|---|---|"]
        for r in rows:
            ok = "met" if r["ratio"] >= 4 and r["longest_lost_run"] <= 1 else "**missed**"
            if case == "exit":  # a stress case beyond the target's conditions: report, do not judge the speed
                ok = "n/a (tags out of view)" if r["longest_lost_run"] <= 1 else "**lost > 1 frame**"
            lines.append(f"| {r['n']} | {r['full_ms']:.2f} | {r['track_ms']:.3f} | {r['ratio']:.1f}× | {ok} | "
                         f"{r['lost']} ({r['longest_lost_run']}) | {r['tracker']['full_searches']} of {r['tracker']['frames']} frames |")
        lines += ["", "| tags | method | localized | position median / p99 / max (mm) | yaw median / p99 / max (deg) |",
                  "|---|---|---|---|---|"]
        for r in rows:
            for name, key in (("full frame", "acc_full"), ("tracking", "acc_track")):
                a = r[key]
                lines.append(f"| {r['n']} | {name} | {a['found']}/{a['total']} | {a['pos_median_mm']:.3f} / {a['pos_p99_mm']:.3f} / "
                             f"{a['pos_max_mm']:.3f} | {a['yaw_median_deg']:.3f} / {a['yaw_p99_deg']:.3f} / {a['yaw_max_deg']:.3f} |")
        lines += ["", "Largest difference between the two methods' poses on frames both localized: " + "; ".join(
            f"{r['n']} tags {r['max_pose_diff'][0]:.1e} mm, {r['max_pose_diff'][1]:.1e} mm, {r['max_pose_diff'][2]:.1e} deg"
            for r in rows) + " (x, y, yaw).", ""]
    lines += [
        "How tracking works (`snpd.vision.track.TagTracker`): each tag's corners and corner velocity from the last frame "
        "predict a crop (the tag's box plus 0.3 of its size, at least 16 px and two threshold tiles, plus one frame of motion); crops start at "
        "multiples of the detector's threshold tile (4 × quad_decimate px, 6 for 1.5), so the AprilTag library sees the "
        "same decimated pixels and tiles as in the full frame and returns the same corners. A full-frame search runs "
        "at start, and in the same frame whenever a crop misses its tag, so "
        "a tag seen in the previous frame is never lost by the tracking. While an expected tag is missing (out of view), "
        "the full frame is searched every second frame (`lost_search_every=2`) and, between, a growing crop around where "
        "it was last seen: a returning tag is found in the frame where full-frame detection finds it or the next one.",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--cases", default="2m,3m,exit")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks_perception.md"))
    args = ap.parse_args()
    info = machine_info()
    results = []
    for case in args.cases.split(","):
        for n in (2, 5):
            r = bench_case(n, case, args.frames, args.repeats, args.seed + n)
            results.append(r)
            print(f"{case} {n} tags: full {r['full_ms']:.2f} ms, tracking {r['track_ms']:.3f} ms, {r['ratio']:.1f}x; "
                  f"lost {r['lost']} (longest run {r['longest_lost_run']}); accuracy full/track position median "
                  f"{r['acc_full']['pos_median_mm']:.3f}/{r['acc_track']['pos_median_mm']:.3f} mm, found "
                  f"{r['acc_full']['found']}/{r['acc_track']['found']} of {r['acc_full']['total']}", flush=True)
    info["load average (1 min) at end"] = f"{os.getloadavg()[0]:.2f}"
    text = markdown(results, info, args)
    write_page(args.out, text)  # only now that everything was measured
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
