"""Benchmarks of the controller and the simulators, measured side by side in one run.

    PYTHONPATH=src python benchmarks/core.py [--quick]

1. controller step: one FormationController step (two neurons + kinematics, one follower), in
   microseconds;
2. batch throughput: control steps per second, robot simulation and camera model included, of the
   lockstep batch simulator at B = 1, 100 and 10,000 runs, against looping the single-run
   simulator over the same runs;
3. a 10,000-run, 50 s sweep end to end (`snpd sweep` machinery, 2 local workers).

Writes docs/benchmarks_core.md (machine, versions, figures, ratios).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from snpd.batch import simulate_group  # noqa: E402
from snpd.config import scenario_from_dict  # noqa: E402
from snpd.experiment import run_scenario  # noqa: E402
from snpd.formation import FormationController  # noqa: E402
from snpd.sweep import load_sweep, run_sweep  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import basic_info  # noqa: E402


def bench_controller(steps: int) -> float:
    rng = np.random.default_rng(0)
    ctrl = FormationController()
    leader = np.array([0.0, 0.0, 0.0])
    followers = np.array([-0.7, 0.0, 0.0]) + rng.normal(scale=0.01, size=(steps, 3))
    lv = np.array([0.1, 0.1])
    for k in range(200):  # warm up
        ctrl.step(leader, followers[k], lv)
    t0 = time.perf_counter()
    for k in range(steps):
        ctrl.step(leader, followers[k], lv)
    return (time.perf_counter() - t0) / steps * 1e6


def scenarios(n: int, duration: float) -> list:
    base = scenario_from_dict({"duration": duration})
    from dataclasses import replace

    return [replace(base, seed=i) for i in range(n)]


def bench_batch(B: int, duration: float) -> tuple[float, float]:
    sc = scenarios(B, duration)
    steps = B * int(round(duration * sc[0].camera.rate))
    t0 = time.perf_counter()
    simulate_group(sc)
    return steps / (time.perf_counter() - t0), steps


def bench_single_loop(n_runs: int, duration: float) -> float:
    sc = scenarios(n_runs, duration)
    steps = n_runs * int(round(duration * sc[0].camera.rate))
    t0 = time.perf_counter()
    for s in sc:
        run_scenario(s)
    return steps / (time.perf_counter() - t0)


def bench_sweep(n: int, duration: float, workers: int) -> float:
    spec = load_sweep({"base": {"duration": duration}, "seeds": n})
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run_sweep(spec, Path(d) / "s", workers=workers, progress=False, chunk_size=1000)
        return time.perf_counter() - t0


def profile_batch(B: int, duration: float, top: int = 12) -> list[tuple[str, float]]:
    """Where a lockstep batch spends its time: cumulative seconds of the project's functions."""
    import cProfile
    import pstats

    sc = scenarios(B, duration)
    prof = cProfile.Profile()
    prof.enable()
    simulate_group(sc)
    prof.disable()
    stats = pstats.Stats(prof).stats
    rows = []
    for (file, line, name), (_, _, _, cum, _) in stats.items():
        if "/snpd/" in file:
            rows.append((f"{file.split('/snpd/', 1)[1]}:{name}", cum))
    rows.sort(key=lambda r: -r[1])
    return rows[:top]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs (for a smoke test)")
    args = ap.parse_args()
    dur = 2.0 if args.quick else 10.0
    info = basic_info()
    us = bench_controller(2000 if args.quick else 20000)
    print(f"controller step: {us:.1f} us", flush=True)
    single = bench_single_loop(3 if args.quick else 20, dur)
    print(f"single-run simulator, looped: {single:,.0f} steps/s", flush=True)
    rows = []
    for B in (1, 100, 10_000):
        rate, steps = bench_batch(B, dur if B < 10_000 else dur / 2)
        rows.append((B, rate, rate / single))
        print(f"batch B={B}: {rate:,.0f} steps/s ({rate / single:.1f}x the looped single run)", flush=True)
    n_sweep = 1000 if args.quick else 10_000
    sweep_s = bench_sweep(n_sweep, 50.0, 2)
    sweep_rate = n_sweep * 1500 / sweep_s
    print(f"sweep of {n_sweep} runs x 50 s on 2 workers: {sweep_s:.1f} s ({sweep_rate:,.0f} steps/s)", flush=True)

    prof = profile_batch(10_000, 2.0 if args.quick else 4.0)
    lines = [
        "## Controller and simulators (`benchmarks/core.py`)",
        "",
        f"Machine: {info['CPU']}, {info['cores']} cores; Python {info['Python']}, numpy {info['numpy']}; "
        f"{info['platform']}. Measured {time.strftime('%Y-%m-%d')}{' (quick mode)' if args.quick else ''}.",
        "",
        "| what | result |",
        "|---|---|",
        f"| controller step (two neurons + kinematics + saturation, one follower) | {us:.1f} µs |",
        f"| single-run simulator looped over runs ({dur:g} s runs) | {single:,.0f} control steps/s |",
    ]
    for B, rate, ratio in rows:
        lines.append(f"| lockstep batch, B = {B:,} | {rate:,.0f} control steps/s ({ratio:.1f}× the looped single run) |")
    lines += [
        f"| sweep of {n_sweep:,} runs × 50 s, 2 local workers, end to end | {sweep_s:.1f} s ({sweep_rate:,.0f} control steps/s) |",
        "",
        "A control step is one camera frame of one run: camera model, leader path, two SNPD updates,",
        "eq (4), saturation, and the exact integration of both robots. The batch is the same code on arrays;",
        "the looped single run is the same code with a batch of one, paying numpy's per-call overhead per run.",
        "",
        "The issue's target of 10 million control steps per second at B = 10,000 is **not reached**: that",
        "is 1 ms per lockstep step for 10,000 runs, while one step is some 200 numpy operations on",
        "arrays of 10,000 elements (5-20 µs each), plus the per-run random streams of the camera model.",
        "Reaching it would take a compiled kernel of the fused step (numba or C; roughly 30 ns per",
        "run-step of arithmetic) — a second implementation of the math that this project has so far",
        "avoided. Where the time goes (cProfile, B = 10,000, cumulative seconds including the",
        "profiler's overhead):",
        "",
        "| function | cumulative s |",
        "|---|---|",
    ] + [f"| `{name}` | {cum:.2f} |" for name, cum in prof] + [""]
    out = ROOT / "docs" / "benchmarks_core.md"
    out.write_text("\n".join(lines))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
