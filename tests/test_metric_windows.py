"""Summary keys named for the metrics window they hold (metrics.last_window), old summaries readable."""

import csv
from dataclasses import replace

import numpy as np
import pytest

from snpd.experiments.build import run_scenario
from snpd.experiments.compare import run_metrics
from snpd.experiments.config import ConfigError
from snpd.experiments.metrics import Metrics, summarize
from snpd.experiments.scenario import Scenario
from snpd.experiments.sweep import flatten_summary, load_sweep, metric_columns, run_sweep
from snpd.report.keys import last_key, sweep_last_key, window_key
from snpd.report.tables import comparison_table

SHORT = Scenario(duration=8.0)


@pytest.fixture(scope="module")
def series():
    return run_scenario(SHORT)


def test_keys_say_the_window(series):
    five = summarize(series, replace(SHORT, metrics=Metrics(last_window=5.0)))
    ten = summarize(series, SHORT)
    assert five["last_window_s"] == 5.0 and ten["last_window_s"] == 10.0
    assert set(five["rms_error_m"]) == {"all", "last_5s"} and "max_error_m_last_5s" in five
    assert set(ten["saturation_fraction"]) == {"all", "last_10s"}
    # over the last 5 s of 8 s the error is smaller than over the last 10 s (the whole run, with its transient)
    assert five["rms_error_m"]["last_5s"] < ten["rms_error_m"]["last_10s"]
    assert ten["rms_error_m"]["last_10s"] == ten["rms_error_m"]["all"]
    table = comparison_table({"a": five})
    assert "RMS error, last 5 s [m]" in table and "last 10 s" not in table
    assert window_key(2.5) == "last_2.5s"


def test_a_summary_from_before_the_window_key_is_read_as_10_s(series):
    old = summarize(series, SHORT)
    del old["last_window_s"]
    assert last_key(old) == "last_10s"
    row = flatten_summary(old)
    assert set(row) == set(metric_columns())
    assert row["rms_error_last_10s_m"] == old["rms_error_m"]["last_10s"]


def test_compare_reports_the_last_10_s_whatever_the_window(series):
    ten, _ = run_metrics(series, SHORT)
    five, summary = run_metrics(series, replace(SHORT, metrics=Metrics(last_window=5.0)))
    assert summary["rms_error_m"]["last_5s"] != five["rms_last_10s"]
    assert five["rms_last_10s"] == ten["rms_last_10s"]


def test_sweep_columns_follow_the_window_and_one_window_per_sweep(tmp_path):
    spec = load_sweep({"base": {"duration": 2.0, "metrics": {"last_window": 1.5}}, "seeds": 2})
    results = run_sweep(spec, tmp_path / "a", progress=False, engine="numpy")
    with results.open() as fh:
        cols = next(csv.reader(fh))
    assert "rms_error_last_1.5s_m" in cols and "saturation_last_1.5s" in cols and sweep_last_key(cols) == "last_1.5s"
    mixed = load_sweep({"base": {"duration": 2.0}, "grid": {"metrics.last_window": [1.0, 2.0]}})
    with pytest.raises(ConfigError) as info:
        run_sweep(mixed, tmp_path / "b", progress=False, engine="numpy")
    assert info.value.name == "metrics.last_window" and not (tmp_path / "b").exists()
    assert np.isfinite(float(next(csv.DictReader(results.open()))["rms_error_last_1.5s_m"]))
