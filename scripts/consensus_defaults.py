"""Issue 14: which consensus graph, pinning and normalization settle at the default camera?

Runs the sweeps of ``examples/consensus/`` (per formation: every graph preset x pinning all / first
x ``consensus.normalize`` false / true at 1, 2 and 3 frames of latency, and the leader-follower
controller as the reference) on the numpy engine, 20 seeds a point, and writes one markdown table
per formation, every number from the runs. The runs are those of ``snpd sweep --config FILE
--engine numpy`` (the sweep's expansion and :func:`snpd.experiments.batch.run_batch`), but the
table needs every follower's saturated share, which a sweep's ``results.csv`` does not hold (it has
the first follower's metrics and the formation's worst errors): each file's per-run, per-follower
metrics are kept in ``--out/NAME.json``, and
a file there for the same sweep is read again, not rerun. ``--duration``, ``--seeds``,
``--latencies`` and ``--graphs`` shorten the study (a quick look and the tests); the published
page uses the files as they are.

Per run: *failed*, some follower failed (:mod:`snpd.experiments.metrics`: saturated more than half
of a 5 s window after converging, or never under 0.02 m); the *RMS error* of the last 10 s, of the
worst follower; the *saturated* share of the last 10 s, the followers' mean. Per point: the number
failed, the median RMS error over all seeds with its 95 % distribution-free interval (order
statistics of the binomial: with 20 seeds the 6th and 15th smallest, coverage 95.9 %), and the
median saturated share.

    PYTHONPATH=src python scripts/consensus_defaults.py --out runs/consensus --markdown docs/consensus.md \\
        --figure docs/figures/consensus/consensus_defaults.png   # the published page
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
from typing import Any, Sequence

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))  # the package of this tree, whatever PYTHONPATH says (a relative one, another tree)
sys.path.insert(0, str(ROOT / "scripts"))  # sensitivity.py's option checks, when loaded from elsewhere (the tests)
from sensitivity import check_names, check_quick_look  # noqa: E402

SWEEPS = ROOT / "examples" / "consensus"
# formation -> (title, its consensus sweep, its leader-follower reference sweep)
FORMATIONS = {
    "wedge4": ("Wedge of four (spacing 0.3 m)", "wedge4", "wedge4_leader_follower"),
    "line5": ("Line of five (single file, 0.3 m apart)", "line5", "line5_leader_follower"),
}
LATENCY = "camera.latency_frames"
GRAPHS = ("complete", "ring", "line", "star")
WINDOW = "last_10s"
DEFAULT_LATENCY = 3  # camera.latency_frames' default (snpd.sim.measurement)
# failure reasons as the tables abbreviate them
REASONS = {"saturated": "sat.", "never converged": "n.c.", "diverged": "div.", "no measurements": "no meas."}


def median_interval(values: Sequence[float], confidence: float = 0.95) -> tuple[float, float | None, float | None]:
    """The median and its distribution-free ``confidence`` interval ``(x_(k), x_(n+1-k))`` (order
    statistics, 1-based), ``k`` the largest with ``P(Binomial(n, 1/2) < k) <= (1 - confidence)/2``;
    no interval (None, None) when even ``k = 1`` covers less. n = 20: k = 6 (P(B <= 5) = 0.021)."""
    v = sorted(float(x) for x in values)
    n = len(v)
    if not n:
        raise ValueError("median_interval needs at least one value")
    tail, k, cdf = (1 - confidence) / 2, 0, 0.0
    for i in range(n + 1):  # cdf = P(B <= i - 1) before adding P(B = i)
        if cdf + math.comb(n, i) / 2 ** n > tail:
            k = i  # P(B < i) <= tail, P(B <= i) > tail: x_(i) is the lower end
            break
        cdf += math.comb(n, i) / 2 ** n
    med = float(np.median(v))
    return (med, None, None) if k < 1 else (med, v[k - 1], v[n - k])


def _spec(name: str, duration: float | None, seeds: int | None, latencies: Sequence[int] | None,
          graphs: Sequence[str] | None) -> dict[str, Any]:
    data = yaml.safe_load((SWEEPS / f"{name}.yaml").read_text())
    if duration is not None:
        data["base"] = {**data["base"], "duration": duration}
    if seeds is not None:
        data["seeds"] = seeds
    if latencies is not None:
        data["grid"][LATENCY] = list(latencies)
    if graphs is not None and "consensus.graph" in data["grid"]:
        data["grid"]["consensus.graph"] = list(graphs)
    return data


def run(name: str, out: Path, **cut: Any) -> list[dict[str, Any]]:
    """The runs of one sweep file (cut as asked), read back from ``out/name.json`` if it holds this sweep."""
    from snpd.experiments.batch import run_batch
    from snpd.experiments.sweep import expand, load_sweep

    data = _spec(name, **cut)
    cache = out / f"{name}.json"
    if cache.is_file():
        stored = json.loads(cache.read_text())
        if stored["spec"] == data:
            return stored["runs"]
    runs, scenarios = expand(load_sweep(data))
    start = time.monotonic()
    summaries = run_batch(scenarios, engine="numpy")
    rows = []
    for r, summary in zip(runs, summaries):
        fs = summary["followers"]
        rms = [f["rms_error_m"][WINDOW] for f in fs]
        rows.append({
            "point": r.point, "seed": r.seed,
            "failed": any(f["failure_time_s"] is not None for f in fs),
            # why: the earliest failing follower's reason (snpd.experiments.metrics.FAILURE_REASONS)
            "reason": min(((f["failure_time_s"], f["failure_reason"]) for f in fs if f["failure_time_s"] is not None),
                          default=(None, None))[1],
            "rms_m": None if None in rms else max(rms),
            "saturated": float(np.mean([f["saturation_fraction"][WINDOW] for f in fs])),
        })
    out.mkdir(parents=True, exist_ok=True)
    cache.write_text(json.dumps({"spec": data, "runs": rows}, indent=1))
    print(f"{name}: {len(rows)} runs in {time.monotonic() - start:.0f} s", flush=True)
    return rows


def points(rows: list[dict[str, Any]]) -> dict[tuple, list[dict[str, Any]]]:
    """The runs of each sweep point, in the file's order, keyed by the point's values."""
    out: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        out.setdefault(tuple(row["point"].items()), []).append(row)
    return out


def cell(runs: list[dict[str, Any]]) -> str:
    """``failed (why) | RMS median [interval] | saturated`` of one point."""
    failed = sum(r["failed"] for r in runs)
    counts = Counter(r["reason"] for r in runs if r["failed"])
    why = " (" + ", ".join(f"{REASONS[k]}" if len(counts) == 1 else f"{REASONS[k]} {n}" for k, n in counts.most_common()) + ")" \
        if counts else ""
    rms = [r["rms_m"] for r in runs if r["rms_m"] is not None]
    if rms:
        med, lo, hi = median_interval(rms)
        band = f" [{1000 * lo:.1f}, {1000 * hi:.1f}]" if lo is not None else ""
        text = f"{1000 * med:.1f}{band}"
    else:
        text = "-"
    sat = f"{100 * float(np.median([r['saturated'] for r in runs])):.0f} %"
    return f"{failed}/{len(runs)}{why} | {text} | {sat}"


def table(title: str, consensus: list[dict[str, Any]], reference: list[dict[str, Any]]) -> list[str]:
    lat = sorted({r["point"][LATENCY] for r in consensus + reference})
    head = "| controller | graph | pinning | normalize | " + " | ".join(
        f"{n} fr: failed | {n} fr: RMS [mm] | {n} fr: sat." for n in lat) + " |"
    lines = [f"## {title}", "", head, "|" + "---|" * (4 + 3 * len(lat))]
    rows: dict[tuple, dict[int, list]] = {}
    for key, runs in points(reference).items():
        p = dict(key)
        label = ("leader-follower", "chain" if p.get("formation.chain") else "(all follow robot 0)", "-", "-")
        rows.setdefault(label, {})[p[LATENCY]] = runs
    for key, runs in points(consensus).items():
        p = dict(key)
        label = ("consensus", p["consensus.graph"], p["consensus.pinning"], str(p["consensus.normalize"]).lower())
        rows.setdefault(label, {})[p[LATENCY]] = runs
    for label, by_lat in rows.items():
        lines.append("| " + " | ".join(label) + " | " + " | ".join(cell(by_lat[n]) for n in lat) + " |")
    return lines + [""]


def settled(consensus: list[dict[str, Any]], latency: int) -> list[tuple[float, str]]:
    """The consensus points that settle at ``latency`` frames (no run failed, the median saturated
    share 0), as ``(median RMS [m], "graph / pinning / normalize")``, the smallest error first."""
    out = []
    for key, runs in points(consensus).items():
        p = dict(key)
        if p[LATENCY] != latency or any(r["failed"] for r in runs) or float(np.median([r["saturated"] for r in runs])) > 0:
            continue
        label = f"{p['consensus.graph']} / {p['consensus.pinning']} / {str(p['consensus.normalize']).lower()}"
        out.append((float(np.median([r["rms_m"] for r in runs])), label))
    return sorted(out)


def defaults_section(study: dict[str, tuple[list, list]], latency: int) -> list[str]:
    """What settles at the default latency, per formation, and the defaults in code."""
    from snpd.control.graphs import ConsensusSpec

    spec = ConsensusSpec()
    mine = f"{spec.graph.preset} / {spec.pinning} / {str(spec.normalize).lower()}"
    lines = [f"## At the default latency ({latency} frames)", "",
             "Settled (no run failed, the median saturated share 0 %), graph / pinning / normalize by median RMS:", ""]
    for name, (cons, ref) in study.items():
        found = settled(cons, latency)
        ranked = ", ".join(f"{label} {1000 * rms:.1f} mm" for rms, label in found) or "none"
        lead = [float(np.median([r["rms_m"] for r in runs])) for key, runs in points(ref).items()
                if dict(key)[LATENCY] == latency and not dict(key).get("formation.chain")]
        lf = f"; leader-follower {1000 * lead[0]:.1f} mm" if lead else ""
        lines.append(f"* {FORMATIONS[name][0]}: {ranked}{lf}.")
    lines += ["", f"The defaults (`snpd.control.graphs.ConsensusSpec`, the README's configuration listing): {mine}.", ""]
    return lines


def markdown(study: dict[str, tuple[list, list]], duration: float, n_seeds: int, figure_link: str | None = None) -> str:
    lines = [
        "# Consensus controller: graph, pinning and normalization at the camera's latency (issue 14)",
        "",
        "Written by `scripts/consensus_defaults.py` from the sweeps in `examples/consensus/` (the sources of "
        "every choice are in the files' comments), on the numpy engine. Each point: "
        f"{n_seeds} seeds, {duration:g} s on a circle of radius 1.5 m at 0.1 m/s, the default camera noise "
        "(0.7 mm, 0.003 rad) and drops (1 %), at 1, 2 and 3 frames of latency (fr; 33, 67 and the default "
        "100 ms); the regularized SNPD with the paper's parameters.",
        "",
        "*failed*: runs in which some follower failed, and why (the earliest failing follower's reason, "
        "`snpd.experiments.metrics`): *sat.*, the commands saturated more than half of a 5 s window after "
        "converging; *n.c.*, never converged, the error never under 0.02 m. *RMS*: the worst follower's RMS formation error over the last "
        f"10 s, the median over all {n_seeds} runs and, in brackets, its 95 % distribution-free interval (order "
        "statistics; none with too few runs). *sat.*: the share of the last 10 s with the commands saturated, "
        "the followers' mean, median over the runs. *normalize* true divides each robot's consensus error by "
        "its in-degree plus pinning gain (`consensus.normalize`, `snpd.control.consensus`). pinning *all*: every "
        "follower hears the reference; *first*: robot 1 alone (the star's hub).",
        "",
    ]
    if figure_link:
        lines += [f"![The median RMS error against latency, every follower pinned]({figure_link})", ""]
    lats = {r["point"][LATENCY] for cons, _ in study.values() for r in cons}
    if DEFAULT_LATENCY in lats:
        lines += defaults_section(study, DEFAULT_LATENCY)
    for name, (cons, ref) in study.items():
        lines += table(FORMATIONS[name][0], cons, ref)
    return "\n".join(lines)


def figure(study: dict[str, tuple[list, list]], path: Path) -> Path:
    """Median RMS error against latency, one panel per formation: the leader-follower reference and
    every graph with every robot pinned, unnormalized and normalized (filled: no run failed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(study), figsize=(6.4 * len(study), 4.6), squeeze=False)
    colours = dict(zip(GRAPHS, ("C0", "C1", "C2", "C3")))
    for ax, (name, (cons, ref)) in zip(axes.flat, study.items()):
        series: dict[tuple, dict[int, list]] = {}
        for key, runs in points(ref).items():
            p = dict(key)
            series.setdefault(("leader-follower" + (" chain" if p.get("formation.chain") else ""), "k", "-"), {})[p[LATENCY]] = runs
        for key, runs in points(cons).items():
            p = dict(key)
            if p["consensus.pinning"] != "all":
                continue
            label = f"{p['consensus.graph']}, {'normalized' if p['consensus.normalize'] else 'unnormalized'}"
            style = (label, colours[p["consensus.graph"]], "-" if p["consensus.normalize"] else "--")
            series.setdefault(style, {})[p[LATENCY]] = runs
        for (label, colour, ls), by_lat in series.items():
            if label == "leader-follower chain":
                colour, ls = "0.5", ":"
            lat = sorted(by_lat)
            rms = [1000 * float(np.median([r["rms_m"] for r in by_lat[n]])) for n in lat]
            ok = [not any(r["failed"] for r in by_lat[n]) for n in lat]
            ax.plot(lat, rms, ls=ls, color=colour, lw=1.5, label=label)
            ax.scatter([n for n, o in zip(lat, ok) if o], [v for v, o in zip(rms, ok) if o], color=colour, s=30, zorder=3)
            ax.scatter([n for n, o in zip(lat, ok) if not o], [v for v, o in zip(rms, ok) if not o], facecolor="white",
                       edgecolor=colour, s=30, zorder=3)
        lat = sorted({r["point"][LATENCY] for r in cons})
        ax.set_xticks(lat, [f"{n}\n({1000 * n / 30:.0f} ms)" for n in lat])
        ax.set_yscale("log")
        ticks = [t for t in (1, 2, 5, 10, 20, 50, 100, 200, 500) if ax.get_ylim()[0] <= t <= ax.get_ylim()[1]]
        ax.set_yticks(ticks, [f"{t:g}" for t in ticks])
        ax.minorticks_off()
        ax.set_xlabel("camera latency [frames at 30 Hz]")
        ax.set_ylabel("worst follower's RMS error, last 10 s [mm]\n(median over the seeds)")
        ax.set_title(f"{FORMATIONS[name][0]}, every follower pinned", fontsize=11)
        ax.grid(True, which="both", color="0.9")
    seen: dict[str, Any] = {}  # every panel's lines once (the chain is the line's alone)
    for ax in axes.flat:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            seen.setdefault(lab, h)
    handles, labels = list(seen.values()), list(seen)
    handles.append(plt.Line2D([], [], ls="", marker="o", markerfacecolor="white", markeredgecolor="k"))
    labels.append("some run failed")
    fig.legend(handles, labels, loc="center right", fontsize=9, frameon=False)
    fig.tight_layout(rect=(0, 0, 0.8, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="consensus_defaults.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="folder for the runs' metrics (one NAME.json per sweep file)")
    ap.add_argument("--markdown", type=Path, help="write the tables here (default OUT/consensus.md)")
    ap.add_argument("--figure", type=Path, help="write the figure here (PNG; default OUT/consensus.png), linked from the page")
    ap.add_argument("--only", nargs="+", metavar="NAME", help=f"only these formations: {', '.join(FORMATIONS)}")
    ap.add_argument("--duration", type=float, help="shorten every run to this many seconds (a quick look)")
    ap.add_argument("--seeds", type=int, help="this many seeds per point instead of the files' 20 (a quick look)")
    ap.add_argument("--latencies", type=int, nargs="+", help="only these latencies, in frames (a quick look)")
    ap.add_argument("--graphs", nargs="+", help=f"only these graphs: {', '.join(GRAPHS)} (a quick look)")
    args = ap.parse_args(argv)
    check_names(ap, "--only", args.only, FORMATIONS, "formation")
    check_names(ap, "--graphs", args.graphs, GRAPHS, "graph")
    check_quick_look(ap, args.duration, args.seeds)
    for n in args.latencies or ():
        if n < 0:
            ap.error(f"--latencies={n!r}: must be whole frames >= 0")
    out = Path(args.out)
    cut = dict(duration=args.duration, seeds=args.seeds, latencies=args.latencies, graphs=args.graphs)
    study = {}
    for name in args.only or FORMATIONS:
        _, cons, ref = FORMATIONS[name]
        study[name] = (run(cons, out, **cut), run(ref, out, **cut))
    spec = _spec(FORMATIONS[next(iter(study))][1], **cut)
    duration, n_seeds = float(spec["base"]["duration"]), int(spec["seeds"])
    md = args.markdown or out / "consensus.md"
    png = args.figure or out / "consensus.png"
    print(f"wrote {figure(study, png)}")
    md.parent.mkdir(parents=True, exist_ok=True)
    md.write_text(markdown(study, duration, n_seeds, Path(os.path.relpath(png.resolve(), md.parent.resolve())).as_posix()))
    print(f"wrote {md}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
