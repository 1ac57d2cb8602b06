"""Issue 14's experiments: where is the consensus controller better than leader-follower, and where not?

Runs the sweep files of ``examples/consensus/`` named in :data:`EXPERIMENTS` (each experiment: its
consensus file and its leader-follower file, the same scenarios otherwise) on the numpy engine, 20
seeds a point, and writes ``docs/consensus_experiments.md`` (``--markdown``) and its figures
(``--figures``), every number from the runs:

1. *convergence*: RMS error of the last 10 s, settling time, saturated share and closest approach
   on three formations, two paths, at the measured camera noise and four times it;
2. *string*: each follower's error along a line of robots (the README's chain of three, a line of five);
3. *stuck*: follower 3 of the line of five stops at 30 s: the healthy robots' error, and how close
   the others come to the stuck one;
4. *lambda*: the README's lambda sweep under consensus beside leader-follower;
5. *delay*: failed runs and RMS error against the delay on every link (0-0.3 s) per graph, with the
   consensus defaults and unnormalized at 1 frame of camera latency; the mode the failed runs
   oscillate in; lost messages on the ring.

The runs are those of ``snpd sweep --config FILE --engine numpy`` (the sweep's expansion, the
lockstep groups of :func:`snpd.experiments.batch.run_batch` and its summaries), but the tables need
what a sweep's ``results.csv`` does not hold (every follower's metrics, the settling time, each
robot's distance to the stuck one, the errors in the graph's modes), so each group is simulated
here with its time series and each file's per-run numbers are kept in ``--out/NAME.json``; a file
there for the same sweep is read again, not rerun. An experiment is one entry of
:data:`EXPERIMENTS`: its files, its section function and its figure function.

Per point: medians over the seeds with their 95 % distribution-free interval (order statistics,
:func:`consensus_defaults.median_interval`: with 20 seeds the 6th and 15th smallest); a time that
never came (a formation that never settles) counts as +inf, so a median is "never" when half or
more of the runs never settle.

    PYTHONPATH=src python scripts/consensus_experiments.py --out runs/consensus_experiments \\
        --markdown docs/consensus_experiments.md --figures docs/figures/consensus   # the published page
    PYTHONPATH=src python scripts/consensus_experiments.py --out /tmp/cx --quick     # a small grid, 2 seeds
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))  # the package of this tree, whatever PYTHONPATH says
sys.path.insert(0, str(ROOT / "scripts"))  # the sibling scripts' helpers, when loaded from elsewhere (the tests)
from consensus_defaults import REASONS, median_interval  # noqa: E402
from sensitivity import check_names, check_quick_look  # noqa: E402

SWEEPS = ROOT / "examples" / "consensus"
WINDOW = "last_10s"
MAX_CHUNK = 100  # runs simulated at once: 100 full time series of the line of five are ~0.3 GB
# TurtleBot3 Waffle Pi, 281 mm x 306 mm (L x W; ROBOTIS e-Manual, TurtleBot3 > Features >
# Specifications, https://emanual.robotis.com/docs/en/platform/turtlebot3/features/): the disc of
# the footprint's shorter side. Two robots whose poses are closer than that overlap whatever their
# headings (taking the pose as the footprint's centre); the full width, 0.306 m, would call the
# 0.3 m column's own spacing a collision.
COLLISION_M = 0.281
# --quick: 2 seeds, 20 s runs, and each grid axis cut to these values' positions (other axes whole)
QUICK_SEEDS, QUICK_DURATION = 2, 20.0
QUICK_AXES = {"route": [0], "string": [0], "controller.neuron.lam": [0, 3], "consensus.link_delay": [0, 3]}
CURVE_STEP_S = 0.5  # the stuck experiment's error curves, kept at this step for its figure
MODE_FILES = ("delay", "delay_unnormalized", "delay_loss")  # experiment 5: their runs keep the errors' graph modes


class Experiment(NamedTuple):
    title: str
    files: tuple[str, ...]  # sweep files of examples/consensus/ (without .yaml)
    section: Callable[[dict[str, list[dict[str, Any]]]], list[str]]  # the page's section from the files' runs
    figure: Callable[[dict[str, list[dict[str, Any]]], Path], None]  # its figure, written to the path
    caption: str


# -- running -------------------------------------------------------------------------------------

def spec_of(name: str, duration: float | None = None, seeds: int | None = None, quick: bool = False) -> dict[str, Any]:
    """The sweep file ``name`` as run: cut to ``duration`` s (every run, a stuck robot stopping at half
    of it), ``seeds`` seeds, and with ``quick`` the grid axes of :data:`QUICK_AXES` cut."""
    data = yaml.safe_load((SWEEPS / f"{name}.yaml").read_text())
    if quick:
        duration = QUICK_DURATION if duration is None else duration
        seeds = QUICK_SEEDS if seeds is None else seeds
        grid = dict(data["grid"])
        for axis, keep in QUICK_AXES.items():
            if axis in grid:
                value = grid[axis]
                grid[axis] = {k: [v[i] for i in keep] for k, v in value.items()} if isinstance(value, dict) \
                    else [value[i] for i in keep]
        data["grid"] = grid
    if duration is not None:
        base = {**data.get("base", {})}
        if "duration" in base or not any(isinstance(v, dict) and "duration" in v for v in data["grid"].values()):
            base["duration"] = duration
        if "disturbances" in base:
            base["disturbances"] = [{**d, "start": duration / 2, "duration": duration / 2} for d in base["disturbances"]]
        data["base"] = base
        data["grid"] = {k: ({**v, "duration": [duration] * len(v["duration"])} if isinstance(v, dict) and "duration" in v else v)
                        for k, v in data["grid"].items()}
    if seeds is not None:
        data["seeds"] = seeds
    return data


def run(name: str, out: Path, **cut: Any) -> list[dict[str, Any]]:
    """The runs of one sweep file (cut as asked), read back from ``out/name.json`` if it holds this sweep."""
    from snpd.experiments.batch import group_keys
    from snpd.experiments.build import build_run
    from snpd.experiments.sweep import expand, load_sweep

    data = spec_of(name, **cut)
    cache = out / f"{name}.json"
    stored = json.loads(cache.read_text()) if cache.is_file() else {}
    if stored.get("spec") == data:
        return stored["runs"]
    start = time.monotonic()
    runs, scenarios = expand(load_sweep(data))
    groups: dict[str, list[int]] = {}
    for i, key in enumerate(group_keys(scenarios)):
        groups.setdefault(key, []).append(i)
    rows: list[dict[str, Any] | None] = [None] * len(runs)
    for idx in groups.values():
        for at in range(0, len(idx), MAX_CHUNK):
            chunk = idx[at:at + MAX_CHUNK]
            members = [scenarios[i] for i in chunk]
            # the poses, for the distances to the stuck robot; the errors' axes, for the graph's modes
            full = bool(members[0].disturbances) or name in MODE_FILES
            series = build_run(members).simulate("full" if full else "metrics", "numpy")
            for i, numbers in zip(chunk, run_numbers(series, members, full, name in MODE_FILES)):
                rows[i] = {"point": runs[i].point, "seed": runs[i].seed, "controller": controller_of(scenarios[i]), **numbers}
    out.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"spec": data, "runs": rows}, indent=None, separators=(",", ":")))
    print(f"{name}: {len(rows)} runs in {time.monotonic() - start:.0f} s", flush=True)
    return rows  # type: ignore[return-value]


def run_numbers(series: dict[str, np.ndarray], members: Sequence[Any], full: bool, modes: bool = False) -> list[dict[str, Any]]:
    """Per run of one simulated group: each follower's summary metrics (those of ``snpd sweep``),
    settling time and second-half RMS and peak error; the closest approach; with a stuck robot, the
    healthy robots' error after it stopped and every robot's distance to it; with ``modes`` (a full
    record), the error in the graph's modes (:func:`mode_numbers`)."""
    from snpd.experiments.batch import summaries_of  # run_batch's summaries of a simulated group
    from snpd.experiments.compare import settling_time
    from snpd.experiments.metrics import string_stability

    if full:  # the metrics' series from the full record, as loop.simulate's metrics record has them
        series = dict(series)
        series["error_norm"] = np.hypot(series["e_x_true"], series["e_y_true"])
        wx, wy = series["weights_x"], series["weights_y"]
        series["weights_final"] = np.stack([wx[-1], wy[-1]])
        series["weights_max"] = np.stack([wx.max(axis=0), wy.max(axis=0)])
    t, err = series["t"], series["error_norm"]  # err (time, run, follower)
    s0 = members[0]
    summaries = summaries_of(series, members)
    F = err.shape[2]
    out = []
    for b, summary in enumerate(summaries):
        e = err[:, b]
        # string_stability with each follower at its own depth: every follower's RMS and peak error
        # over the second half of the run, as summary.json's string_stability defines them
        half = string_stability(tuple(range(F)), t, e)
        followers = [{
            "rms_m": f["rms_error_m"][WINDOW], "sat": f["saturation_fraction"][WINDOW],
            "failure_s": f["failure_time_s"], "reason": f["failure_reason"],
            "settling_s": settling_time(t, e[:, j], s0.metrics.converged_error),
            "rms_half_m": half["rms_error_m"][j], "peak_half_m": half["peak_error_m"][j],
            "w1_x": f["final_weights"]["x"][0],  # the x neuron's final gain w1
        } for j, f in enumerate(summary["followers"])]
        row: dict[str, Any] = {"duration_s": s0.duration, "followers": followers, "closest_m": summary.get("min_distance_m")}
        if s0.disturbances:
            row["stuck"] = stuck_numbers(series, b, s0)
        if modes:
            row["setting"] = {"normalize": s0.consensus.normalize, "pinning": s0.consensus.pinning,
                              "latency_frames": members[b].camera.latency_frames, "rate_hz": s0.camera.rate}
            row["modes"] = mode_numbers(series, b, s0)
        out.append(row)
    return out


