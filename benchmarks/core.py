"""Benchmarks of the controller and the simulators, measured side by side in one run.

    PYTHONPATH=src python benchmarks/core.py [--quick]

1. controller step: one FormationController step (two neurons + kinematics, one follower), in
   microseconds;
2. batch throughput: control steps per second, camera model and both robots' simulation included,
   of the lockstep batch at B = 1, 100 and 10,000 runs, with the numpy engine and the compiled one,
   against looping the single-run simulator over the same runs; the compiled engine end to end
   (from Scenario objects: grouping, per-run arrays, simulation) and its simulation alone;
3. the compiled engine's one-time cost: compiling its kernels (empty cache) and loading them;
4. a 10,000-run, 50 s sweep end to end (`snpd sweep` machinery) on each engine;
5. the same size of sweep through the command (`python -m snpd.cli sweep`, a new process: imports,
   expansion, runs, metrics, tables and figures) against its simulation time (the compiled kernel's
   calls, timed inside that process), and the time of each of its phases, timed in the same runs;
   and, alternating with those runs, the kernel timed alone (the same command with its chunks run
   one after another in its thread, nothing beside the kernel: the command itself overlaps them).

Each figure is the best of several repeats (the median is shown beside it): the machine is shared
and the best repeat is the one least disturbed. Writes docs/benchmarks_core.md.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import math
import os
import pstats
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from snpd.experiments.batch import simulate_group  # noqa: E402
from snpd.experiments.config import scenario_from_dict  # noqa: E402
from snpd.experiments.build import run_scenario  # noqa: E402
from snpd.control.formation import FormationController  # noqa: E402
from snpd.sim import compiled  # noqa: E402
from snpd.experiments.sweep import load_sweep, run_sweep  # noqa: E402

sys.path.insert(0, str(ROOT / "benchmarks"))
from machine import basic_info, write_page  # noqa: E402


def timed(fn, repeats: int) -> tuple[float, float]:
    """(best, median) wall seconds of ``repeats`` calls."""
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts), float(np.median(ts))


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


# the twin's robot before it was the firmware's (rounded commands, v and w limited on their own)
OLDER_ROBOT = {"command_quantization": "round", "wheel_limit": None, "v_max": 0.26, "w_max": 1.82}


def scenarios(n: int, duration: float, robot: dict | None = None) -> list:
    base = scenario_from_dict({"duration": duration, **({"robot": robot} if robot else {})})
    return [replace(base, seed=i) for i in range(n)]


def steps_of(sc) -> int:
    return len(sc) * int(round(sc[0].duration * sc[0].camera.rate))


def bench_single_loop(n_runs: int, duration: float) -> float:
    sc = scenarios(n_runs, duration)
    t0 = time.perf_counter()
    for s in sc:
        run_scenario(s)
    return steps_of(sc) / (time.perf_counter() - t0)


def simulation_only(sc):
    """A call of the compiled simulation on the group's prepared inputs (what simulate_group builds)."""
    captured = {}
    real = compiled.simulate_compiled

    def capture(*args, **kwargs):
        captured["call"] = (args, kwargs)
        return real(*args, **kwargs)

    compiled.simulate_compiled = capture
    try:
        simulate_group(sc, engine="compiled")
    finally:
        compiled.simulate_compiled = real
    args, kwargs = captured["call"]
    camera = args[3]

    def run():
        # a fresh controller state and camera per call, as the engine expects (cheap next to the run)
        for n in (args[2].neuron_x, args[2].neuron_y):
            n.reset()
        camera._k = 0
        real(*args, **kwargs)
    return run


def bench_batch(B: int, duration: float, repeats: int) -> dict[str, tuple[float, float]]:
    sc = scenarios(B, duration)
    n = steps_of(sc)
    out = {}
    for engine in ("numpy", "compiled"):
        best, med = timed(lambda: simulate_group(sc, engine=engine), repeats if engine == "compiled" or B < 10_000 else 1)
        out[engine] = (n / best, n / med)
    best, med = timed(simulation_only(sc), 2 * repeats - 1)
    out["compiled_sim"] = (n / best, n / med)
    return out


