"""Aggregate statistics and figures of a sweep's ``results.csv``.

Rows are grouped by their swept parameters (every column between ``seed`` and the metrics); each
group gets its run count, failure fraction, failure-time quantiles and, for the main metrics, the
mean with a 95 % confidence interval (Student t). Figures plot them against the first swept
parameter (lambda in the preset), one line per value of the others, with the interval as a band.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = ["read_results", "aggregate", "write_aggregate", "plot_sweep", "t_quantile"]

MEAN_METRICS = ("final_w1_x", "final_w1_y", "final_w2_x", "rms_error_last_10s_m", "saturation_last_10s", "saturation_all")
FIRST_METRIC = "final_w1_x"


def _t_central(t: float, dof: int) -> float:
    """P(|T| < t) for Student's t with an integer number of degrees of freedom
    (Abramowitz & Stegun 26.7.3 and 26.7.4: finite sums in cos(theta), theta = atan(t / sqrt(dof)))."""
    theta = math.atan(t / math.sqrt(dof))
    c2, s = math.cos(theta) ** 2, math.sin(theta)
    if dof % 2 == 1:
        term, total = math.cos(theta), 0.0
        total = term if dof > 1 else 0.0
        for k in range(3, dof - 1, 2):
            term *= c2 * (k - 1) / k
            total += term
        return 2.0 / math.pi * (theta + s * total)
    term, total = 1.0, 1.0
    for k in range(2, dof - 1, 2):
        term *= c2 * (k - 1) / k
        total += term
    return s * total


def t_quantile(p: float, dof: int) -> float:
    """Student t quantile for an integer number of degrees of freedom, by bisection on the exact
    distribution function (the normal quantile above 1000 degrees of freedom)."""
    if not 0.5 <= p < 1:
        raise ValueError(f"p={p!r}: must be in [0.5, 1)")
    target = 2 * p - 1
    if dof > 1000:
        dof = 1000
    lo, hi = 0.0, 1.0
    while _t_central(hi, dof) < target:
        hi *= 2
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _t_central(mid, dof) < target else (lo, mid)
    return 0.5 * (lo + hi)


def read_results(path: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """``(swept parameter columns, rows)`` of a results.csv; empty cells become None."""
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = list(reader.fieldnames or [])
        rows = [{k: (None if v == "" else float(v)) for k, v in row.items()} for row in reader]
    params = cols[cols.index("seed") + 1: cols.index(FIRST_METRIC)]
    return params, rows


def aggregate(params: Sequence[str], rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[p] for p in params), []).append(r)
    out = []
    for key in sorted(groups, key=lambda k: tuple(-math.inf if v is None else v for v in k)):
        g = groups[key]
        n = len(g)
        ft = np.array([r["failure_time_s"] for r in g if r["failure_time_s"] is not None], dtype=float)
        row: dict[str, Any] = dict(zip(params, key))
        row.update(n=n, failure_fraction=float(np.mean([r["failed"] for r in g])),
                   failure_time_median_s=float(np.median(ft)) if ft.size else None,
                   failure_time_q25_s=float(np.quantile(ft, 0.25)) if ft.size else None,
                   failure_time_q75_s=float(np.quantile(ft, 0.75)) if ft.size else None)
        for m in MEAN_METRICS:
            vals = np.array([r[m] for r in g if r[m] is not None], dtype=float)
            mean = float(vals.mean()) if vals.size else None
            half = float(t_quantile(0.975, vals.size - 1) * vals.std(ddof=1) / math.sqrt(vals.size)) if vals.size > 1 else None
            row[f"{m}_mean"], row[f"{m}_ci95"] = mean, half
        out.append(row)
    return out


def write_aggregate(agg: Sequence[dict[str, Any]], path: str | Path) -> Path:
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(agg[0]))
        w.writeheader()
        for row in agg:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return path


def _short(name: str) -> str:
    return {"controller.neuron.lam": "lambda", "camera.noise_theta": "yaw noise [rad]",
            "camera.noise_xy": "xy noise [m]", "controller.neuron.eta": "eta"}.get(name, name)


def _series(agg, params, x):
    others = [p for p in params if p != x]
    lines: dict[tuple, list[dict[str, Any]]] = {}
    for row in agg:
        lines.setdefault(tuple(row[p] for p in others), []).append(row)
    for key, rows in lines.items():
        rows.sort(key=lambda r: r[x])
        label = ", ".join(f"{_short(p)} = {v:g}" for p, v in zip(others, key)) or "all"
        yield label, rows


def _xscale(ax, xs: np.ndarray) -> None:
    pos = xs[xs > 0]
    if xs.size and (xs == 0).any() and pos.size and pos.max() / pos.min() > 20:
        # zero and several decades: linear up to the smallest positive value, logarithmic above
        ax.set_xscale("symlog", linthresh=float(pos.min()), linscale=0.5)
        ax.set_xlim(-0.2 * float(pos.min()), 1.3 * float(pos.max()))
    elif pos.size == xs.size and pos.size and pos.max() / pos.min() > 20:
        ax.set_xscale("log")


def plot_sweep(agg: Sequence[dict[str, Any]], params: Sequence[str], out_dir: str | Path, duration: float | None = None) -> list[Path]:
    """Figures of the aggregated sweep against its first swept parameter."""
    out_dir = Path(out_dir)
    if not params:
        return []
    x = params[0]
    xs = np.array(sorted({row[x] for row in agg}), dtype=float)
    paths = []

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.2))
    for i, (label, rows) in enumerate(_series(agg, params, x)):
        xv = np.array([r[x] for r in rows])
        a1.plot(xv, [r["failure_fraction"] for r in rows], "o-", color=f"C{i}", label=label)
        med = np.array([np.nan if r["failure_time_median_s"] is None else r["failure_time_median_s"] for r in rows])
        lo = np.array([np.nan if r["failure_time_q25_s"] is None else r["failure_time_q25_s"] for r in rows])
        hi = np.array([np.nan if r["failure_time_q75_s"] is None else r["failure_time_q75_s"] for r in rows])
        a2.plot(xv, med, "o-", color=f"C{i}", label=label)
        a2.fill_between(xv, lo, hi, color=f"C{i}", alpha=0.2)
    a1.set_ylabel("fraction of runs that fail")
    a1.set_ylim(-0.03, 1.03)
    a2.set_ylabel("failure time of failing runs [s]\n(median, band: quartiles)")
    if duration:
        a2.set_ylim(0, duration)
    for ax in (a1, a2):
        ax.set_xlabel(_short(x))
        _xscale(ax, xs)
        ax.grid(alpha=0.3)
    a1.legend(fontsize=8)
    fig.suptitle("Where the SNPD fails")
    paths.append(_save(fig, out_dir / f"failure_vs_{_slug(x)}.png"))

    for metric, ylabel, log in (("final_w1_x", "final $w_1$ of the $u_x$ neuron", True),
                                ("saturation_last_10s", "saturated share of the last 10 s", False),
                                ("rms_error_last_10s_m", "RMS error, last 10 s [m]", True)):
        fig, ax = plt.subplots(figsize=(6.5, 4.2))
        for i, (label, rows) in enumerate(_series(agg, params, x)):
            xv = np.array([r[x] for r in rows])
            m = np.array([np.nan if r[f"{metric}_mean"] is None else r[f"{metric}_mean"] for r in rows])
            h = np.array([np.nan if r[f"{metric}_ci95"] is None else r[f"{metric}_ci95"] for r in rows])
            ax.plot(xv, m, "o-", color=f"C{i}", label=label)
            ax.fill_between(xv, m - h, m + h, color=f"C{i}", alpha=0.2)
        ax.set_xlabel(_short(x))
        ax.set_ylabel(ylabel + "\n(mean, band: 95 % CI)")
        _xscale(ax, xs)
        if log:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        paths.append(_save(fig, out_dir / f"{metric}_vs_{_slug(x)}.png"))

    if len(params) >= 2:
        y = params[1]
        ys = sorted({row[y] for row in agg})
        grid = np.full((len(ys), len(xs)), np.nan)
        for row in agg:
            grid[ys.index(row[y]), int(np.searchsorted(xs, row[x]))] = row["failure_fraction"]
        fig, ax = plt.subplots(figsize=(7, 3.8))
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="Reds", vmin=0, vmax=1)
        ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
        ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
        ax.set_xlabel(_short(x))
        ax.set_ylabel(_short(y))
        for (i, j), v in np.ndenumerate(grid):
            if np.isfinite(v):
                ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=8, color="k" if v < 0.6 else "w")
        fig.colorbar(im, ax=ax, label="fraction of runs that fail")
        paths.append(_save(fig, out_dir / "failure_heatmap.png"))
    return paths


def _slug(name: str) -> str:
    return name.replace("controller.neuron.", "").replace(".", "_")


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=140)
    plt.close(fig)
    return path
