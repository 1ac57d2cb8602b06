"""Run records: a run folder holds ``config.yaml``, ``timeseries.csv`` and ``summary.json``."""

from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["timeseries_columns", "write_timeseries", "read_timeseries", "write_run"]


def timeseries_columns(series: dict[str, np.ndarray]) -> tuple[list[str], np.ndarray]:
    """Flatten the time series into named CSV columns (one row per control step)."""
    n_f = series["follower_pose"].shape[1]
    cols: list[tuple[str, np.ndarray]] = [
        ("t", series["t"]), ("valid", series["valid"].astype(float)),
    ]
    axes = ("x", "y", "theta")
    for i, a in enumerate(axes):
        cols.append((f"leader_{a}", series["leader_pose"][:, i]))
    for i, a in enumerate(axes):
        cols.append((f"leader_meas_{a}", series["leader_meas"][:, i]))
    cols += [("leader_v_cmd", series["leader_cmd"][:, 0]), ("leader_w_cmd", series["leader_cmd"][:, 1])]
    for j in range(n_f):
        sfx = "" if n_f == 1 else f"_{j + 1}"
        for i, a in enumerate(axes):
            cols.append((f"follower_{a}{sfx}", series["follower_pose"][:, j, i]))
        for i, a in enumerate(axes):
            cols.append((f"follower_meas_{a}{sfx}", series["follower_meas"][:, j, i]))
        if "follower_odom" in series:
            for i, a in enumerate(axes):
                cols.append((f"follower_odom_{a}{sfx}", series["follower_odom"][:, j, i]))
        for name in ("e_x", "e_y", "e_x_true", "e_y_true"):
            cols.append((name + sfx, series[name][:, j]))
        for axis in ("x", "y"):
            cols.append((f"w1_{axis}{sfx}", series[f"weights_{axis}"][:, j, 0]))
            cols.append((f"w2_{axis}{sfx}", series[f"weights_{axis}"][:, j, 1]))
            cols.append((f"P11_{axis}{sfx}", series[f"P_{axis}"][:, j, 0, 0]))
            cols.append((f"P22_{axis}{sfx}", series[f"P_{axis}"][:, j, 1, 1]))
        for name in ("u_x", "u_y", "v_raw", "w_raw", "v", "w"):
            cols.append((name + sfx, series[name][:, j]))
        cols.append(("saturated" + sfx, series["saturated"][:, j].astype(float)))
    names = [c[0] for c in cols]
    return names, np.column_stack([c[1] for c in cols])


def write_timeseries(path: Path, series: dict[str, np.ndarray]) -> None:
    names, data = timeseries_columns(series)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(names)
        for row in data:
            w.writerow(["" if not np.isfinite(v) else f"{v:.9g}" for v in row])


def read_timeseries(path: str | Path) -> dict[str, np.ndarray]:
    """Read a ``timeseries.csv`` back into named columns (empty cells become NaN)."""
    with Path(path).open(newline="") as fh:
        reader = csv.reader(fh)
        names = next(reader)
        rows = [[float(v) if v != "" else np.nan for v in row] for row in reader]
    data = np.array(rows, dtype=float).reshape(-1, len(names))
    return {n: data[:, i] for i, n in enumerate(names)}


def write_run(out_dir: str | Path, series: dict[str, np.ndarray], summary: dict[str, Any], config_yaml: str) -> Path:
    """Write one run folder: ``config.yaml``, ``timeseries.csv``, ``summary.json``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.yaml").write_text(config_yaml)
    write_timeseries(out / "timeseries.csv", series)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return out