def bench_firmware(B: int, duration: float, repeats: int) -> dict[str, float]:
    """The compiled simulation's best steps/s with the firmware robot (the default) and the older
    robot, their repeats alternating so that both see the same load."""
    groups = {"firmware": scenarios(B, duration), "older": scenarios(B, duration, OLDER_ROBOT)}
    runs = {k: simulation_only(sc) for k, sc in groups.items()}
    n = steps_of(groups["firmware"])
    best = {k: math.inf for k in runs}
    for _ in range(repeats):
        for k, run in runs.items():
            t0 = time.perf_counter()
            run()
            best[k] = min(best[k], time.perf_counter() - t0)
    return {k: n / t for k, t in best.items()}


def bench_compile() -> tuple[float, float]:
    """Seconds to compile the kernels into an empty cache, and to load them in a new process (median of 3)."""
    code = ("import time; t0 = time.perf_counter(); from dataclasses import replace; "
            "from snpd.experiments.config import scenario_from_dict; from snpd.experiments.batch import simulate_group; "
            "simulate_group([replace(scenario_from_dict({'duration': 1.0}), seed=i) for i in range(2)], engine='compiled'); "
            "print(time.perf_counter() - t0)")
    with tempfile.TemporaryDirectory() as d:
        env = {**os.environ, "SNPD_CACHE_DIR": d, "PYTHONPATH": str(ROOT / "src")}
        cold = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout)
        warm = float(np.median([float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                                     check=True).stdout) for _ in range(3)]))
    return cold, warm


def bench_sweep(n: int, duration: float, engine: str) -> float:
    spec = load_sweep({"base": {"duration": duration}, "seeds": n})
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        run_sweep(spec, Path(d) / "s", workers=2, progress=False, engine=engine)
        return time.perf_counter() - t0


# `snpd sweep` in a new process, the compiled kernel's calls and the command's phases timed inside it:
# the command's wall time, its simulation time and where the rest goes come from the same run
_TIMED_CLI = """
import json, os, runpy, sys, time
started = time.perf_counter()
from snpd.sim import compiled
from snpd.experiments import batch, sweep
from snpd.report import sweep_figures, tables
spent = {}
if os.environ.get("SNPD_BENCH_SERIAL"):  # the chunks one after another in the command's thread: the kernel alone
    def serial(tasks, workers, write):
        compiled.set_threads(workers)
        for ids, args in tasks:
            write(ids, sweep.run_chunk(*args))
    sweep._pipelined = serial
def timed(owner, name, phase):
    fn = getattr(owner, name)
    def wrapper(*args, **kwargs):
        spent.setdefault(phase + ' from', time.perf_counter() - started)
        t0, c0 = time.perf_counter(), time.process_time()
        try:
            return fn(*args, **kwargs)
        finally:
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            spent[phase] = spent.get(phase, 0.0) + wall
            # the process's CPU time meanwhile: the kernel's own where nothing runs beside it (serial)
            spent[phase + ' cpu'] = spent.get(phase + ' cpu', 0.0) + cpu
            spent[phase + ' to'] = time.perf_counter() - started  # the end of its last call
    setattr(owner, name, wrapper)
for owner, name, phase in ((compiled, '_kernel', 'kernel'), (compiled, 'simulate_compiled', 'simulation'),
                           (batch, 'build_run', 'build'), (batch, 'summaries_of', 'metrics'), (sweep, 'finish_chunk', 'finish'),
                           (sweep, 'expand', 'expand'), (sweep, 'run_sweep', 'runs'),
                           (tables, 'read_results', 'tables'), (tables, 'aggregate', 'tables'),
                           (tables, 'write_aggregate', 'tables'), (sweep_figures.FigureProcess, 'plot', 'figures')):
    timed(owner, name, phase)
sys.argv = ["snpd", *sys.argv[1:]]
try:
    runpy.run_module("snpd.cli", run_name="__main__")
finally:
    spent['script'] = time.perf_counter() - started
    import resource  # CPU seconds of this process and of its figure processes (ended and waited for by now)
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    spent['cpu own'], spent['cpu figures'] = own.ru_utime + own.ru_stime, children.ru_utime + children.ru_stime
    print("phases=" + json.dumps(spent), file=sys.stderr)
"""

