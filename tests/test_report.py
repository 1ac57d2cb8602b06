"""Tables and statistics of snpd.report on plain data."""

import csv
import math

import pytest

from snpd.report.statistics import mean_ci, t_quantile
from snpd.report.tables import aggregate, read_results
from snpd.experiments.sweep import METRIC_COLUMNS


def _write(path, order):
    cols = ["run_id", "seed", "controller.neuron.lam", *METRIC_COLUMNS]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for i in order:
            row = {c: 0.0 for c in METRIC_COLUMNS}
            row.update({"run_id": i, "seed": i, "controller.neuron.lam": 0.001, "final_w1_x": (0.1, 0.2, 0.3)[i],
                        "failure_time_s": "", "failed": 0})
            w.writerow(row)


def test_sweep_aggregates_do_not_depend_on_the_order_batches_finished(tmp_path):
    # (0.1 + 0.2) + 0.3 != (0.3 + 0.2) + 0.1 in floating point: the order of the rows must not matter
    _write(tmp_path / "a.csv", [0, 1, 2])
    _write(tmp_path / "b.csv", [2, 1, 0])
    a, b = (aggregate(*read_results(tmp_path / f)) for f in ("a.csv", "b.csv"))
    assert a == b
    assert a[0]["n"] == 3 and a[0]["final_w1_x_mean"] == pytest.approx(0.2, rel=1e-15)


def test_mean_and_interval_against_a_table():
    # Student t, 95 % two-sided: t(0.975, 4) = 2.776445 (any statistics table)
    assert t_quantile(0.975, 4) == pytest.approx(2.776445, abs=1e-6)
    x = [1.0, 2.0, 3.0, 4.0, 5.0]
    mean, half = mean_ci(x)
    assert mean == 3.0
    assert half == pytest.approx(2.776445 * math.sqrt(2.5) / math.sqrt(5), rel=1e-6)
    assert mean_ci([]) == (None, None) and mean_ci([2.0]) == (2.0, None)
