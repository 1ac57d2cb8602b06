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


def test_wilson_interval_against_its_formula_and_published_values():
    from snpd.report.statistics import wilson_interval

    # Brown, Cai & DasGupta (2001) and Newcombe (1998) tabulate these (95 %): 0/20, 10/20, 1/10, 7/20
    assert wilson_interval(0, 20) == pytest.approx((0.0, 0.1611), abs=1e-4)
    assert wilson_interval(10, 20) == pytest.approx((0.2993, 0.7007), abs=1e-4)
    assert wilson_interval(1, 10) == pytest.approx((0.0179, 0.4042), abs=1e-4)
    assert wilson_interval(7, 20) == pytest.approx((0.1812, 0.5671), abs=1e-4)
    # every run agrees: exact ends, the other one z^2 / (n + z^2)
    z2 = 1.959963984540054 ** 2
    assert wilson_interval(0, 200) == (0.0, pytest.approx(z2 / (200 + z2), rel=1e-12))
    assert wilson_interval(50, 50) == (pytest.approx(50 / (50 + z2), rel=1e-12), 1.0)
    lo, hi = wilson_interval(3, 40, confidence=0.99)
    assert lo < wilson_interval(3, 40)[0] and hi > wilson_interval(3, 40)[1]  # wider at 99 %
    assert wilson_interval(0, 0) == (None, None)
    with pytest.raises(ValueError, match="k=5, n=4"):
        wilson_interval(5, 4)


def test_a_sweeps_failure_fraction_has_its_wilson_interval():
    rows = [{**{c: 0.0 for c in METRIC_COLUMNS}, "run_id": i, "seed": i, "p": 0.0 if i < 20 else 1.0,
             "failed": int(i >= 20 and i % 2 == 0), "failure_time_s": 3.0 if i >= 20 and i % 2 == 0 else None}
            for i in range(40)]
    none_failed, half_failed = aggregate(["p"], rows)
    assert none_failed["failure_fraction"] == 0.0 and half_failed["failure_fraction"] == 0.5
    assert (none_failed["failure_fraction_low"], none_failed["failure_fraction_high"]) == pytest.approx((0.0, 0.1611), abs=1e-4)
    assert (half_failed["failure_fraction_low"], half_failed["failure_fraction_high"]) == pytest.approx((0.2993, 0.7007), abs=1e-4)