def before_kernel(p: dict[str, float]) -> float:
    """Repeat ``p``'s wall time before its kernel's first call: nothing of the simulation can run yet."""
    return p["wall"] - p["script"] + p["kernel from"]


def after_kernel(p: dict[str, float]) -> float:
    """Repeat ``p``'s wall time after its kernel's last call: what needs every run's results."""
    return p["script"] - p["kernel to"]


def imports_wall(p: dict[str, float]) -> float:
    """Repeat ``p``'s interpreter, imports and sweep file (the first of :data:`PHASES`)."""
    return p["wall"] - p["script"] + p["expand from"]


# what each phase of the sweep command is, from the timers above (seconds; "wall" the parent's). The
# chunks run in a thread of their own (set-up, then kernel), one after another, while the command's
# thread computes the chunk before's metrics and writes its rows: the phases below add up to the wall
# time; OVERLAPPED is the command's thread's work during the simulation, not in the sum
PHASES = (
    ("interpreter, imports and the sweep file", imports_wall),
    ("expanding the runs (each validated)", lambda p: p["expand"]),
    ("the simulation (compiled kernel, both cores)", lambda p: p["kernel"]),
    ("the batches' set-up (per-run arrays, random streams, leader path; each before its chunk's kernel)",
     lambda p: p["build"] + p["simulation"] - p["kernel"]),
    ("the rest of the runs' time (checks; the last chunk's metrics and rows; waits between the threads)",
     lambda p: p["runs"] - p["build"] - p["simulation"]),
    ("reading results.csv back, aggregating, summary.csv", lambda p: p["tables"]),
    ("waiting for the figures (drawn in a process started before the runs)", lambda p: p["figures"]),
)
OVERLAPPED = ("the runs' metrics, computed in the command's thread while the next chunk runs", lambda p: p["finish"])


def bench_sweep_cli(seeds: int, duration: float, repeats: int) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
    """The phases (:data:`PHASES`; ``wall`` and ``kernel`` seconds among them) of ``snpd sweep``
    (compiled engine, 2 threads, --quiet) of a 10 x 5 grid (lambda x camera latency) x ``seeds``
    seeds, each in a new process (the kernels cached); and, alternating with them, of the same
    command with its chunks run one after another in its own thread (nothing beside the kernel)."""
    spec = ("base: {duration: %r}\ngrid:\n  controller.neuron.lam: [0, 0.0002, 0.0005, 0.001, 0.002, 0.005, 0.01, 0.02, "
            "0.05, 0.1]\n  camera.latency_frames: [1, 2, 3, 4, 5]\nseeds: %d\n" % (duration, seeds))
    out: tuple[list[dict[str, float]], list[dict[str, float]]] = ([], [])
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "sweep.yaml").write_text(spec)
        for i in range(repeats):
            for serial in (False, True):
                env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), **({"SNPD_BENCH_SERIAL": "1"} if serial else {})}
                cmd = [sys.executable, "-c", _TIMED_CLI, "sweep", "--config", str(Path(d) / "sweep.yaml"),
                       "--out", str(Path(d) / f"out{i}{'s' if serial else ''}"), "--engine", "compiled", "--workers", "2",
                       "--quiet"]
                t0 = time.perf_counter()
                done = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
                phases = json.loads(done.stderr.rsplit("phases=", 1)[1].splitlines()[0])
                out[serial].append({**phases, "wall": time.perf_counter() - t0})
    return out


