"""A sweep of formations: results.csv and summary.csv hold every follower's numbers, not follower 1's alone."""

import csv

import pytest
import yaml

from snpd.cli import main
from snpd.experiments.batch import run_batch
from snpd.experiments.sweep import expand, flatten_summary, load_sweep, run_sweep
from snpd.report import sweep_figures
from snpd.report.tables import aggregate, read_results

# follower 3 of the wedge stuck from 5 s (both wheels slip); in 15 s followers 2 and 3 of a wedge of
# three do not converge (they fail at the end), follower 1 does; the single-follower point is a
# formation sweep's run of one follower
STUCK = [{"robot": 3, "wheel": "both", "start": 5, "duration": 100, "slip": 1}]
FORMATIONS = {
    "base": {"duration": 15.0, "formation": {"shape": "wedge"}},
    "grid": {"case": {"formation.followers": [1, 3, 3], "disturbances": [[], [], STUCK]}},
    "seeds": 2,
}
# results.csv's columns before this change: a single-follower sweep still writes exactly these
TODAY = ["final_w1_x", "final_w2_x", "final_w1_y", "final_w2_y", "max_w1_x", "max_w1_y", "rms_error_all_m",
         "rms_error_last_10s_m", "max_error_last_10s_m", "final_error_m", "saturation_all", "saturation_last_10s",
         "failure_time_s", "failed", "frames_valid_fraction", "min_distance_m", "failure_reason"]
ADDED = ["followers", "followers_failed", "any_failed", "worst_rms_error_last_10s_m", "worst_max_error_last_10s_m",
         "worst_final_error_m"]


def table(path):
    with open(path, newline="") as fh:
        reader = csv.reader(fh)
        header = next(reader)
        return header, sorted(reader, key=lambda r: int(r[0]))


@pytest.fixture(scope="module")
def numpy_sweep(tmp_path_factory):
    return run_sweep(load_sweep(FORMATIONS), tmp_path_factory.mktemp("numpy") / "s", progress=False, engine="numpy")


def test_every_follower_is_in_the_rows(numpy_sweep):
    header, got = table(numpy_sweep)
    assert header == ["run_id", "seed", "formation.followers", "disturbances", *TODAY, *ADDED]
    summaries = run_batch(expand(load_sweep(FORMATIONS))[1], engine="numpy")
    rows = [dict(zip(header, r)) for r in got]
    for row, s in zip(rows, summaries):
        # every cell is the summary's, as the csv module writes it (a float's repr: to the last bit)
        assert row == {**row, **{c: "" if v is None else str(v) for c, v in flatten_summary(s, formation=True).items()}}
        followers = s["followers"]
        failed = sum(f["failure_time_s"] is not None for f in followers)
        assert int(row["followers"]) == len(followers)
        assert int(row["followers_failed"]) == failed and int(row["any_failed"]) == int(failed > 0)
        # to the last bit: the column is the largest follower's value, written as Python writes it
        assert float(row["worst_rms_error_last_10s_m"]) == max(f["rms_error_m"]["last_10s"] for f in followers)
        assert float(row["worst_max_error_last_10s_m"]) == max(f["max_error_m_last_10s"] for f in followers)
        assert float(row["worst_final_error_m"]) == max(f["final_error_m"] for f in followers)
        assert float(row["rms_error_last_10s_m"]) == followers[0]["rms_error_m"]["last_10s"]  # follower 1's, as before
    three = [r for r in rows if r["formation.followers"] == "3"]
    assert len(three) == 4
    # follower 1 holds its place, followers 2 and 3 fail: "failed" (follower 1's) says 0, any_failed 1
    assert all(r["failed"] == "0" and r["any_failed"] == "1" and r["followers_failed"] == "2" for r in three)
    single = [r for r in rows if r["formation.followers"] == "1"]
    assert all(r["followers"] == "1" and r["worst_rms_error_last_10s_m"] == r["rms_error_last_10s_m"] for r in single)


