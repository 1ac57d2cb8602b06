"""snpd compare: lockstep seeds reproduce single runs, metrics by hand, the table and the command."""

import argparse
import csv
import json
from dataclasses import replace

import numpy as np
import pytest
import yaml

from snpd.cli import compare as cli_compare
from snpd.cli import main
from snpd.control.baselines import FixedPD
from snpd.experiments.compare import CONTROLLERS, aggregate, compare, run_metrics, settling_time, simulate_seeds
from snpd.errors import ParameterError
from snpd.experiments.build import run_scenario
from snpd.experiments.config import scenario_from_dict
from snpd.experiments.reproduce import reproduce
from snpd.experiments.scenario import Scenario
from snpd.report.statistics import t_quantile

SHORT = Scenario(duration=6.0)


@pytest.mark.parametrize("name", ["default", "chain"])
def test_lockstep_seeds_reproduce_single_runs(name):
    s = SHORT if name == "default" else scenario_from_dict(CHAIN)
    series = simulate_seeds(s, [4, 7], lambda: (FixedPD(3.0, 1.0), FixedPD(3.0, 1.0)))
    one = run_scenario(replace(s, seed=7), neurons=(FixedPD(3.0, 1.0), FixedPD(3.0, 1.0)))
    assert set(series[1]) == set(one)
    for key in one:
        assert np.array_equal(series[1][key], one[key], equal_nan=True), key
    assert not np.array_equal(series[0]["e_x_true"], series[1]["e_x_true"])  # the seeds differ


def test_settling_time_by_hand():
    t = np.arange(6) * 0.5
    assert settling_time(t, np.array([0.3, 0.01, 0.03, 0.01, 0.01, 0.01]), 0.02) == 1.5
    assert settling_time(t, np.array([0.3, 0.01, 0.01, 0.01, 0.01, 0.03]), 0.02) is None
    assert settling_time(t, np.full(6, 0.001), 0.02) == 0.0


def test_aggregate_student_t_interval():
    a = aggregate([1.0, 2.0, 3.0, None])
    # mean 2, sample sd 1, n = 3: half-width t(0.975, 2) / sqrt(3) = 4.3027 / 1.7321
    assert a["mean"] == 2.0 and a["n"] == 3 and a["n_total"] == 4
    assert a["ci95"] == pytest.approx(t_quantile(0.975, 2) / np.sqrt(3))
    assert a["ci95"] == pytest.approx(2.4841, abs=1e-3)
    assert aggregate([None, None])["mean"] is None


def test_effort_and_variation_by_hand():
    s = SHORT
    ser = simulate_seeds(s, [0], lambda: (FixedPD(3.0, 1.0), FixedPD(3.0, 1.0)))[0]
    m, _ = run_metrics(ser, s)
    v, w, d = ser["v"][:, 0], ser["w"][:, 0], s.controller.d
    assert m["effort"] == pytest.approx(np.mean(v ** 2 + (d * w) ** 2))
    assert m["variation"] == pytest.approx(np.sum(np.abs(np.diff(v)) + d * np.abs(np.diff(w))) / (v.size - 1) * 30.0)
    assert 0 <= m["saturation"] <= 1


def test_compare_writes_table_summary_and_figures(tmp_path):
    result = compare(SHORT, tmp_path, seeds=[0, 1])
    assert set(result["metrics"]) == set(CONTROLLERS)
    table = (tmp_path / "table.md").read_text()
    assert table.count("\n") == 2 + len(CONTROLLERS)
    assert "±" in table
    summary = json.loads((tmp_path / "summary.json").read_text())
    conv = summary["converged_gains"]
    assert len(conv["x"]) == 2 and all(g >= 0 for g in conv["x"] + conv["y"])
    with (tmp_path / "runs.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2 * len(CONTROLLERS)
    # the fixed PD with converged gains keeps exactly the regularized SNPD's mean final gains
    pdc = [r for r in rows if r["controller"] == "pd_converged"][0]
    assert float(pdc["final_w1_x"]) == pytest.approx(conv["x"][0], rel=1e-5)
    for f in ("fig5_errors.png", "fig6_weights.png", "fig7_controls.png", "table.csv", "config.yaml"):
        assert (tmp_path / f).stat().st_size > 0


def test_compare_rejects_unknown_controller():
    with pytest.raises(ParameterError):
        compare(SHORT, None, seeds=[0], controllers=["pid_magic"])
    with pytest.raises(ParameterError):
        simulate_seeds(SHORT, [], lambda: (FixedPD(1.0), FixedPD(1.0)))


def _parse(argv):
    p = argparse.ArgumentParser()
    cli_compare.register(p.add_subparsers(dest="command"))
    return p.parse_args(argv)


def test_cli_compare_runs_and_validates(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("duration: 3.0\nseed: 5\n")
    args = _parse(["compare", "--config", str(cfg), "--seeds", "2", "--out", str(tmp_path / "out")])
    assert args.func(args) == 0
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["seeds"] == [5, 6]
    assert "fixed PD, hand-tuned" in capsys.readouterr().out
    for bad in (["compare", "--seeds", "0"], ["compare", "--duration", "-1"], ["compare", "--config", str(tmp_path / "nope.yaml")]):
        a = _parse(bad + ["--out", str(tmp_path / "x")])
        with pytest.raises(ParameterError):
            a.func(a)


# three followers in a chain; follower 2's right wheel slips, and the formation closes up mid-run
CHAIN = {
    "duration": 6.0, "seed": 3,
    "formation": {"shape": "column", "followers": 3, "spacing": 0.6, "chain": True},
    "disturbances": [{"robot": 2, "wheel": "right", "start": 1.5, "duration": 1.5, "slip": 1.0}],
    "formation_switches": [{"time": 3.0, "blend": 1.0, "shape": "column", "spacing": 0.45, "chain": True}],
}


def test_compare_on_a_chain_with_slip_and_switch_is_reproduce_per_follower(tmp_path):
    s = scenario_from_dict(CHAIN)
    result = compare(s, None, seeds=[3, 4], controllers=["regularized", "unregularized"])
    for i, seed in enumerate((3, 4)):
        expected = reproduce(replace(s, seed=seed), tmp_path / str(seed))
        for name in ("regularized", "unregularized"):
            got = result["runs"][name][i]
            assert len(got["followers"]) == 3 and "string_stability" in got
            assert got == expected[name], f"{name}, seed {seed}"
    # the slip reached follower 2: its error is not follower 3's nor that of a run without slip
    calm = compare(replace(s, disturbances=()), None, seeds=[3], controllers=["regularized"])
    assert calm["runs"]["regularized"][0]["followers"][1] != result["runs"]["regularized"][0]["followers"][1]


def test_cli_compare_on_a_chain_is_cli_reproduce_per_follower(tmp_path):
    cfg = tmp_path / "chain.yaml"
    cfg.write_text(yaml.safe_dump({**CHAIN, "duration": 4.0}))
    assert main(["compare", "--config", str(cfg), "--seeds", "2", "--out", str(tmp_path / "cmp")]) == 0
    assert main(["reproduce", "--config", str(cfg), "--out", str(tmp_path / "rep")]) == 0
    runs = json.loads((tmp_path / "cmp" / "runs.json").read_text())
    reproduced = json.loads((tmp_path / "rep" / "summary.json").read_text())["regularized"]
    assert runs["seeds"] == [3, 4]
    assert runs["runs"]["regularized"][0] == reproduced
    assert len(reproduced["followers"]) == 3