CORES = os.cpu_count() or 1
TARGET = 1.5  # the sweep command's wall time over its simulation's


def cpu_bound(p: dict[str, float]) -> float:
    """The least wall time of a sweep command's repeat ``p`` (all its processes' CPU time on every
    core of the machine at once), in its kernel's wall times."""
    return (p["cpu own"] + p["cpu figures"]) / CORES / p["kernel"]


def allowed_beside(p: dict[str, float]) -> float:
    """The CPU time beside the kernel that the target allows repeat ``p`` (on every core)."""
    return TARGET * CORES * p["kernel"] - p["kernel cpu"]


def bound_verdict(repeats: Sequence[dict[str, float]], p: dict[str, float]) -> str:
    """What the CPU-time bound says of the target: by its median over ``repeats`` (a disturbed
    repeat's slow kernel lowers its own bound), in the numbers of the least disturbed repeat ``p``."""
    bound = float(np.median([cpu_bound(r) for r in repeats]))
    if bound <= TARGET:
        return (f"The bound (median {bound:.2f}) is within the target of {TARGET:g}: what is left is overlap, the parts "
                "that wait on each other (imports before the runs, the figures after them).")
    beside, allowed = p["cpu own"] + p["cpu figures"] - p["kernel cpu"], allowed_beside(p)
    return (f"The target of {TARGET:g} is below this bound (median {bound:.2f}): no overlap of the command's parts reaches "
            f"it on {CORES} cores. In the least disturbed repeat it needs the CPU time beside the kernel cut from "
            f"{beside:.2f} s to at most {allowed:.2f} s ({100 * (1 - allowed / beside):.0f} % less) and then perfectly "
            "overlapped, though the imports come before the runs and the figures after them.")


def with_range(of: Callable[[dict[str, float]], float], p: dict[str, float], repeats: Sequence[dict[str, float]]) -> str:
    """``of(p)`` and, in brackets, its least and most over ``repeats`` (seconds, 2 decimals)."""
    values = [of(r) for r in repeats]
    return f"{of(p):.2f} ({min(values):.2f}-{max(values):.2f})"


def ends_verdict(repeats: Sequence[dict[str, float]], loading: float) -> str:
    """What the parts before and after the kernel leave of the target, by their medians over
    ``repeats``; ``loading``: a new interpreter's seconds to import snpd and load its kernels."""
    kernel = float(np.median([r["kernel"] for r in repeats]))
    ends = float(np.median([(before_kernel(r) + after_kernel(r)) / r["kernel"] for r in repeats]))
    fixed = (loading + float(np.median([r["expand"] + r["figures"] for r in repeats]))) / kernel
    left = TARGET - 1
    said = (f"Before and after the kernel the command takes {ends:.2f}× its wall time (median); the target leaves "
            f"{left:g}×. Loading the compiled engine in a new interpreter, checking every run before any starts, "
            f"and drawing the figures alone take {fixed:.2f}× (medians)")
    if fixed < left:
        return (said + f", so the rest ({left - fixed:.2f}× the kernel, {(left - fixed) * kernel:.2f} s) would have to hold "
                "the command's other imports, the first chunk's set-up, the last chunk's metrics and the tables; "
                "and the CPU bound above still has to be met.")
    return (said + f": {'more than' if fixed > left else 'as much as'} the target leaves. The rest of the command "
            "before and after the kernel (the other imports, the first chunk's set-up, the last chunk's metrics, "
            f"the tables; {max(ends - fixed, 0.0):.2f}× the kernel) would have to take no time at all, and the CPU "
            "bound above still be met.")