def test_summary_csv_has_the_formation_failure_fraction(numpy_sweep):
    agg = aggregate(*read_results(numpy_sweep))
    by_point = {(r["formation.followers"], r["disturbances"]): r for r in agg}
    three, stuck, single = by_point[(3.0, "[]")], by_point[(3.0, str(STUCK))], by_point[(1.0, "[]")]
    assert three["failure_fraction"] == 0.0 and three["any_failed_fraction"] == 1.0
    assert stuck["any_failed_fraction"] == 1.0 and single["any_failed_fraction"] == 0.0
    assert three["followers_failed_mean"] == 2.0
    _, rows = read_results(numpy_sweep)
    worst = [r["worst_rms_error_last_10s_m"] for r in rows if r["disturbances"] == str(STUCK)]
    assert stuck["worst_rms_error_last_10s_m_mean"] == pytest.approx(sum(worst) / 2, rel=1e-12)
    assert stuck["worst_rms_error_last_10s_m_ci95"] > 0
    # every run agrees at each point: the Wilson interval of 2 runs, not a t-interval of width 0
    assert (stuck["any_failed_fraction_low"], stuck["any_failed_fraction_high"]) == pytest.approx((0.342380, 1.0), abs=1e-6)
    assert (single["any_failed_fraction_low"], single["any_failed_fraction_high"]) == pytest.approx((0.0, 0.657620), abs=1e-6)
    assert (three["failure_fraction_low"], three["failure_fraction_high"]) == pytest.approx((0.0, 0.657620), abs=1e-6)


def test_a_formation_sweep_resumes_with_its_columns(numpy_sweep, tmp_path):
    spec = load_sweep(FORMATIONS)
    out = tmp_path / "cut"
    run_sweep(spec, out, progress=False, engine="numpy", chunk_size=2)
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    (out / "results.csv").write_text("".join(lines[:3]))  # as if killed after 2 runs
    run_sweep(spec, out, resume=True, progress=False, engine="numpy")
    assert table(out / "results.csv") == table(numpy_sweep)


@pytest.mark.parametrize("engine, workers", [("compiled", 2), ("numpy", 2)])
def test_the_compiled_engine_and_worker_processes_give_the_same_rows(numpy_sweep, tmp_path, engine, workers):
    """The compiled engine on threads (its chunks pipelined) and numpy on worker processes."""
    if engine == "compiled":
        pytest.importorskip("numba")
    other = run_sweep(load_sweep(FORMATIONS), tmp_path / "o", progress=False, engine=engine, workers=workers, chunk_size=2)
    assert table(other) == table(numpy_sweep)


def test_a_single_follower_sweep_has_todays_columns(tmp_path):
    spec = load_sweep({"base": {"duration": 2.0}, "grid": {"controller.neuron.lam": [0.0, 0.001]}, "seeds": 1})
    header, _ = table(run_sweep(spec, tmp_path / "s", progress=False, engine="numpy"))
    assert header == ["run_id", "seed", "controller.neuron.lam", *TODAY]
    agg = aggregate(*read_results(tmp_path / "s" / "results.csv"))
    assert not any(k.startswith(("any_failed", "followers_failed", "worst_")) for k in agg[0])


def test_the_command_writes_the_formation_aggregates_and_figures(tmp_path, capsys):
    config = tmp_path / "formations.yaml"
    config.write_text(yaml.safe_dump({**FORMATIONS, "grid": {"formation.followers": [1, 3]}}))
    out = tmp_path / "out"
    assert main(["sweep", "--config", str(config), "--out", str(out), "--engine", "numpy", "--workers", "1",
                 "--no-progress"]) == 0
    # the printed table's failure column is the formation's (some follower failed), not follower 1's
    head, one, three = [line.split() for line in capsys.readouterr().out.splitlines()[1:4]]
    assert head[:3] == ["followers", "runs", "any"] and (one[2], three[2]) == ("0", "1")
    with open(out / "summary.csv", newline="") as fh:
        summary = {r["formation.followers"]: r for r in csv.DictReader(fh)}
    assert summary["3.0"]["failure_fraction"] == "0.0" and summary["3.0"]["any_failed_fraction"] == "1.0"
    for name in ("failure_vs_formation_followers", "worst_rms_error_last_10s_m_vs_formation_followers"):
        assert (out / f"{name}.png").stat().st_size > 0


def test_the_failure_figure_of_formations_plots_any_failed(numpy_sweep, monkeypatch):
    drawn = []
    monkeypatch.setattr(sweep_figures, "_save", lambda fig, path: drawn.append(fig) or path)
    params, rows = read_results(numpy_sweep)
    agg = aggregate(params, rows)
    sweep_figures.plot_sweep(agg, params, numpy_sweep.parent)
    fraction = drawn[0].axes[0]
    assert "some follower fails" in fraction.get_ylabel()
    # the points' any_failed fractions (1 follower: 0; 3: 1), not follower 1's failures (all 0)
    assert sorted(fraction.lines[0].get_ydata().tolist()) == [0.0, 1.0]
    assert "follower 1" in drawn[0].axes[1].get_ylabel()
    heatmap = drawn[-1]
    assert "some follower fails" in heatmap.axes[-1].get_ylabel()  # its colour bar
    for fig in drawn:
        sweep_figures._pyplot().close(fig)
