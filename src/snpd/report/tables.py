"""Tables: the reproduction's comparison, and a sweep's per-point aggregates (``summary.csv``).

A sweep's rows (``results.csv``) are grouped by their swept parameters (every column between ``seed``
and the metrics); each group gets its run count, failure fraction with its 95 % Wilson score
interval (``failure_fraction_low``, ``failure_fraction_high``: not empty when every run agrees, as a
t-interval of the 0/1 values would be), failure-time quartiles and, for the main metrics, the mean
with the half-width of its 95 % Student-t interval (``_ci95``). A sweep of formations (results.csv
with the ``any_failed`` column: some run has several followers) gets the formation's aggregates
after them: ``any_failed_fraction`` (runs where some follower failed) with its Wilson interval
(``any_failed_fraction_low``, ``_high``), and the means of ``followers_failed`` and the worst
follower's windowed RMS error.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from snpd.report.keys import DEFAULT_WINDOW, last_key, sweep_last_key, window_key
from snpd.report.statistics import mean_ci, wilson_interval

__all__ = ["comparison_table", "read_results", "aggregate", "write_aggregate", "value_order", "MEAN_METRICS"]

# the per-point means of a sweep; {last} is the sweep's windowed key (snpd.report.keys)
MEAN_METRICS = ("final_w1_x", "final_w1_y", "final_w2_x", "rms_error_{last}_m", "saturation_{last}", "saturation_all")
FIRST_METRIC = "final_w1_x"
# a sweep of formations' per-point means (results.csv's formation columns), after MEAN_METRICS
FORMATION_MEANS = ("followers_failed", "worst_rms_error_{last}_m")
TEXT_COLUMNS = ("failure_reason",)


def _fmt(v: Any, spec: str = ".4f") -> str:
    if v is None:
        return "never"
    return format(v, spec)


def comparison_table(summaries: Mapping[str, dict[str, Any]]) -> str:
    """A short plain-text table of the key metrics, one column per variant."""
    first = next(iter(summaries.values()))
    last = last_key(first)  # the variants of one table share their metrics window
    span = f"last {first.get('last_window_s', DEFAULT_WINDOW):g} s"
    rows = [
        ("final w1 (x, y)", lambda s: f"{s['final_weights']['x'][0]:.2f}, {s['final_weights']['y'][0]:.2f}"),
        ("final w2 (x, y)", lambda s: f"{s['final_weights']['x'][1]:.3f}, {s['final_weights']['y'][1]:.3f}"),
        ("RMS error, all [m]", lambda s: _fmt(s["rms_error_m"]["all"])),
        (f"RMS error, {span} [m]", lambda s: _fmt(s["rms_error_m"][last])),
        (f"max error, {span} [m]", lambda s: _fmt(s[f"max_error_m_{last}"])),
        ("saturated, all", lambda s: f"{100 * s['saturation_fraction']['all']:.1f} %"),
        (f"saturated, {span}", lambda s: f"{100 * s['saturation_fraction'][last]:.1f} %"),
        ("failure time [s]", lambda s: _fmt(s["failure_time_s"], ".1f")),
    ]
    if any(sm.get("failure_reason") for sm in summaries.values()):  # why (snpd.experiments.metrics.failures)
        rows.append(("failure reason", lambda s: s.get("failure_reason") or "-"))
    # with several followers the rows above are follower 1's
    if any(len(sm.get("followers", [])) > 1 for sm in summaries.values()):
        rows += [
            (f"worst follower RMS, {span} [m]", lambda s: _fmt(max(f["rms_error_m"][last] or 0.0 for f in s["followers"]))),
            ("followers that fail", lambda s: f"{sum(f['failure_time_s'] is not None for f in s['followers'])} of {len(s['followers'])}"),
            ("closest robots [m]", lambda s: _fmt(s.get("min_distance_m"), ".3f")),
        ]
    labels = list(summaries)
    width = max(len(r[0]) for r in rows)
    colw = max(16, *(len(label) for label in labels))
    lines = [" " * width + "".join(f"  {label:>{colw}}" for label in labels)]
    for name, fn in rows:
        lines.append(f"{name:<{width}}" + "".join(f"  {fn(summaries[label]):>{colw}}" for label in labels))
    return "\n".join(lines)


def _cell(column: str, text: str) -> Any:
    """A results.csv cell: None if empty; the failure reason (a word, snpd.experiments.metrics.failures)
    and a swept parameter given as words (e.g. ``controller.leader_velocity: [commanded, estimated]``)
    stay text; every other cell is a number."""
    if text == "":
        return None
    if column in TEXT_COLUMNS:
        return text
    try:
        return float(text)
    except ValueError:
        return text


def value_order(v: Any) -> tuple[Any, ...]:
    """A sort key for a swept parameter's values: empty (null) first, then numbers, then lists of
    numbers (a per-robot value, as results.csv writes it: ``[[-0.01, 0.01], [0, 0]]``) by their
    numbers, then words, so a column that mixes them (``robot.wheel_limit: [null, firmware]``) sorts."""
    if v is None:
        return (0, -math.inf)
    if not isinstance(v, str):
        return (1, v)
    numbers = _list_numbers(v)
    return (2, numbers, v) if numbers is not None else (3, (), v)


def _list_numbers(text: str) -> tuple[float, ...] | None:
    """The numbers of a (nested) list written as text, in order; None if it is not one."""
    if not text.startswith("["):
        return None
    try:
        arr = np.asarray(json.loads(text), dtype=float)
    except (ValueError, TypeError):  # not JSON, ragged, or not numbers
        return None
    return tuple(float(x) for x in arr.ravel())


def read_results(path: str | Path) -> tuple[list[str], list[dict[str, Any]]]:
    """``(swept parameter columns, rows)`` of a results.csv, rows in run order; empty cells become None.

    results.csv grows in the order batches finish, which differs between runs with several workers:
    sorted by run id, the aggregates' sums (and so their last bits) do not depend on it."""
    with Path(path).open(newline="") as fh:
        reader = csv.DictReader(fh)
        cols = list(reader.fieldnames or [])
        rows = [{k: _cell(k, v) for k, v in row.items()} for row in reader]
    rows.sort(key=lambda r: r["run_id"])
    params = cols[cols.index("seed") + 1: cols.index(FIRST_METRIC)]
    return params, rows


