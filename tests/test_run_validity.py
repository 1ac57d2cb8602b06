"""Runs that cannot have worked do not report success (issue 11): failure reasons, and nonsense
configurations rejected before anything runs, with the key path."""

import json

import numpy as np
import pytest
import yaml

from snpd.cli import main
from snpd.experiments.batch import compiled_available, run_batch
from snpd.experiments.build import run_scenario
from snpd.experiments.config import scenario_from_dict
from snpd.experiments.metrics import Metrics, failures, summarize
from snpd.experiments.sweep import expand, load_sweep, run_sweep
from snpd.report.tables import read_results

RATE = 10.0
T = np.arange(300) / RATE


def _one(err, sat=None, valid=None, m=Metrics()):
    sat = np.zeros(T.size, dtype=bool) if sat is None else sat
    return failures(T, np.asarray(err, dtype=float)[None], sat[None], m, RATE,
                    None if valid is None else np.asarray(valid)[None])[0]


# --- the reasons, by hand (Metrics(): converge < 0.02 m, fail > 0.1 m, 5 s windows) ---------------

def test_converged_run_that_holds_has_no_failure():
    err = np.full(T.size, 0.01)
    assert _one(err, valid=np.ones(T.size, dtype=bool)) == (None, None)


def test_diverged_and_saturated_as_before():
    err = np.full(T.size, 0.01)
    err[150] = 0.11
    assert _one(err) == (pytest.approx(15.0), "diverged")
    err[150] = 0.01
    sat = np.zeros(T.size, dtype=bool)
    sat[100:126] = True  # 26 of 50 steps of the window ending at 12.5 s
    assert _one(err, sat) == (pytest.approx(12.5), "saturated")


def test_never_converged_fails_at_the_end():
    assert _one(np.full(T.size, 0.05)) == (pytest.approx(29.9), "never converged")


def test_no_valid_frame_for_longer_than_the_window():
    err, valid = np.full(T.size, 0.01), np.ones(T.size, dtype=bool)
    valid[100:150] = False  # 50 steps = 5.0 s: not longer than the window
    assert _one(err, valid=valid) == (None, None)
    valid[150] = False  # 51 steps: lost at the 51st, 15.0 s
    assert _one(err, valid=valid) == (pytest.approx(15.0), "no measurements")
    err[200] = 0.2  # a later divergence does not hide the earlier loss
    assert _one(err, valid=valid) == (pytest.approx(15.0), "no measurements")
    err[120] = 0.2  # an earlier one comes first
    assert _one(err, valid=valid) == (pytest.approx(12.0), "diverged")


def test_no_valid_frame_at_all():
    err = np.full(T.size, 0.5)
    assert _one(err, valid=np.zeros(T.size, dtype=bool)) == (pytest.approx(5.0), "no measurements")
    short = Metrics(saturation_window=100.0, last_window=1.0)  # the run ends before a window has passed
    assert _one(err, valid=np.zeros(T.size, dtype=bool), m=short) == (pytest.approx(29.9), "no measurements")


def test_gaps_of_a_recording_are_no_convergence():
    err = np.full(T.size, np.nan)  # a recording whose errors are all missing
    err[0] = 0.5
    assert _one(err)[1] == "never converged"


# --- whole runs: single and batch paths agree -------------------------------------------------------

BLIND = {"duration": 8.0, "camera": {"latency_frames": 100000}}


def test_a_camera_that_never_delivers_is_a_failure():
    s = scenario_from_dict(BLIND)
    summary = summarize(run_scenario(s), s)
    assert summary["frames_valid_fraction"] == 0.0
    assert (summary["failure_time_s"], summary["failure_reason"]) == (pytest.approx(5.0), "no measurements")
    assert summary["followers"][0]["failure_reason"] == "no measurements"
    engines = ["numpy"] + (["compiled"] if compiled_available() else [])
    for engine in engines:
        batch = run_batch([s, scenario_from_dict({"duration": 8.0})], engine=engine)
        assert batch[0]["failure_reason"] == "no measurements", engine
        assert batch[0]["failure_time_s"] == summary["failure_time_s"], engine
        assert batch[1]["failure_reason"] is None and batch[1]["failure_time_s"] is None, engine


def test_a_rendered_camera_looking_elsewhere_is_a_failure():
    s = scenario_from_dict({"duration": 1.5, "camera_kind": "render",
                            "render": {"center": [50, 50], "world_from_camera": "true"},
                            "metrics": {"saturation_window": 0.5, "last_window": 1.0}})
    summary = summarize(run_scenario(s), s)
    assert summary["frames_valid_fraction"] == 0.0
    assert summary["failure_reason"] == "no measurements"
    assert summary["failure_time_s"] == pytest.approx(0.5)


# --- the commands say so ------------------------------------------------------------------------------

def test_reproduce_says_a_blind_run_failed(tmp_path, capsys):
    cfg = tmp_path / "blind.yaml"
    cfg.write_text(yaml.safe_dump(BLIND))
    code = main(["reproduce", "--config", str(cfg), "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert code == 1
    assert "no measurement for longer than 5 s" in err and "regularized" in err
    assert "failure reason" in out and "no measurements" in out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["regularized"]["failure_reason"] == "no measurements"


def test_sweep_records_and_prints_the_reasons(tmp_path, capsys):
    spec = {"base": {"duration": 6.0}, "grid": {"camera.latency_frames": [3, 100000]}, "seeds": 2}
    cfg = tmp_path / "sweep.yaml"
    cfg.write_text(yaml.safe_dump(spec))
    assert main(["sweep", "--config", str(cfg), "--out", str(tmp_path / "out"), "--workers", "1",
                 "--engine", "numpy", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "failed runs by reason: no measurements 2" in out
    _, rows = read_results(tmp_path / "out" / "results.csv")
    assert [r["failure_reason"] for r in rows][2:] == ["no measurements"] * 2
    assert [r["failed"] for r in rows][2:] == [1.0, 1.0]


def test_compare_counts_the_reasons(tmp_path, capsys):
    cfg = tmp_path / "blind.yaml"
    cfg.write_text(yaml.safe_dump(BLIND))
    assert main(["compare", "--config", str(cfg), "--seeds", "2", "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert "failed runs by reason: no measurements 2" in out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["failure_reasons"]["regularized"] == {"no measurements": 2}
    assert summary["metrics"]["regularized"]["failure_time"]["n"] == 2