def laplacian(A: np.ndarray) -> np.ndarray:
    """The graph Laplacian ``L = diag(A 1) - A`` of adjacency ``A``."""
    return np.diag(A.sum(axis=1)) - A


def laplacian_modes(s: Any) -> tuple[np.ndarray, np.ndarray]:
    """The graph Laplacian (:func:`laplacian`) of scenario ``s``'s consensus graph (an undirected
    preset: symmetric): its eigenvalues ``(N,)`` ascending and orthonormal eigenvectors ``(N, N)``
    (columns)."""
    from snpd.experiments.build import graph_of

    return np.linalg.eigh(laplacian(graph_of(s).adjacency))


def mode_numbers(series: dict[str, np.ndarray], b: int, s: Any) -> dict[str, Any]:
    """Run ``b``'s errors over the last 10 s (``e_true`` in {0}, both axes, less their means over
    that window: the oscillation, not the steady lag) in the eigenvectors of the graph's Laplacian
    (:func:`laplacian_modes`): each distinct eigenvalue's share of the energy, and the period of the
    largest one's strongest frequency (its eigenvectors' and both axes' power spectra summed)."""
    t = series["t"]
    last = t >= t[-1] - 10.0
    e = np.stack([series["e_x_true"][last, b], series["e_y_true"][last, b]], axis=-1)  # (time, follower, axis)
    e = e - e.mean(axis=0)
    lam, vec = laplacian_modes(s)
    coords = np.einsum("fk,tfa->tka", vec, e)  # (time, eigenvector, axis)
    distinct = sorted({round(float(v), 6) for v in lam})
    groups = [np.isclose(lam, v, atol=1e-6) for v in distinct]
    energy = np.array([float(np.sum(coords[:, g] ** 2)) for g in groups])
    top = int(np.argmax(energy))
    # a Hann window against leakage, zero-padded 8-fold: the peak to an eighth of the window's 0.1 Hz
    size = 8 * coords.shape[0]
    window = np.hanning(coords.shape[0])[:, None, None]
    power = np.sum(np.abs(np.fft.rfft(window * coords[:, groups[top]], n=size, axis=0)) ** 2, axis=(1, 2))
    freq = np.fft.rfftfreq(size, 1.0 / s.camera.rate)
    peak = 1 + int(np.argmax(power[1:]))  # not the mean (zero)
    return {"lambda": [v + 0.0 for v in distinct], "share": [float(x) for x in energy / energy.sum()],
            "period_s": round(float(1.0 / freq[peak]), 4)}


def stuck_numbers(series: dict[str, np.ndarray], b: int, s: Any) -> dict[str, Any]:
    """Run ``b``: the stuck follower and when it stopped; after that, each follower's RMS error (its
    own, from the robot it follows or, under consensus, from its place) and its distance from its
    place in the lead robot's frame (the formation's, whoever it follows) at the end; the closest
    any robot came to the stuck one; and, for the figure, the followers' own errors and the
    nearest robot's distance to the stuck one every :data:`CURVE_STEP_S`."""
    from snpd.control.formation import offset_point, relative_pose
    from snpd.experiments.build import formation_of, places_of

    d = s.disturbances[0]
    k = d.robot  # robot index: follower k is column k - 1
    t = series["t"]
    after = t >= d.start
    lead, fol = series["leader_pose"][:, b], series["follower_pose"][:, b]
    xh, yh = offset_point(relative_pose(lead[:, None], fol), s.controller.d)
    places = places_of(formation_of(s)).positions()
    e = np.hypot(places[:, 0] - xh, places[:, 1] - yh)  # (time, follower)
    poses = np.concatenate([lead[:, None, :2], fol[:, :, :2]], axis=1)
    gaps = np.hypot(*np.moveaxis(poses - poses[:, k:k + 1], -1, 0))  # (time, robot) to the stuck one
    gaps[:, k] = np.inf
    nearest = gaps.min(axis=1)
    step = max(1, int(round(CURVE_STEP_S * s.camera.rate)))
    return {
        "robot": k, "start_s": d.start,
        "rms_after_m": [float(v) for v in np.sqrt(np.mean(series["error_norm"][after, b] ** 2, axis=0))],
        "place_final_m": [float(v) for v in e[-1]],
        "closest_to_stuck_m": float(nearest[after].min()),
        "curve_t": [round(float(v), 3) for v in t[::step]],
        "curve_error_m": [[round(float(v), 6) for v in row] for row in series["error_norm"][::step, b]],
        "curve_nearest_m": [round(float(v), 6) for v in nearest[::step]],
    }


# -- reading the runs ------------------------------------------------------------------------------