def aggregate(params: Sequence[str], rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    last = sweep_last_key(rows[0]) if rows else window_key(DEFAULT_WINDOW)
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(r[p] for p in params), []).append(r)
    out = []
    for key in sorted(groups, key=lambda k: tuple(value_order(v) for v in k)):
        g = groups[key]
        n = len(g)
        ft = np.array([r["failure_time_s"] for r in g if r["failure_time_s"] is not None], dtype=float)
        row: dict[str, Any] = dict(zip(params, key))
        failed = sum(r["failed"] for r in g)
        row.update(n=n, failure_fraction=float(np.mean([r["failed"] for r in g])))
        row["failure_fraction_low"], row["failure_fraction_high"] = wilson_interval(failed, n)
        row.update(failure_time_median_s=float(np.median(ft)) if ft.size else None,
                   failure_time_q25_s=float(np.quantile(ft, 0.25)) if ft.size else None,
                   failure_time_q75_s=float(np.quantile(ft, 0.75)) if ft.size else None)
        _means(row, g, MEAN_METRICS, last)
        if "any_failed" in g[0]:  # a sweep of formations (snpd.experiments.sweep.formation_columns)
            any_failed = [r["any_failed"] for r in g]
            row["any_failed_fraction"] = float(np.mean(any_failed))
            row["any_failed_fraction_low"], row["any_failed_fraction_high"] = wilson_interval(sum(any_failed), n)
            _means(row, g, FORMATION_MEANS, last)
        out.append(row)
    return out


def _means(row: dict[str, Any], group: Sequence[dict[str, Any]], names: Sequence[str], last: str) -> None:
    """``<metric>_mean`` and ``<metric>_ci95`` of each of ``names`` (``{last}`` the windowed key) into ``row``."""
    for m in (name.format(last=last) for name in names):
        row[f"{m}_mean"], row[f"{m}_ci95"] = mean_ci([r[m] for r in group if r[m] is not None])


def write_aggregate(agg: Sequence[dict[str, Any]], path: str | Path) -> Path:
    path = Path(path)
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(agg[0]))
        w.writeheader()
        for row in agg:
            w.writerow({k: ("" if v is None else v) for k, v in row.items()})
    return path