def profile_compiled(B: int, duration: float, top: int = 10) -> list[tuple[str, float]]:
    """Where the compiled engine's end-to-end time goes (cProfile, tottime of the heaviest functions)."""
    sc = scenarios(B, duration)
    simulate_group(sc[:2], engine="compiled")
    prof = cProfile.Profile()
    prof.enable()
    simulate_group(sc, engine="compiled")
    prof.disable()
    rows = [(f"{file.split('/snpd/', 1)[-1] if '/snpd/' in file else Path(file).name}:{name}", tt)
            for (file, line, name), (_, _, tt, _, _) in pstats.Stats(prof).stats.items()]
    rows.sort(key=lambda r: -r[1])
    return rows[:top]


def _fifty(r: dict[str, tuple[float, float]], single: float) -> str:
    """Which engines reach 50x the looped single run (end to end, best repeat)."""
    met = [e for e in ("numpy", "compiled") if r[e][0] >= 50 * single]
    return {2: "met by both engines", 0: "**not met** by either engine"}.get(len(met), f"met by the {''.join(met)} engine only")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true", help="shorter runs (for a smoke test)")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks_core.md"))
    args = ap.parse_args()
    q = args.quick
    info = basic_info()
    compiled.set_threads(os.cpu_count() or 1)
    load0 = os.getloadavg()[0]
    us = bench_controller(2000 if q else 20000)
    print(f"controller step: {us:.1f} us", flush=True)
    cold, warm = bench_compile()
    print(f"compiled engine: compile {cold:.1f} s (empty cache), load {warm:.2f} s (cached)", flush=True)
    single = bench_single_loop(3 if q else 20, 2.0 if q else 10.0)
    print(f"single-run simulator, looped: {single:,.0f} steps/s", flush=True)
    simulate_group(scenarios(2, 1.0), engine="compiled")  # load the kernels (their cost is reported above)
    rows = []
    for B, dur in ((1, 10.0), (100, 10.0), (10_000, 5.0 if q else 50.0)):
        r = bench_batch(B, dur, 2 if q else 5)
        rows.append((B, dur, r))
        print(f"B={B}: numpy {r['numpy'][0]:,.0f}, compiled {r['compiled'][0]:,.0f} end to end, "
              f"{r['compiled_sim'][0]:,.0f} simulation only (steps/s, best)", flush=True)
    fw = bench_firmware(1000 if q else 10_000, 5.0 if q else 50.0, 2 if q else 5)
    print(f"firmware robot {fw['firmware']:,.0f}, older robot {fw['older']:,.0f} steps/s (compiled simulation, best)", flush=True)
    n_sweep = 1000 if q else 10_000
    sweeps = {e: bench_sweep(n_sweep, 50.0, e) for e in ("compiled", "numpy")}
    print(f"sweep of {n_sweep} runs x 50 s: " + ", ".join(f"{e} {t:.1f} s" for e, t in sweeps.items()), flush=True)
    phases, serial = bench_sweep_cli(20 if q else 200, 50.0, 1 if q else 5)
    cli = [(p["wall"], p["kernel"]) for p in phases]
    ratios = [w / k for w, k in cli]
    cli_best = min(range(len(cli)), key=lambda i: ratios[i])
    # against the kernel alone: the work beside it in the command's thread slows it somewhat
    alone = [p["wall"] / s["kernel"] for p, s in zip(phases, serial)]

    floor_of = min(serial, key=lambda p: p["kernel"])  # the least disturbed repeat: its kernel the fastest
    print(f"snpd sweep of {n_sweep} runs x 50 s: " + ", ".join(f"{w:.1f} s wall, {k:.1f} s kernel" for w, k in cli), flush=True)
    prof_B, prof_s = (1000, 5.0) if q else (10_000, 50.0)
    prof = profile_compiled(prof_B, prof_s)
    us_end, load1 = bench_controller(2000 if q else 20000), os.getloadavg()[0]  # how busy the machine was

    big = rows[-1][2]
    best, median = big["compiled_sim"]
    threads = compiled.numba.get_num_threads()
    if median >= 10e6:
        verdict = f"**met** by the compiled engine's simulation ({best / 1e6:.1f} M best, {median / 1e6:.1f} M median)"
    elif best >= 10e6:
        verdict = (f"**at the edge**: reached by the compiled engine's simulation in its best repeat "
                   f"({best / 1e6:.1f} M) but not in the median ({median / 1e6:.1f} M)")
    else:
        verdict = f"**not met** by the compiled engine's simulation ({best / 1e6:.1f} M best, {median / 1e6:.1f} M median)"
    lines = [
        "## Controller and simulators (`benchmarks/core.py`)",
        "",
        f"Machine: {info['CPU']}, {info['cores']} cores; Python {info['Python']}, numpy {info['numpy']}, "
        f"numba {compiled.numba.__version__} ({compiled.numba.get_num_threads()} threads); {info['platform']}. "
        f"Measured {time.strftime('%Y-%m-%d')}{' (quick mode)' if q else ''}.",
        "",
        "A control step is one camera frame of one run: camera model (noise, latency, drops), leader path,",
        "two SNPD updates, eq (4), saturation, the exact integration of both robots, and the run's metrics.",
        "Best of 5 repeats (9 for the simulation alone), median in brackets (steps per second). The machine",
        f"is shared and its speed drifts: the controller step took {us:.0f} µs at the start of this run and",
        f"{us_end:.0f} µs at its end (load average {load0:.2f} and {load1:.2f}).",
        "",
        "| what | result |",
        "|---|---|",
        f"| controller step (two neurons + kinematics + saturation, one follower) | {us:.1f} µs |",
        f"| single-run simulator looped over runs (10 s runs) | {single:,.0f} control steps/s |",
    ]
    lines += ["", "| runs B (run length) | numpy engine | compiled, end to end | compiled, simulation only | "
              "compiled ÷ numpy | compiled ÷ looped single run |", "|---|---|---|---|---|---|"]
    for B, dur, r in rows:
        lines.append(
            f"| {B:,} ({dur:g} s) | {r['numpy'][0]:,.0f} ({r['numpy'][1]:,.0f}) | {r['compiled'][0]:,.0f} ({r['compiled'][1]:,.0f}) "
            f"| {r['compiled_sim'][0]:,.0f} ({r['compiled_sim'][1]:,.0f}) | {r['compiled'][0] / r['numpy'][0]:.1f}× "
            f"| {r['compiled'][0] / single:,.0f}× |")
    lines += [
        "",
        f"The target, 10 million control steps per second at B = 10,000, is {verdict}; end to end from "
        f"10,000 Scenario objects (grouping, per-run arrays and keys, the leader's path) it is "
        f"{big['compiled'][0] / 1e6:.1f} M. The target of 50× the looped single run is "
        f"{_fifty(big, single)} at B = 10,000.",
        "",
        "The robot as its firmware drives it (the default: commands truncated in double, each wheel's goal",
        "in the firmware's float arithmetic and whole Dynamixel units) against the twin's older robot (rounded",
        "commands, v and ω clipped), compiled simulation at B = 10,000 × 50 s, best of 5 alternating repeats:",
        f"{fw['firmware']:,.0f} against {fw['older']:,.0f} steps/s, {fw['firmware'] / fw['older']:.2f}× the older robot's speed.",
        "",
        f"Where a compiled control step's time goes: {threads * 1e9 / best:.0f} ns of one core per run and step in "
        f"this run's best repeat at B = 10,000 ({threads * 1e9 / median:.0f} ns in the median one; {threads} threads). "
        "Most of it is transcendental functions called one at a time: six sine-cosine pairs per follower and step (the",
        "controller's eq 1 and eq 2-4 angles, the true offset point for the metrics, three quadrature nodes",
        "of the robot), six normals (a rational function, a logarithm in 5 % of them) and some 17 divisions;",
        "the camera noise and the robots' integration are the largest parts, the metrics a small one (found",
        "once by removing one part at a time from the kernel; that is not repeated here). More would need",
        "the runs vectorized across SIMD lanes with a vector math library (numba's LLVM from PyPI has no",
        "SVML), i.e. a kernel in C or C++ with its own build; or fewer evaluations of the same math (the",
        "heading's sine and cosine by angle addition), which would change results at the last bit and so",
        "every published figure.",
        "",
        "| one-time cost of the compiled engine | |",
        "|---|---|",
        f"| compiling its kernels (empty cache, in a new process, incl. imports) | {cold:.1f} s |",
        f"| loading them from the cache (`~/.cache/snpd`, new process, incl. imports; median of 3) | {warm:.2f} s |",
        "",
        f"| sweep of {n_sweep:,} runs × 50 s, end to end (`run_sweep`: runs, metrics, results.csv) | |",
        "|---|---|",
        f"| compiled engine, 2 threads in one process | {sweeps['compiled']:.1f} s |",
        f"| numpy engine, 2 worker processes | {sweeps['numpy']:.1f} s |",
        "",
        f"The sweep command (snpd sweep) of {n_sweep:,} runs × 50 s through the command line (the compiled engine, 2 workers,",
        "--quiet; a 10 × 5 grid of lambda and camera latency; each repeat a new process, the kernels",
        "cached): the wall time of the whole command against its simulation time, the compiled kernel's calls",
        f"timed inside the same process. Best ratio of {len(cli)} repeat(s); every repeat (wall / kernel): "
        + ", ".join(f"{w:.1f} s / {k:.1f} s" for w, k in cli) + ". The command computes and writes each chunk's "
        "results while the next chunk's kernel runs, which slows the kernel; so the kernel is also timed alone, "
        "in the same command with that work done after each chunk (benchmark-only), its repeats alternating with "
        "these:",
        "",
        "| the sweep command end to end | |",
        "|---|---|",
        f"| wall time of the command | {cli[cli_best][0]:.1f} s |",
        f"| its simulation time (compiled kernel) | {cli[cli_best][1]:.1f} s |",
        f"| ratio (target ≤ {TARGET:g}) | {ratios[cli_best]:.2f} (median {float(np.median(ratios)):.2f}) |",
        f"| the same command with its chunks run one after another in its thread (alternating repeats): wall, kernel "
        f"| {min(p['wall'] for p in serial):.1f} s, {min(p['kernel'] for p in serial):.1f} s |",
        f"| ratio of the wall time to that kernel alone (each repeat to the one after it) | {min(alone):.2f} "
        f"(median {float(np.median(alone)):.2f}) |",
        "",
        "What the command's processes spend in CPU time, in the repeats with the chunks one after another (there",
        "the process's CPU time during the kernel's calls is the kernel's own). The machine's "
        f"{CORES} cores give at most {CORES} CPU",
        f"seconds a second, so the whole command's CPU time over {CORES} is the least wall time any overlap of its",
        "parts could reach:",
        "",
        "| CPU time of the sweep command (the repeat whose kernel ran fastest, the least disturbed; the range over the repeats) | s |",
        "|---|---|",
        f"| the kernel (on both cores; its wall time {floor_of['kernel']:.2f} s) | "
        f"{with_range(lambda p: p['kernel cpu'], floor_of, serial)} |",
        f"| the command's process besides (imports, numba's loading, expansion, set-up, metrics, rows, tables) "
        f"| {with_range(lambda p: p['cpu own'] - p['kernel cpu'], floor_of, serial)} |",
        f"| the figures' processes (matplotlib's import and warm-up, five figures) | "
        f"{with_range(lambda p: p['cpu figures'], floor_of, serial)} |",
        f"| all of it over {CORES} cores: the least wall time | {cpu_bound(floor_of) * floor_of['kernel']:.2f} |",
        f"| that least wall time ÷ the kernel's wall time | {cpu_bound(floor_of):.2f} "
        f"(median {float(np.median([cpu_bound(p) for p in serial])):.2f}, range {min(cpu_bound(p) for p in serial):.2f}-"
        f"{max(cpu_bound(p) for p in serial):.2f}) |",
        f"| CPU time beside the kernel that a ratio of {TARGET:g} allows ({TARGET:g} × {CORES} × the kernel's wall − its CPU) | "
        f"{allowed_beside(floor_of):.2f} |",
        "",
        bound_verdict(serial, floor_of),
        "",
        "What cannot overlap the simulation, in the same repeats: before the kernel's first call the runs "
        "cannot start, and after its last the tables and figures need every run's results. The target "
        f"leaves them {TARGET - 1:g} × the kernel's wall time together. The compiled engine has to be loaded and "
        "every run checked (invalid input is refused before anything runs) before the first call, and the "
        "figures drawn after the last:",
        "",
        "| before and after the simulation (the least disturbed repeat; the range over the repeats) | s |",
        "|---|---|",
        "| before the kernel's first call (interpreter, imports, sweep file, expansion, the first chunk's set-up) "
        f"| {with_range(before_kernel, floor_of, serial)} |",
        f"| of it the interpreter, imports and sweep file | {with_range(imports_wall, floor_of, serial)} |",
        f"| of it checking every run (expansion) | {with_range(lambda p: p['expand'], floor_of, serial)} |",
        f"| a new interpreter importing snpd and loading its kernels from the cache (above) | {warm:.2f} |",
        "| after the kernel's last call (the last chunk's metrics and rows, the tables, the figures) "
        f"| {with_range(after_kernel, floor_of, serial)} |",
        f"| of it waiting for the figures (drawn on both cores) | {with_range(lambda p: p['figures'], floor_of, serial)} |",
        f"| before and after together ÷ the kernel's wall time | "
        f"{(before_kernel(floor_of) + after_kernel(floor_of)) / floor_of['kernel']:.2f} |",
        f"| that loading, the expansion and the figures ÷ the kernel's wall time | "
        f"{(warm + floor_of['expand'] + floor_of['figures']) / floor_of['kernel']:.2f} |",
        "",
        ends_verdict(serial, warm),
        "",
        f"Where that command's time goes, phase by phase (timed inside each repeat's process; the best repeat, "
        f"and the least and most over the {len(cli)} repeats). The chunks of runs are simulated one after "
        "another in a thread of their own, each chunk's set-up and then its kernel on both cores; meanwhile "
        "the command's thread computes the metrics of the chunk before and appends its rows to results.csv "
        "(the kernel releases the interpreter), so that work is not a phase of its own but slows the kernel "
        "somewhat (its time below is measured with it). The collector's passes leave out the objects alive "
        "through the command. The figures' process imports matplotlib and warms it up while the runs go, "
        "and draws the five figures with a helper of its own on both cores:",
        "",
        "| phase | best repeat, s | range, s |",
        "|---|---|---|",
    ] + [f"| {name} | {of(phases[cli_best]):.2f} | {min(of(p) for p in phases):.2f}-{max(of(p) for p in phases):.2f} |"
         for name, of in PHASES] + [
        f"| the rest (printing the table, ending the figures' process) | "
        f"{phases[cli_best]['wall'] - sum(of(phases[cli_best]) for _, of in PHASES):.2f} | |",
        f"| (overlapped with the simulation, not in the sum: {OVERLAPPED[0]}) | {OVERLAPPED[1](phases[cli_best]):.2f} "
        f"| {min(OVERLAPPED[1](p) for p in phases):.2f}-{max(OVERLAPPED[1](p) for p in phases):.2f} |",
        "",
        f"Where the compiled engine's end-to-end time goes (cProfile, B = {prof_B:,} × {prof_s:g} s, own time of the",
        "heaviest functions; `_kernel` is the compiled simulation on both cores):",
        "",
        "| function | own s |",
        "|---|---|",
    ] + [f"| `{name}` | {tt:.2f} |" for name, tt in prof] + [""]
    write_page(args.out, "\n".join(lines))  # only now that everything was measured
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