def points(rows: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """The runs of each controller and sweep point, in the files' order, keyed by both (JSON): the
    leader-follower file and the consensus file of an experiment have the same points."""
    out: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        out.setdefault(json.dumps([row["controller"], row["point"]], sort_keys=True), []).append(row)
    return out


def interval(values: Sequence[float | None], scale: float = 1000.0, digits: int = 1, unit: str = "") -> str:
    """``median [lo, hi]`` of ``values`` times ``scale`` (None counts as +inf: "never")."""
    v = [math.inf if x is None else float(x) for x in values]
    med, lo, hi = median_interval(v)

    def fmt(x: float) -> str:
        return "never" if math.isinf(x) else f"{scale * x:.{digits}f}"

    band = f" [{fmt(lo)}, {fmt(hi)}]" if lo is not None else ""
    return f"{fmt(med)}{band}{unit}"


def failed(runs: list[dict[str, Any]], followers: Sequence[int] | None = None) -> str:
    """``n/N (why)``: the runs in which some follower (of ``followers``, 0-based; default all) failed,
    and the earliest failing follower's reason (``snpd.experiments.metrics``), counted when they differ."""
    why = []
    for r in runs:
        fs = [f for j, f in enumerate(r["followers"]) if (followers is None or j in followers) and f["failure_s"] is not None]
        if fs:
            why.append(min(fs, key=lambda f: f["failure_s"])["reason"])
    counts = Counter(why).most_common()
    text = ", ".join(REASONS[k] if len(counts) == 1 else f"{REASONS[k]} {n}" for k, n in counts)
    return f"{len(why)}/{len(runs)}" + (f" ({text})" if text else "")


def first_failure(r: dict[str, Any]) -> float | None:
    """The earliest failure time of run ``r``'s followers (None: none failed)."""
    return min((f["failure_s"] for f in r["followers"] if f["failure_s"] is not None), default=None)


def worst(r: dict[str, Any], key: str, followers: Sequence[int] | None = None) -> float | None:
    """The largest of the followers' ``key`` in run ``r`` (None if any is None: never settled, no window)."""
    vals = [f[key] for j, f in enumerate(r["followers"]) if followers is None or j in followers]
    return None if any(v is None for v in vals) else max(vals)


def saturated(runs: list[dict[str, Any]]) -> str:
    """The followers' mean saturated share of the last 10 s, median over the runs."""
    return f"{100 * float(np.median([np.mean([f['sat'] for f in r['followers']]) for r in runs])):.0f} %"


def controller_of(s: Any) -> str:
    """The table's name of a scenario's controller (and graph, or chain)."""
    from snpd.experiments.build import formation_of

    if s.controller.kind == "consensus":
        return f"consensus, {s.consensus.graph.preset} graph"
    return "leader-follower, chain" if any(p != 0 for p in formation_of(s).parents) else "leader-follower"


def formation_label(f: dict[str, Any]) -> str:
    name = {"wedge": "wedge", "diamond": "diamond", "column": "line"}[f["shape"]]
    return f"{name} of {f['followers']}, {f['spacing']:g} m"


def path_label(p: dict[str, Any]) -> str:
    if p["kind"] == "circle":
        return f"circle of {p['radius']:g} m at {p['speed']:g} m/s"
    return f"figure eight of {p['size']:g} m, {p['period']:g} s period"


def noise_label(point: dict[str, Any]) -> str:
    return f"x{point['camera.noise_xy'] / 0.0007:.0f} noise"


# -- 1. convergence --------------------------------------------------------------------------------

def convergence_section(study: dict[str, list[dict[str, Any]]]) -> list[str]:
    rows = study["convergence_leader_follower"] + study["convergence"]
    paths = list(dict.fromkeys(json.dumps(r["point"]["path"], sort_keys=True) for r in rows))
    noises = sorted({r["point"]["camera.noise_xy"] for r in rows})
    lines = [
        "Per point: *failed*, runs in which some follower failed (`snpd.experiments.metrics`: saturated more "
        "than half of a 5 s window after converging, diverged past 0.1 m, or never under 0.02 m; the reasons are "
        "in the run files); *RMS*, the worst follower's RMS error over the last 10 s; *settling*, the time after "
        "which every follower's error stays under 0.02 m (`metrics.converged_error`) to the end of the run "
        "(`snpd.experiments.compare.settling_time`, the formation's: its last follower's; *never* when it ends above); "
        "*sat.*, the followers' mean share of the last 10 s with the commands saturated (median); *closest*, the "
        "smallest distance between any two robots' centres over the run (`min_distance_m`). Medians over the "
        "seeds, in brackets their 95 % interval. With three followers the ring is the complete graph. A settling "
        "time near the end of a figure-eight run means the error crossed 2 cm again in one of the eight's turns.", ""]
    for p in paths:
        path = json.loads(p)
        dur = next(r for r in rows if json.dumps(r["point"]["path"], sort_keys=True) == p)["point"]["duration"]
        head = ["formation", "controller"] + [f"{noise_label({'camera.noise_xy': n})}: {c}" for n in noises
                                              for c in ("failed", "RMS [mm]", "settling [s]", "sat.", "closest [m]")]
        lines += [f"### {path_label(path)}, {dur:g} s", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        table: dict[tuple[str, str], dict[float, list]] = {}
        for runs in points(rows).values():
            pt = runs[0]["point"]
            if json.dumps(pt["path"], sort_keys=True) != p:
                continue
            table.setdefault((formation_label(pt["formation"]), runs[0]["controller"]), {})[pt["camera.noise_xy"]] = runs
        for (form, ctl) in sorted(table, key=lambda k: (FORMATION_ORDER.get(k[0].split(" of")[0], 9), k[0], CONTROLLER_ORDER.get(k[1], 9))):
            cells = []
            for n in noises:
                runs = table[(form, ctl)][n]
                cells += [failed(runs), interval([worst(r, "rms_m") for r in runs]),
                          interval([worst(r, "settling_s") for r in runs], scale=1.0),
                          saturated(runs), interval([r["closest_m"] for r in runs], scale=1.0, digits=3)]
            lines.append("| " + " | ".join([form, ctl] + cells) + " |")
        lines.append("")
    return lines


FORMATION_ORDER = {"wedge": 0, "diamond": 1, "line": 2}
CONTROLLER_ORDER = {"leader-follower": 0, "leader-follower, chain": 1, "consensus, line graph": 2,
                    "consensus, ring graph": 3, "consensus, complete graph": 4}
COLOURS = {"leader-follower": "k", "leader-follower, chain": "0.5", "consensus, line graph": "C0",
           "consensus, ring graph": "C1", "consensus, complete graph": "C3"}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def convergence_figure(study: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """The worst follower's RMS error (median, 95 % interval) per formation and controller, one panel per path."""
    plt = _pyplot()
    rows = study["convergence_leader_follower"] + study["convergence"]
    paths = list(dict.fromkeys(json.dumps(r["point"]["path"], sort_keys=True) for r in rows))
    noises = sorted({r["point"]["camera.noise_xy"] for r in rows})
    fig, axes = plt.subplots(1, len(paths), figsize=(6.0 * len(paths), 4.4), squeeze=False, sharey=True)
    for ax, p in zip(axes.flat, paths):
        by: dict[tuple[str, str, float], list] = {}
        for runs in points(rows).values():
            pt = runs[0]["point"]
            if json.dumps(pt["path"], sort_keys=True) == p:
                by[(formation_label(pt["formation"]), runs[0]["controller"], pt["camera.noise_xy"])] = runs
        forms = sorted({k[0] for k in by}, key=lambda f: FORMATION_ORDER.get(f.split(" of")[0], 9))
        ctls = sorted({k[1] for k in by}, key=lambda c: CONTROLLER_ORDER.get(c, 9))
        width = 0.8 / (len(ctls) * len(noises))
        for i, form in enumerate(forms):
            for c, ctl in enumerate(ctls):
                for n_i, n in enumerate(noises):
                    runs = by.get((form, ctl, n))
                    if not runs:
                        continue
                    med, lo, hi = median_interval([1000 * worst(r, "rms_m") for r in runs])
                    x = i - 0.4 + width * (c * len(noises) + n_i + 0.5)
                    yerr = None if lo is None else [[med - lo], [hi - med]]
                    ax.errorbar(x, med, yerr=yerr, fmt="o" if n_i == 0 else "s", color=COLOURS[ctl], ms=5,
                                mfc=COLOURS[ctl] if n_i == 0 else "white", capsize=2, lw=1)
                    if any(first_failure(r) is not None for r in runs):
                        ax.plot(x, med, marker="x", color="r", ms=9, mew=1.2, ls="")
        ax.set_xticks(range(len(forms)), forms)
        ax.set_yscale("log")
        _log_ticks(ax)
        ax.set_title(path_label(json.loads(p)), fontsize=11)
        ax.grid(True, which="both", axis="y", color="0.9")
        ax.set_xlabel("formation (spacing)")
    axes.flat[0].set_ylabel("worst follower's RMS error, last 10 s [mm]\n(median, 95 % interval)")
    handles = [plt.Line2D([], [], ls="", marker="o", color=COLOURS[c], label=c) for c in CONTROLLER_ORDER if c != "leader-follower, chain"]
    handles += [plt.Line2D([], [], ls="", marker="o", color="0.3", label=f"{noise_label({'camera.noise_xy': noises[0]})} (filled)"),
                plt.Line2D([], [], ls="", marker="s", mfc="white", color="0.3", label=f"{noise_label({'camera.noise_xy': noises[-1]})} (open)"),
                plt.Line2D([], [], ls="", marker="x", color="r", ms=8, label="some run failed")]
    fig.legend(handles=handles, loc="lower center", ncol=4, fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    _save(fig, path)


# -- 2. string stability ---------------------------------------------------------------------------

def strings(study: dict[str, list[dict[str, Any]]]) -> dict[str, dict[str, list]]:
    """Per string (formation and path label): its runs per controller, in the table's order."""
    out: dict[str, dict[str, list]] = {}
    for runs in points(study["string_leader_follower"] + study["string"]).values():
        pt = runs[0]["point"]
        label = f"{formation_label(pt['formation'])} apart, {path_label(pt['path'])}, {pt['duration']:g} s"
        out.setdefault(label, {})[runs[0]["controller"]] = runs
    return {k: dict(sorted(v.items(), key=lambda kv: CONTROLLER_ORDER.get(kv[0], 9))) for k, v in out.items()}


def string_section(study: dict[str, list[dict[str, Any]]]) -> list[str]:
    lines = ["Per follower, from the one behind the lead robot (1) to the tail: the RMS and the peak error over "
             "the second half of the run (after the start transient, as `summary.json`'s `string_stability`), "
             "median over the seeds and its 95 % interval, in mm; *failed*: runs in which some follower failed.", ""]
    for label, by in strings(study).items():
        n = len(next(iter(by.values()))[0]["followers"])
        head = ["controller", "failed"] + [f"{k}: RMS" for k in range(1, n + 1)] + [f"{k}: peak" for k in range(1, n + 1)]
        lines += [f"### {label}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for ctl, runs in by.items():
            rms = [interval([r["followers"][j]["rms_half_m"] for r in runs]) for j in range(n)]
            peak = [interval([r["followers"][j]["peak_half_m"] for r in runs]) for j in range(n)]
            lines.append("| " + " | ".join([ctl, failed(runs)] + rms + peak) + " |")
        lines.append("")
    return lines


def string_figure(study: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """RMS and peak error against the position in the string, one column per string."""
    plt = _pyplot()
    data = strings(study)
    fig, axes = plt.subplots(2, len(data), figsize=(5.6 * len(data), 7.2), squeeze=False)
    for col, (label, by) in enumerate(data.items()):
        for row, (key, what) in enumerate((("rms_half_m", "RMS"), ("peak_half_m", "peak"))):
            ax = axes[row, col]
            for c, (ctl, runs) in enumerate(by.items()):
                n = len(runs[0]["followers"])
                stats = [median_interval([1000 * r["followers"][j][key] for r in runs]) for j in range(n)]
                x = np.arange(1, n + 1) + 0.06 * (c - (len(by) - 1) / 2)
                med = np.array([s[0] for s in stats])
                yerr = None if stats[0][1] is None else np.array([[s[0] - s[1] for s in stats], [s[2] - s[0] for s in stats]])
                ax.errorbar(x, med, yerr=yerr, marker="o", ms=4, capsize=2, lw=1.3, color=COLOURS[ctl], label=ctl)
            ax.set_xticks(range(1, n + 1))
            ax.set_yscale("log")
            _log_ticks(ax)
            ax.grid(True, which="both", color="0.9")
            ax.set_xlabel("position in the string (1: behind the lead robot)")
            ax.set_ylabel(f"{what} error, second half [mm]\n(median, 95 % interval)")
            if row == 0:
                ax.set_title(label.replace(", circle", ",\ncircle").replace(", figure", ",\nfigure"), fontsize=10)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(4, 2 * len(data)), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.05 if len(data) > 1 else 0.09, 1, 1))
    _save(fig, path)


# -- 3. a follower fails ---------------------------------------------------------------------------

def stuck_runs(study: dict[str, list[dict[str, Any]]]) -> dict[str, list]:
    out = {runs[0]["controller"]: runs for runs in points(study["stuck_leader_follower"] + study["stuck"]).values()}
    return dict(sorted(out.items(), key=lambda kv: CONTROLLER_ORDER.get(kv[0], 9)))


def _numbers(followers: Sequence[int]) -> str:
    return ", ".join(str(j + 1) for j in followers)


def stuck_section(study: dict[str, list[dict[str, Any]]]) -> list[str]:
    by = stuck_runs(study)
    one = next(iter(by.values()))[0]
    k, t0, n = one["stuck"]["robot"], one["stuck"]["start_s"], len(one["followers"])
    healthy = [j for j in range(n) if j != k - 1]
    ahead, behind = [j for j in healthy if j < k - 1], [j for j in healthy if j >= k]
    chain = by.get("leader-follower, chain")
    bent = f" (a healthy chain is not straight on the circle: the chain's followers ahead end " \
        f"{interval([max(r['stuck']['place_final_m'][j] for j in ahead) for r in chain])} mm from those places)" if chain else ""
    lines = [
        f"Follower {k} of {n} (the middle of the line) stops at {t0:g} s for the rest of the run; the other "
        f"{n - 1} are healthy. *ahead* (followers {_numbers(ahead)}) and *behind* ({_numbers(behind)}): the worst one's RMS "
        f"error from {t0:g} s to the end, its own error (from its place under consensus and under leader-follower, "
        "from the robot in front in a chain); *left behind*: the worst follower behind's distance from its place "
        f"in the lead robot's frame at the end{bent}; *failed*: runs in which a healthy follower failed by "
        "`snpd.experiments.metrics` (*div.* diverged, *sat.* saturated); *closest*: the smallest distance from "
        f"any robot's centre to the stuck one's after {t0:g} s; *collided*: runs with that under "
        f"{COLLISION_M:g} m, the disc inside a Waffle Pi's 281 mm x 306 mm footprint (ROBOTIS e-Manual, "
        "TurtleBot3 specifications; centres closer than that overlap whatever the headings). The twin has no "
        "contact between robots and no controller here avoids collisions: a robot that comes that close drives "
        "through the stuck one.", "",
        "| controller | failed | ahead: RMS [mm] | behind: RMS [mm] | left behind [mm] | closest [m] | collided |",
        "|---|---|---|---|---|---|---|"]
    for ctl, runs in by.items():
        st = [r["stuck"] for r in runs]
        collided = sum(x["closest_to_stuck_m"] < COLLISION_M for x in st)
        lines.append("| " + " | ".join([
            ctl, failed(runs, healthy),
            interval([max(x["rms_after_m"][j] for j in ahead) for x in st]),
            interval([max(x["rms_after_m"][j] for j in behind) for x in st]),
            interval([max(x["place_final_m"][j] for j in behind) for x in st]),
            interval([x["closest_to_stuck_m"] for x in st], scale=1.0, digits=3),
            f"{collided}/{len(runs)}"]) + " |")
    return lines + [""]


def stuck_figure(study: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """Each follower's error over time (median over the seeds), one panel per controller, and the
    nearest robot's distance to the stuck one."""
    plt = _pyplot()
    by = stuck_runs(study)
    fig, axes = plt.subplots(2, 3, figsize=(13.5, 7.6), squeeze=False)
    for ax, (ctl, runs) in zip(axes.flat, by.items()):
        st = runs[0]["stuck"]
        t = np.array(st["curve_t"])
        curves = np.median(np.array([r["stuck"]["curve_error_m"] for r in runs]), axis=0)  # (time, follower)
        for j in range(curves.shape[1]):
            stuck = j + 1 == st["robot"]
            ax.plot(t, 1000 * curves[:, j], color="k" if stuck else f"C{j}", ls="--" if stuck else "-", lw=1.3,
                    label=f"follower {j + 1}" + (" (stuck)" if stuck else ""))
        ax.axvline(st["start_s"], color="0.6", lw=0.8)
        ax.set_yscale("log")
        ax.set_ylim(1, 5000)
        _log_ticks(ax)
        ax.set_title(ctl, fontsize=11)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("own error [mm]\n(median over the seeds)")
        ax.grid(True, which="both", color="0.92")
    ax = axes.flat[len(by)]
    for ctl, runs in by.items():
        st = runs[0]["stuck"]
        near = np.median(np.array([r["stuck"]["curve_nearest_m"] for r in runs]), axis=0)
        ax.plot(st["curve_t"], near, color=COLOURS[ctl], lw=1.3, label=ctl)
    ax.axhline(COLLISION_M, color="r", lw=0.8, ls=":", label=f"{COLLISION_M:g} m (footprints overlap)")
    ax.axvline(st["start_s"], color="0.6", lw=0.8)
    ax.set_title(f"nearest robot to the stuck follower {st['robot']}", fontsize=11)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("distance between centres [m]\n(median over the seeds)")
    ax.set_ylim(bottom=0)
    ax.grid(True, color="0.92")
    ax.legend(fontsize=8, frameon=False)
    axes.flat[0].legend(fontsize=8, frameon=False, loc="upper left")
    for extra in list(axes.flat)[len(by) + 1:]:
        extra.axis("off")
    fig.tight_layout()
    _save(fig, path)


# -- 4. regularization -----------------------------------------------------------------------------

LAM = "controller.neuron.lam"


def lambda_runs(study: dict[str, list[dict[str, Any]]]) -> dict[tuple[str, float, float], list]:
    return {(r[0]["controller"], r[0]["point"]["camera.noise_xy"], r[0]["point"][LAM]): r
            for r in points(study["lambda_leader_follower"] + study["lambda"]).values()}


def lambda_section(study: dict[str, list[dict[str, Any]]]) -> list[str]:
    by = lambda_runs(study)
    ctls = sorted({k[0] for k in by}, key=lambda c: CONTROLLER_ORDER.get(c, 9))
    noises = sorted({k[1] for k in by})
    lams = sorted({k[2] for k in by})
    one = next(iter(by.values()))[0]
    lines = [f"The wedge of four on the 1.5 m circle, {one['duration_s']:g} s a run, at the lambda preset's values and "
             "noise levels (with a single follower, the preset's scenario, the normalized consensus error is the "
             "leader-follower error: the files say more). "
             f"*failed*: runs in which some follower (of {len(one['followers'])}) failed, and why (*sat.* saturated, "
             "*n.c.* never under 0.02 m); *failed at*: the earliest failing follower's failure time, median over the "
             "failed runs; *RMS*: the worst follower's RMS error over the last 10 s, median over all the runs, failed "
             "or not, and its 95 % interval.", ""]
    for n in noises:
        head = ["λ"] + [f"{c}: {w}" for c in ctls for w in ("failed", "failed at [s]", "RMS [mm]")]
        lines += [f"### {noise_label({'camera.noise_xy': n})} ({1000 * n:g} mm)", "", "| " + " | ".join(head) + " |",
                  "|" + "---|" * len(head)]
        for lam in lams:
            cells = []
            for c in ctls:
                runs = by[(c, n, lam)]
                times = [first_failure(r) for r in runs]
                cells += [failed(runs), interval([x for x in times if x is not None], scale=1.0) if any(x is not None for x in times) else "-",
                          interval([worst(r, "rms_m") for r in runs])]
            lines.append("| " + " | ".join([f"{lam:g}"] + cells) + " |")
        lines.append("")
    return lines


def lambda_figure(study: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """Failed share and RMS error against lambda, per controller (colour) and noise (line style)."""
    plt = _pyplot()
    by = lambda_runs(study)
    ctls = sorted({k[0] for k in by}, key=lambda c: CONTROLLER_ORDER.get(c, 9))
    noises = sorted({k[1] for k in by})
    lams = sorted({k[2] for k in by})
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 5.0))
    styles = ["-", "--", ":"]
    for c in ctls:
        for i, n in enumerate(noises):
            runs = [by[(c, n, lam)] for lam in lams]
            share = [100 * sum(any(f["failure_s"] is not None for f in r["followers"]) for r in rs) / len(rs) for rs in runs]
            rms = [1000 * median_interval([worst(r, "rms_m") for r in rs])[0] for rs in runs]
            label = f"{c}, {noise_label({'camera.noise_xy': n})}"
            x = np.arange(len(lams))  # the preset's values, evenly spaced (they span 0 and 5e-4..1e-2)
            mark = dict(marker="s" if c.startswith("leader") else "o", ms=7 if c.startswith("leader") else 4)  # both seen where they meet
            axes[0].plot(x, share, ls=styles[i % 3], color=COLOURS[c], label=label, **mark)
            axes[1].plot(x, rms, ls=styles[i % 3], color=COLOURS[c], label=label, **mark)
    for ax in axes:
        ax.set_xticks(range(len(lams)), [f"{lam:g}" for lam in lams])
        ax.set_xlabel("regularization λ (the lambda preset's values)")
        ax.grid(True, which="both", color="0.92")
    axes[0].set_ylabel("runs in which some follower failed [%]")
    axes[1].set_ylabel("worst follower's RMS error, last 10 s [mm]\n(median)")
    axes[1].set_yscale("log")
    _log_ticks(axes[1])
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(ctls), fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0.16, 1, 1))
    _save(fig, path)


# -- 5. communication delay ------------------------------------------------------------------------

DELAY, LOSS = "consensus.link_delay", "consensus.link_loss"
GRAPH_ORDER = {"line": 0, "ring": 1, "complete": 2, "star": 3}
GRAPH_COLOURS = {"line": "C0", "ring": "C1", "complete": "C3", "star": "C2"}  # COLOURS' graphs, the star added
GRAPH_MARKERS = {"line": "o", "ring": "s", "complete": "^", "star": "D"}


def setting_label(setting: dict[str, Any]) -> str:
    """``normalized, 3 fr (100 ms)``: a run's consensus protocol and camera latency."""
    frames = setting["latency_frames"]
    return (f"{'normalized' if setting['normalize'] else 'unnormalized'}, {frames} fr "
            f"({1000 * frames / setting['rate_hz']:.0f} ms)")


def periods(delay: float, rate: float) -> int:
    """The control periods a message ``delay`` s late waits: it is used at the receiver's first control
    step at or after its arrival (:class:`snpd.control.links.LinkBuffer`, to its tolerance)."""
    from snpd.control.links import ARRIVAL_TOLERANCE

    return int(math.ceil((delay - ARRIVAL_TOLERANCE) * rate))


def delay_runs(study: dict[str, list[dict[str, Any]]]) -> dict[tuple[str, str, float], list]:
    """The delay files' runs per (setting label, graph, delay): settings in the files' order, graphs
    in :data:`GRAPH_ORDER`, delays ascending."""
    out: dict[tuple[str, str, float], list] = {}
    for name in ("delay", "delay_unnormalized"):
        for runs in points(study[name]).values():
            pt = runs[0]["point"]
            out[(setting_label(runs[0]["setting"]), pt["consensus.graph"], pt[DELAY])] = runs
    order = list(dict.fromkeys(k[0] for k in out))
    return dict(sorted(out.items(), key=lambda kv: (order.index(kv[0][0]), GRAPH_ORDER[kv[0][1]], kv[0][2])))


def n_failed(runs: list[dict[str, Any]]) -> int:
    return sum(first_failure(r) is not None for r in runs)


def mode_gain(preset: str, n: int, normalize: bool, theta: float) -> tuple[np.ndarray, np.ndarray]:
    """Every robot pinned (``b_i = 1``), at a frequency ``w`` with ``theta = w tau``: robot ``i``'s
    error is ``sum_j a_ij g_j e^{-i theta} - (d_i + 1) g_i`` (over ``d_i + 1`` normalized), so the
    modes' gains are the eigenvalues of ``D^-1 (diag(d + 1) - A e^{-i theta})``: returned with the
    eigenvalues of the Laplacian ``L`` whose eigenvector each one's is nearest (the same vectors for a
    regular graph)."""
    from snpd.control.graphs import preset_adjacency

    A = preset_adjacency(preset, n)
    own = np.diag(A.sum(axis=1) + 1.0)
    scale = np.linalg.inv(own) if normalize else np.eye(n)
    gain, vec = np.linalg.eig(scale @ (own - A * np.exp(-1j * theta)))
    lam, lvec = np.linalg.eigh(laplacian(A))
    nearest = np.argmax(np.abs(lvec.T @ vec), axis=0)
    return gain, lam[nearest]


def largest_lag(preset: str, n: int, normalize: bool, steps: int = 720) -> tuple[float, float]:
    """The largest phase lag [deg] that the late term gives any mode (:func:`mode_gain`) over a turn
    of ``theta``, and that mode's Laplacian eigenvalue."""
    best = (-1.0, 0.0)
    for theta in np.linspace(0.0, 2 * np.pi, steps, endpoint=False):
        gain, lam = mode_gain(preset, n, normalize, theta)
        k = int(np.argmax(-np.angle(gain)))
        best = max(best, (float(np.degrees(-np.angle(gain[k]))), float(lam[k])))
    return best


def dominant_mode(r: dict[str, Any]) -> float:
    """The Laplacian eigenvalue of the mode with the largest share of run ``r``'s error (last 10 s)."""
    m = r["modes"]
    return m["lambda"][int(np.argmax(m["share"]))]


def _lam(v: float) -> str:
    """An eigenvalue as the page prints it: 2 decimals, trailing zeros dropped (0, not -0)."""
    return f"{round(v, 2) + 0.0:.2f}".rstrip("0").rstrip(".")


def delay_section(study: dict[str, list[dict[str, Any]]]) -> list[str]:
    by = delay_runs(study)
    one = next(iter(by.values()))[0]
    n, rate = len(one["followers"]), one["setting"]["rate_hz"]
    settings = list(dict.fromkeys(k[0] for k in by))
    graphs = sorted({k[1] for k in by}, key=GRAPH_ORDER.get)
    delays = sorted({k[2] for k in by})
    lines = [
        f"The wedge of four on the 1.5 m circle at 0.1 m/s, {one['duration_s']:g} s a run, every follower pinned; "
        "every link's messages late by the same delay (`consensus.link_delay`): robot i hears robot j's gap "
        "g_j = p_j − δ_j late, its own gap and the pinning term current (the model: `snpd.control.consensus`). A "
        "message is used at the receiver's first control step at or after its arrival, so at "
        f"{rate:g} Hz a delay counts as whole control periods rounded up (*periods*; 0.066 s stands for two: 0.067 s "
        "would be three, as 0.1 s). Two settings: the defaults (normalized) at the default camera latency, "
        "3 frames; and unnormalized at 1 frame, the one latency at which the unnormalized, all-pinned line, ring "
        "and star hold the wedge without link delay ([consensus.md](consensus.md), wedge of four, rows "
        "\"consensus | … | all | false\": 0/20 failed at 1 fr, 20/20 saturated at 2 and 3 fr; the complete graph "
        "fails at every latency, and here without delay too; the zero-delay rows below are consensus.md's, the same "
        "scenarios and seeds). Pinning robot 1 alone (normalized) is not run: "
        "consensus.md's rows \"… | first | true\" never converge, on any graph at any latency, without delay "
        "(20/20, never under 2 cm), so a delay has nothing left to break. *failed*, *RMS* and *sat.* as in "
        "experiment 1: runs in which some follower failed, the worst follower's RMS error over the last 10 s "
        "(median, 95 % interval), the followers' mean saturated share of the last 10 s (median).", ""]
    for setting in settings:
        head = ["delay [s]", "periods"] + [f"{g}: {c}" for g in graphs for c in ("failed", "RMS [mm]", "sat.")]
        lines += [f"### {setting}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for tau in delays:
            cells = []
            for g in graphs:
                runs = by[(setting, g, tau)]
                cells += [failed(runs), interval([worst(r, "rms_m") for r in runs]), saturated(runs)]
            lines.append("| " + " | ".join([f"{tau:g}", str(periods(tau, rate))] + cells) + " |")
        lines.append("")
    lines += delay_modes(by, n, rate)
    if "delay_loss" in study:
        lines += loss_table(study["delay_loss"], by)
    return lines


def delay_modes(by: dict[tuple[str, str, float], list], n: int, rate: float) -> list[str]:
    """The graphs' Laplacian spectra beside Olfati-Saber & Murray's bound, the late term's phase lag,
    and which mode the failed runs oscillate in."""
    from snpd.control.graphs import preset_adjacency

    settings = list(dict.fromkeys(k[0] for k in by))
    graphs = sorted({k[1] for k in by}, key=GRAPH_ORDER.get)
    delays = sorted({k[2] for k in by})
    normal = {s: s.startswith("normalized") for s in settings}
    lines = [
        "### The graphs, the delay bound and the modes", "",
        "Olfati-Saber & Murray (IEEE TAC 49(9), 2004) prove the protocol with one delay on both sides of every "
        "link, ẋ_i = Σ_j a_ij (x_j(t − τ) − x_i(t − τ)), single integrators at unit gain, stable for τ < π / (2 "
        "λ_max(L)), L the graph's Laplacian. It does not apply here: a robot's own gap is current (only its "
        "neighbours' come late), the pinning term is current, each axis is a PD neuron with adaptive gains "
        f"sampled at {rate:g} Hz, the camera latency comes on top of the link delay, and the commands saturate. "
        "With the own gap current the late term is part of the loop only: at a frequency ω robot i's error is "
        "Σ_j a_ij g_j e^{−iωτ} − (d_i + b_i) g_i (d_i its degree; divided by d_i + b_i normalized), so a mode's "
        "gain is an eigenvalue of D⁻¹ (diag(d + b) − A e^{−iωτ}) (D = diag(d + b) normalized, the identity "
        "unnormalized): at ωτ = 0 those of L + B (D⁻¹ (L + B) "
        "normalized), and as ωτ turns each one gains a phase lag or lead, the larger the more of the robot's "
        "error comes over its links (for a regular graph of degree d, all pinned, a mode of adjacency eigenvalue "
        "μ has gain (d + 1) − μ e^{−iωτ}, a lag of at most arcsin(|μ| / (d + 1))). *largest lag*: over the "
        "modes and a turn of ωτ, with the λ of the Laplacian eigenvector nearest that mode (both settings; D⁻¹ scales a regular graph's gains, not "
        "their phases).", "",
        "| graph | eigenvalues of L | λ_max(L) | π / (2 λ_max(L)) [s] | gains at ωτ = 0, unnormalized | "
        "largest lag, unnormalized | largest lag, normalized |", "|---|---|---|---|---|---|---|"]
    for g in graphs:
        A = preset_adjacency(g, n)
        lam = np.linalg.eigvalsh(np.diag(A.sum(axis=1)) - A)
        zero = np.sort(mode_gain(g, n, False, 0.0)[0].real)
        lags = [largest_lag(g, n, norm) for norm in (False, True)]
        lines.append("| " + " | ".join([
            g, ", ".join(_lam(v) for v in lam), f"{lam.max():.2f}", f"{np.pi / (2 * lam.max()):.2f}",
            ", ".join(_lam(v) for v in zero)] + [f"{d:.1f}° (λ {_lam(m)})" for d, m in lags]) + " |")
    bounds = {g: np.pi / (2 * np.linalg.eigvalsh(np.diag(A.sum(axis=1)) - A).max())
              for g, A in ((g, preset_adjacency(g, n)) for g in graphs)}
    alike = [g for g in graphs if round(bounds[g], 2) == round(min(bounds.values()), 2)]
    totals = {st: {g: sum(n_failed(by[(st, g, t)]) for t in delays) for g in alike} for st in settings}
    unlike = [st for st in settings if len(set(totals[st].values())) > 1]
    lines += ["", f"Taken as it is, the bound ({_span(list(bounds.values()), ' s', 2)}) lies above every delay here "
              f"(up to {delays[-1]:g} s), and it ranks the {', '.join(alike)} alike (λ_max "
              f"{np.pi / (2 * min(bounds.values())):.2f})"
              + "".join(f"; {st.split(',')[0]} they fail in " + ", ".join(f"{v} ({g})" for g, v in totals[st].items())
                        + f" of their {len(delays) * len(by[(st, alike[0], delays[0])])} runs" for st in unlike) + "."]
    lines.append("")
    failing = [(s, g) for s in settings for g in graphs if any(n_failed(by[(s, g, t)]) for t in delays)]
    quiet = [s for s in settings if not any(s == f[0] for f in failing)]
    for s in quiet:
        span = [float(np.median([worst(r, "rms_m") for r in by[(s, g, t)]])) for g in graphs for t in delays]
        moved = max(max(1000 * float(np.median([worst(r, "rms_m") for r in by[(s, g, t)]])) for t in delays)
                    - min(1000 * float(np.median([worst(r, "rms_m") for r in by[(s, g, t)]])) for t in delays) for g in graphs)
        lines += [f"{s[0].upper()}{s[1:]}: no run fails at any delay on any graph, and each graph's median RMS error "
                  f"moves by at most {moved:.1f} mm over the delays ({_span([1000 * v for v in span])} over all): "
                  "the error is the steady lag that the pinning term holds against the moving reference "
                  "(experiment 1), and the modes' gains stay within 2 at every ωτ (Gershgorin's disc of centre 1 "
                  "and radius d_i / (d_i + 1), as `snpd.control.consensus` has it without delay): a slow loop, "
                  "which the late term's lag does not tip over.", ""]
    if not failing:
        return lines
    head = ["delay [s]", "periods"] + [f"{g}, {s.split(',')[0]}: {c}" for s, g in failing
                                       for c in ("failed", "mode", "period [s]", "ωτ [rad]", "gain", "lag")]
    lines += [
        "Which mode oscillates in the failed runs: each run's error over its last 10 s (both axes, less their "
        "means) in the eigenvectors of L (λ 0: the common mode, every robot off together; the ring's λ 4: robots "
        "1 and 3 against 2 and 4; the complete graph's λ 4: the three modes orthogonal to the common one). "
        "*mode*: the λ with the largest share of the error in most of the failed runs (how many); *period*: that "
        "mode's strongest period, median over the failed runs; *ωτ*: 2π × the delay in periods / the period; "
        "*gain* and *lag*: that mode's gain and phase lag at ωτ (regular graphs; − lead).", "",
        "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for tau in delays:
        cells = []
        for s, g in failing:
            runs = by[(s, g, tau)]
            bad = [r for r in runs if first_failure(r) is not None]
            cells.append(f"{len(bad)}/{len(runs)}")
            if not bad:
                cells += ["-"] * 5
                continue
            mode, count = Counter(dominant_mode(r) for r in bad).most_common(1)[0]
            period = float(np.median([r["modes"]["period_s"] for r in bad]))
            theta = 2 * np.pi * periods(tau, rate) / rate / period
            cells += [f"λ {_lam(mode)} ({count})", f"{period:.2f}", f"{theta:.2f}"]
            A = preset_adjacency(g, n)
            if np.ptp(A.sum(axis=1)) == 0:  # regular: the Laplacian's eigenvectors are the gains'
                gain, lam = mode_gain(g, n, normal[s], theta)
                m = gain[int(np.argmin(np.abs(lam - mode)))]
                cells += [f"{abs(m):.2f}", f"{round(float(np.degrees(-np.angle(m)))) + 0:d}°".replace("-", "−")]
            else:
                cells += ["-", "-"]
        lines.append("| " + " | ".join([f"{tau:g}", str(periods(tau, rate))] + cells) + " |")
    lines.append("")
    return lines + delay_reading(by, failing, n, rate)


def _term(mu: float) -> str:
    """``μ e^{−iωτ}`` written as a term after ``d + 1``: ``+ 2 e^{−iωτ}``, ``− e^{−iωτ}``."""
    size = "" if abs(mu) == 1 else f"{_lam(abs(mu))} "
    return f"{'+' if mu < 0 else '−'} {size}e^{{−iωτ}}"


def delay_reading(by: dict[tuple[str, str, float], list], failing: list[tuple[str, str]], n: int, rate: float) -> list[str]:
    """The mode table read: per failing graph, how its failures and its failed runs' mode move with the delay."""
    out = []
    for s, g in failing:
        delays = sorted(k[2] for k in by if k[:2] == (s, g))
        runs = {t: by[(s, g, t)] for t in delays}
        bad = {t: [r for r in rs if first_failure(r) is not None] for t, rs in runs.items()}
        modes = {t: Counter(dominant_mode(r) for r in rs).most_common(1)[0][0] for t, rs in bad.items() if rs}
        counts = Counter(dominant_mode(r) for rs in bad.values() for r in rs).most_common()
        total = sum(c for _, c in counts)
        how = (f"all {total} failed runs oscillate mostly in the λ {_lam(counts[0][0])} mode" if len(counts) == 1 else
               f"of its {total} failed runs " + ", ".join(f"{c} oscillate mostly in the λ {_lam(m)} mode" for m, c in counts))
        text = (f"The {g} graph ({s.split(',')[0]}), failed runs from 0 to {delays[-1]:g} s: "
                + " → ".join(f"{len(bad[t])}/{len(runs[t])}" for t in delays) + f"; {how}.")
        degree = preset_adjacency_sum(g, n)
        if np.ptp(degree) == 0 and modes:  # regular: each Laplacian mode has its own gain (d + 1) - mu e^{-i theta}
            d = int(degree[0])
            if len(set(modes.values())) == 1:
                mode = next(iter(modes.values()))
                mu = d - mode
                ts = [t for t in delays if t in modes and t > 0]
                theta = [2 * np.pi * periods(t, rate) / rate / float(np.median([r["modes"]["period_s"] for r in bad[t]]))
                         for t in ts]
                m = [complex((d + 1) - mu * np.exp(-1j * th)) for th in theta]
                text += (f" That mode's error is {_lam(mu) if mu >= 0 else '−' + _lam(-mu)} g(t − τ) − {d + 1} g(t), its "
                         f"gain {d + 1} {_term(mu)} (unnormalized): at the period it oscillates with, ωτ goes from "
                         f"{theta[0]:.2f} rad at {ts[0]:g} s to {theta[-1]:.2f} rad at {ts[-1]:g} s, and the lag the delay "
                         f"adds grows from {np.degrees(-np.angle(m[0])):.0f}° to {np.degrees(-np.angle(m[-1])):.0f}° while "
                         f"the mode's gain falls from {abs(m[0]):.2f} to {abs(m[-1]):.2f} (a slower loop, in which the "
                         "camera latency and the sampling take less phase). A failure needs both, the added lag and a "
                         "gain high enough that the loop had little margin to begin with: hence the rise and the fall.")
            else:
                parts = []
                for mode in dict.fromkeys(modes.values()):
                    mu = d - mode
                    at = ", ".join(f"{t:g}" for t, v in modes.items() if v == mode)
                    parts.append(f"the λ {_lam(mode)} mode at {at} s (its gain {d + 1} {_term(mu)}: {d + 1 - mu:g} at "
                                 f"ωτ = 0, {d + 1 + mu:g} at ωτ = π)")
                text += (" Its failed runs' mode changes with the delay: " + "; ".join(parts) + ". The delay lowers "
                         "the gain of the modes that fail without it and raises that of the common mode (every robot "
                         "off together, the late neighbours pushing the same way as its own error), and the failures "
                         "dip in between; where the mode table's gain is low and the runs fail all the same, this "
                         "reading does not explain them.")
        out.append(text)
    if out:
        out.append("A reading of the measured modes with linear gains, not a stability proof: the neurons' gains adapt, "
                   "their D term and the sampling add phase, and the failures are saturated limit cycles.")
    return [x for t in out for x in (t, "")]


def preset_adjacency_sum(preset: str, n: int) -> np.ndarray:
    """Each robot's degree in the preset graph of ``n`` followers."""
    from snpd.control.graphs import preset_adjacency

    return preset_adjacency(preset, n).sum(axis=1)


def loss_table(rows: list[dict[str, Any]], by: dict[tuple[str, str, float], list]) -> list[str]:
    """The ring with lost messages, no delay, in both settings, beside the delay files' zero-delay ring."""
    runs_of: dict[tuple[str, float], list] = {}
    for runs in points(rows).values():
        runs_of[(setting_label(runs[0]["setting"]), runs[0]["point"][LOSS])] = runs
    losses = sorted({k[1] for k in runs_of})
    settings = list(dict.fromkeys(k[0] for k in runs_of))
    graph = rows[0]["controller"].split(", ")[1].split(" ")[0]
    head = ["setting"] + [f"{q:g}: {c}" for q in [0.0] + losses for c in ("failed", "RMS [mm]", "sat.")]
    lines = ["### Lost messages", "",
             f"The {graph} graph without delay, each copy of each message lost with probability `consensus.link_loss` "
             "(the receiver holds the last gap it got on that link; `delay_loss.yaml`); loss 0 is the delay "
             "tables' zero-delay row.", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in settings:
        cells = []
        for q in [0.0] + losses:
            runs = by[(s, graph, 0.0)] if q == 0.0 else runs_of[(s, q)]
            cells += [failed(runs), interval([worst(r, "rms_m") for r in runs]), saturated(runs)]
        lines.append("| " + " | ".join([s] + cells) + " |")
    return lines + [""]


def delay_figure(study: dict[str, list[dict[str, Any]]], path: Path) -> None:
    """Failed share and RMS error against the delay, per graph (colour), one column per setting."""
    plt = _pyplot()
    by = delay_runs(study)
    settings = list(dict.fromkeys(k[0] for k in by))
    graphs = sorted({k[1] for k in by}, key=GRAPH_ORDER.get)
    delays = sorted({k[2] for k in by})
    fig, axes = plt.subplots(2, len(settings), figsize=(5.8 * len(settings), 7.8), squeeze=False, sharex=True)
    x = 1000 * np.array(delays)
    top = 100.0
    for col, s in enumerate(settings):
        for c, g in enumerate(graphs):
            runs = [by[(s, g, t)] for t in delays]
            share = [100 * n_failed(rs) / len(rs) for rs in runs]
            stats = [median_interval([1000 * worst(r, "rms_m") for r in rs]) for rs in runs]
            off = 2.0 * (c - (len(graphs) - 1) / 2)  # ms: overlapping curves side by side
            style = dict(color=GRAPH_COLOURS[g], marker=GRAPH_MARKERS[g], ms=5, lw=1.4, label=f"{g} graph")
            axes[0, col].plot(x + off, share, **style)
            med = np.array([v[0] for v in stats])
            yerr = None if stats[0][1] is None else np.array([[v[0] - v[1] for v in stats], [v[2] - v[0] for v in stats]])
            axes[1, col].errorbar(x + off, med, yerr=yerr, capsize=2, **style)
            top = max(top, 1.2 * max(v[2] if v[2] is not None else v[0] for v in stats))
        if not any(n_failed(by[(s, g, t)]) for g in graphs for t in delays):
            axes[0, col].text(0.5, 0.5, "no run fails on any graph at any delay", transform=axes[0, col].transAxes,
                              ha="center", va="center", fontsize=10, color="0.3")
        axes[0, col].set_title(s, fontsize=11)
        axes[0, col].set_ylim(-5, 105)
        axes[0, col].set_ylabel("runs in which some follower failed [%]")
        axes[1, col].set_yscale("log")
        axes[1, col].set_ylim(1, top)
        _log_ticks(axes[1, col])
        axes[1, col].set_ylabel("worst follower's RMS error, last 10 s [mm]\n(median, 95 % interval)")
        axes[1, col].set_xlabel("delay on every link [ms]\n(control periods it waits)")
        rate = by[(s, graphs[0], delays[0])][0]["setting"]["rate_hz"]
        for ax in axes[:, col]:
            ax.set_xticks(x, [f"{v:.0f}\n({periods(t, rate)})" for v, t in zip(x, delays)])
            ax.grid(True, which="both", color="0.92")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(graphs), fontsize=10, frameon=False)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    _save(fig, path)


def _log_ticks(ax: Any) -> None:
    """Plain numbers (1, 2, 5, 10, ...) on a log axis instead of powers of ten."""
    lo, hi = ax.get_ylim()
    ticks = [m * 10 ** e for e in range(-3, 5) for m in (1, 2, 3, 5) if lo <= m * 10 ** e <= hi]
    ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
    ax.minorticks_off()


def _save(fig: Any, path: Path) -> None:
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)


EXPERIMENTS: dict[str, Experiment] = {
    "convergence": Experiment("1. Convergence and steady state", ("convergence", "convergence_leader_follower"),
                              convergence_section, convergence_figure,
                              "The worst follower's RMS error over the last 10 s, per formation and controller"),
    "string": Experiment("2. String stability", ("string", "string_leader_follower"), string_section, string_figure,
                         "Each follower's RMS and peak error along the string"),
    "stuck": Experiment("3. A follower fails", ("stuck", "stuck_leader_follower"), stuck_section, stuck_figure,
                        "Each follower's own error over time with follower 3 stuck from 30 s, and the nearest robot "
                        "to it"),
    "lambda": Experiment("4. Regularization under consensus", ("lambda", "lambda_leader_follower"), lambda_section,
                         lambda_figure, "Failed runs and RMS error against λ"),
    "delay": Experiment("5. Communication delay", ("delay", "delay_unnormalized", "delay_loss"), delay_section,
                        delay_figure, "Failed runs and RMS error against the delay on every link, per graph"),
}


# -- the page --------------------------------------------------------------------------------------

def markdown(results: dict[str, dict[str, list]], specs: dict[str, dict[str, Any]], figures: dict[str, str],
             findings: list[str]) -> str:
    seeds = sorted({len(spec["seeds"]) if isinstance(spec["seeds"], list) else int(spec["seeds"]) for spec in specs.values()})
    lines = [
        "# Consensus against leader-follower: the experiments of issue 14",
        "",
        "Written by `scripts/consensus_experiments.py` from the sweep files of `examples/consensus/` named below "
        "(every choice's source is in the files' comments), on the numpy engine, "
        f"{' or '.join(str(s) for s in seeds)} seeds a point. Every run: the regularized SNPD with the paper's "
        "parameters, the default camera (100 ms latency, 1 % of frames dropped) and, unless a table says otherwise, "
        "its measured noise (0.7 mm, 0.003 rad); the consensus controller with every follower pinned and "
        "normalized (the defaults, [consensus.md](consensus.md))"
        + ("; experiment 5 also runs it unnormalized at 1 frame (33 ms) of camera latency" if "delay" in results else "")
        + ". A follower's error: its offset point's distance "
        "from its place in the lead robot's frame (in a chain, from its place behind the robot in front). Medians "
        "over the seeds with their 95 % distribution-free interval in brackets (order statistics: with 20 seeds "
        "the 6th and 15th smallest; none with too few seeds). "
        f"{sum(len(r) for exp in results.values() for r in exp.values())} runs; "
        + ("every file is run whole (no grid point, seed or second was cut for run time)."
           if all(spec == spec_of(name) for name, spec in specs.items())
           else "the files are cut (a quick look: fewer seeds, shorter runs or fewer grid points than they say)."),
        "",
    ]
    if findings:
        lines += ["## What they show", ""] + findings + [""]
    for name, exp in EXPERIMENTS.items():
        if name not in results:
            continue
        files = ", ".join(f"`examples/consensus/{f}.yaml`" for f in exp.files)
        lines += [f"## {exp.title}", "", f"Files: {files}.", ""]
        if name in figures:
            lines += [f"![{exp.caption}]({figures[name]})", ""]
        lines += exp.section(results[name])
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="consensus_experiments.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for the runs' numbers (one NAME.json per sweep file)")
    ap.add_argument("--markdown", type=Path, help="write the page here (default OUT/consensus_experiments.md)")
    ap.add_argument("--figures", type=Path, help="write the figures into this folder (default OUT), linked from the page")
    ap.add_argument("--only", nargs="+", metavar="NAME", help=f"only these experiments: {', '.join(EXPERIMENTS)}")
    ap.add_argument("--duration", type=float, help="shorten every run to this many seconds (a quick look)")
    ap.add_argument("--seeds", type=int, help="this many seeds per point instead of the files' 20 (a quick look)")
    ap.add_argument("--quick", action="store_true",
                    help=f"a small grid: {QUICK_SEEDS} seeds, {QUICK_DURATION:g} s runs, the first path only, "
                         "λ 0 and 0.001 only, link delays 0 and 0.1 s only (the smoke test)")
    args = ap.parse_args(argv)
    check_names(ap, "--only", args.only, EXPERIMENTS, "experiment")
    check_quick_look(ap, args.duration, args.seeds)
    out = Path(args.out)
    cut = dict(duration=args.duration, seeds=args.seeds, quick=args.quick)
    md = args.markdown or out / "consensus_experiments.md"
    fig_dir = args.figures or out
    results, specs, figures = {}, {}, {}
    for name in args.only or EXPERIMENTS:
        exp = EXPERIMENTS[name]
        results[name] = {f: run(f, out, **cut) for f in exp.files}
        specs.update({f: spec_of(f, **cut) for f in exp.files})
        png = fig_dir / f"experiments_{name}.png"
        exp.figure(results[name], png)
        figures[name] = Path(os.path.relpath(png.resolve(), md.parent.resolve())).as_posix()
        print(f"wrote {png}")
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(markdown(results, specs, figures, findings(results)))
    print(f"wrote {md}")
    return 0


def _median_mm(values: Sequence[float]) -> float:
    return 1000 * float(np.median(values))


def _span(values: Sequence[float], unit: str = " mm", digits: int = 1) -> str:
    """``lo–hi unit`` of the values as the tables print them (one value: itself)."""
    lo, hi = (f"{v:.{digits}f}" for v in (min(values), max(values)))
    return f"{lo}{unit}" if lo == hi else f"{lo}–{hi}{unit}"


def findings(results: dict[str, dict[str, list]]) -> list[str]:
    """The page's summary, one bullet per experiment run, every number from the runs and printed as
    the tables print it (medians over the seeds)."""
    out = []
    if "convergence" in results:
        by = {k: v for k, v in points(sum(results["convergence"].values(), [])).items()}
        med: dict[tuple[str, str, float], list[float]] = {}
        settle: dict[str, list[float]] = {}
        never: dict[str, list[str]] = {}
        w1: dict[float, list[float]] = {}
        lower = []  # consensus points: is the x4 error below the x1 one?
        for runs in by.values():
            pt, ctl = runs[0]["point"], runs[0]["controller"]
            med.setdefault((ctl, pt["path"]["kind"], pt["camera.noise_xy"]), []).append(_median_mm([worst(r, "rms_m") for r in runs]))
            if ctl.startswith("consensus"):
                w1.setdefault(pt["camera.noise_xy"], []).extend(float(np.mean([f["w1_x"] for f in r["followers"]])) for r in runs)
            times = [math.inf if worst(r, "settling_s") is None else worst(r, "settling_s") for r in runs]
            if pt["path"]["kind"] == "circle" and pt["camera.noise_xy"] == 0.0007:
                if math.isinf(float(np.median(times))):
                    never.setdefault(ctl, []).append(formation_label(pt["formation"]).split(",")[0])
                else:
                    settle.setdefault(ctl, []).append(float(np.median(times)))
        tighter = []  # per point of the leader-follower file: is its error below every consensus graph's?
        for key, runs in by.items():
            pt, ctl = runs[0]["point"], runs[0]["controller"]
            if ctl == "leader-follower":
                rivals = [v for v in by.values() if v[0]["point"] == pt and v[0]["controller"] != ctl]
                tighter.append(all(_median_mm([worst(r, "rms_m") for r in runs]) < _median_mm([worst(r, "rms_m") for r in v])
                                   for v in rivals))
            if ctl.startswith("consensus") and pt["camera.noise_xy"] == 0.0028:
                twin = json.dumps([ctl, {**pt, "camera.noise_xy": 0.0007, "camera.noise_theta": 0.003}], sort_keys=True)
                if twin in by:
                    lower.append(_median_mm([worst(r, "rms_m") for r in runs]) < _median_mm([worst(r, "rms_m") for r in by[twin]]))
        ctls = sorted({k[0] for k in med}, key=lambda c: CONTROLLER_ORDER.get(c, 9))
        x1 = {c: sum((med[k] for k in med if k[0] == c and k[2] == 0.0007), []) for c in ctls}
        x4 = {c: sum((med[k] for k in med if k[0] == c and k[2] == 0.0028), []) for c in ctls}
        tails = [runs for runs in by.values() if runs[0]["point"]["path"]["kind"] == "figure_eight"
                 and runs[0]["point"]["formation"]["shape"] == "column"]
        tail_failed = sum(any(f["failure_s"] is not None for f in r["followers"]) for runs in tails for r in runs)
        out.append(
            "* **Convergence and steady state** (experiment 1): leader-follower holds the formation more tightly than "
            f"consensus on every graph at {sum(tighter)} of {len(tighter)} points (formation, path, noise). "
            "At the measured noise the worst follower's RMS error over the last 10 s is "
            + "; ".join(f"{c} {_span(x1[c])}" for c in ctls)
            + " (medians, over the formations and paths). On the circle the formations settle under 2 cm in "
            + "; ".join(f"{c} {_span(settle[c], ' s')}" + (f" (the {', '.join(never[c])} never)" if c in never else "")
                        for c in ctls if c in settle)
            + f". Four times the camera noise lowers the steady error under consensus at {sum(lower)} of its "
            f"{len(lower)} points ("
            + "; ".join(f"{c} {_span(x4[c])}" for c in ctls if c != "leader-follower")
            + "): with more noise the EKF ends at higher gains (the x neuron's final w1, the followers' mean, median "
            f"{float(np.median(w1[0.0007])):.2f} at x1 and {float(np.median(w1[0.0028])):.2f} at x4 noise over the consensus runs), "
            "and the steady error is a lag that a higher gain shrinks."
            + (f" The line of five does not fit the figure eight: some follower fails in {tail_failed} of "
               f"{sum(len(r) for r in tails)} runs there, over all the controllers." if tails else ""))
    if "string" in results:
        data = strings(results["string"])
        parts = []
        for label, by in data.items():
            if "circle" not in label:
                continue
            for ctl, runs in by.items():
                n = len(runs[0]["followers"])
                rms = [_median_mm([r["followers"][j]["rms_half_m"] for r in runs]) for j in range(n)]
                peak = [_median_mm([r["followers"][j]["peak_half_m"] for r in runs]) for j in range(n)]
                if ctl == "leader-follower, chain":
                    parts.append(f"as a chain the RMS error goes {' → '.join(f'{v:.1f}' for v in rms)} mm and the peak "
                                 f"{' → '.join(f'{v:.1f}' for v in peak)} mm from the first follower to the tail ({failed(runs)} runs fail)")
                elif ctl.startswith("consensus"):
                    parts.append(f"{ctl} {_span(rms)} RMS, {_span(peak)} peak along the whole line")
        three = next((by for label, by in data.items() if "figure eight" in label), None)
        extra = ""
        if three:
            chain = three.get("leader-follower, chain")
            n = len(chain[0]["followers"]) if chain else 0
            if chain:
                rms = [_median_mm([r["followers"][j]["rms_half_m"] for r in chain]) for j in range(n)]
                fails = [f["failure_s"] for r in chain for f in r["followers"] if f["failure_s"] is not None]
                when = f" (its followers' failures at a median {float(np.median(fails)):.1f} s)" if fails else ""
                extra = (f" The README's chain of three on the figure eight: {' → '.join(f'{v:.1f}' for v in rms)} mm RMS as a "
                         f"chain{when}; without the chain (consensus, or "
                         "every follower following the lead robot) the third place is 1.8 m behind the lead robot in its "
                         "frame, and it swings through the eight's turns faster than the robot can follow. Failed there: "
                         + "; ".join(f"{c} {failed(r)}" for c, r in three.items()) + ".")
        line = ("the line of five on the circle: " + "; ".join(parts) + ". ") if parts else ""
        out.append("* **String stability** (experiment 2): " + line + extra.strip())
    if "stuck" in results:
        by = stuck_runs(results["stuck"])
        one = next(iter(by.values()))[0]
        k, n = one["stuck"]["robot"], len(one["followers"])
        healthy = [j for j in range(n) if j != k - 1]
        behind = [j for j in healthy if j >= k]

        def m(ctl: str, fn: Callable[[dict[str, Any]], float], scale: float = 1000.0, digits: int = 1) -> str:
            return f"{scale * float(np.median([fn(r['stuck']) for r in by[ctl]])):.{digits}f}"

        close = (lambda x: x["closest_to_stuck_m"])
        parts = []
        if "leader-follower" in by:
            parts.append(f"with every follower following the lead robot the healthy ones keep formation "
                         f"({m('leader-follower', lambda x: max(x['rms_after_m'][j] for j in healthy))} mm RMS after the stop), "
                         f"but the robots behind drive through the stuck one (closest {m('leader-follower', close, 1.0, 3)} m, "
                         f"{sum(close(r['stuck']) < COLLISION_M for r in by['leader-follower'])} of {len(by['leader-follower'])} runs collide)")
        if "leader-follower, chain" in by:
            c = "leader-follower, chain"
            parts.append(f"as a chain the followers behind stop behind it (closest {m(c, close, 1.0, 3)} m, "
                         f"{sum(close(r['stuck']) < COLLISION_M for r in by[c])} of {len(by[c])} runs collide) and are "
                         f"left {m(c, lambda x: max(x['place_final_m'][j] for j in behind))} mm from their places")
        cons = [c for c in by if c.startswith("consensus")]
        if cons:
            parts.append("under consensus the stuck robot pulls the others towards it: at the end the "
                         "followers behind are " + "; ".join(f"{c.split(', ')[1]} {m(c, lambda x: max(x['place_final_m'][j] for j in behind))} mm"
                                                              for c in cons)
                         + " from their places, healthy followers fail in "
                         + ", ".join(failed(by[c], healthy) for c in cons) + " runs, and the others still pass within "
                         + _span([float(m(c, close, 1.0, 3)) for c in cons], " m", 3) + " of it")
        out.append(f"* **A follower fails** (experiment 3), follower {k} of the line of five stuck from "
                   f"{one['stuck']['start_s']:g} s: " + "; ".join(parts) + ". Consensus has no notion of a failed "
                   "neighbour: every link to the stuck robot is a pull towards it.")
    if "lambda" in results:
        by = lambda_runs(results["lambda"])
        ctls = sorted({k[0] for k in by}, key=lambda c: CONTROLLER_ORDER.get(c, 9))
        noises, lams = sorted({k[1] for k in by}), sorted({k[2] for k in by})

        def n_failed(c: str, n: float, lam: float) -> int:
            return sum(first_failure(r) is not None for r in by[(c, n, lam)])

        safe = {c: [lam for lam in lams if all(n_failed(c, n, lam) == 0 for n in noises)] for c in ctls}
        zero = "; ".join(f"{c} " + ", ".join(f"{n_failed(c, n, lams[0])}/{len(by[(c, n, lams[0])])} at "
                                             f"{noise_label({'camera.noise_xy': n})}" for n in noises) for c in ctls)
        ok = "; ".join(f"{c} " + (f"at λ = {', '.join(f'{lam:g}' for lam in safe[c])}" if safe[c] else "at no λ") for c in ctls)
        duration = next(iter(by.values()))[0]["duration_s"]
        top = {c: Counter(min((f for f in r["followers"] if f["failure_s"] is not None), key=lambda f: f["failure_s"])["reason"]
                          for n in noises for r in by[(c, n, lams[-1])] if first_failure(r) is not None) for c in ctls}
        total = {c: sum(len(by[(c, n, lams[-1])]) for n in noises) for c in ctls}
        too_much = "; ".join(f"{c} " + (", ".join(f"{v} of {total[c]} ({k})" for k, v in top[c].items()) if top[c] else f"0 of {total[c]}")
                             for c in ctls)
        out.append(f"* **Regularization under consensus** (experiment 4), the wedge of four: unregularized (λ = {lams[0]:g}) "
                   f"the runs that fail within {duration:g} s are {zero}. No run fails at any of the noise levels: {ok}. "
                   f"Failed at λ = {lams[-1]:g}, over the noise levels, and why: {too_much}"
                   + (". Never converged: the leak holds the gains so low that the error never falls under 2 cm."
                      if any("never converged" in top[c] for c in ctls) else "."))
    if "delay" in results:
        out.append(delay_finding(results["delay"]))
    return out


def _and(words: Sequence[str]) -> str:
    return words[0] if len(words) == 1 else f"{', '.join(words[:-1])} and {words[-1]}"


def delay_finding(study: dict[str, list[dict[str, Any]]]) -> str:
    """Experiment 5's bullet: per setting, which graphs never fail, and the failures of the others
    against the delay with the failed runs' mode."""
    by = delay_runs(study)
    settings = list(dict.fromkeys(k[0] for k in by))
    graphs = sorted({k[1] for k in by}, key=GRAPH_ORDER.get)
    delays = sorted({k[2] for k in by})
    parts = []
    for s in settings:
        name = f"{s[0].upper()}{s[1:]}"
        calm = [g for g in graphs if not any(n_failed(by[(s, g, t)]) for t in delays)]
        if len(calm) == len(graphs):
            rms = [1000 * float(np.median([worst(r, "rms_m") for r in by[(s, g, t)]])) for g in graphs for t in delays]
            parts.append(f"{name}: no run fails on any graph at any delay, and the worst follower's RMS error stays "
                         f"{_span(rms)}")
            continue
        text = f"{name}: " + (f"the {_and(calm)} graph{'s' if len(calm) > 1 else ''} never fail{'' if len(calm) > 1 else 's'}; "
                              if calm else "")
        rest = []
        for g in graphs:
            if g in calm:
                continue
            runs = [by[(s, g, t)] for t in delays]
            bad = [r for rs in runs for r in rs if first_failure(r) is not None]
            modes = Counter(dominant_mode(r) for r in bad).most_common()
            rest.append(f"the {g} graph's failed runs from {delays[0]:g} to {delays[-1]:g} s are "
                        + " → ".join(f"{n_failed(rs)}/{len(rs)}" for rs in runs) + " (their strongest mode: "
                        + ", ".join(f"λ {_lam(m)} in {c}" for m, c in modes) + ")")
        parts.append(text + "; ".join(rest))
    return ("* **Communication delay** (experiment 5), the wedge of four, every link late by 0 to "
            f"{delays[-1]:g} s. " + ". ".join(parts) + ". The failures are not monotonic in the delay: the late "
            "neighbours' term gives each mode of the graph a phase lag and a gain that turn with ωτ (the section's "
            "mode table), whereas Olfati-Saber & Murray's bound, for one delay on both sides of each link, would put "
            "every delay here in its stable range.")

if __name__ == "__main__":
    sys.exit(main())
