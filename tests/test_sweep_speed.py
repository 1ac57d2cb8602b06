"""The sweep's shortcuts give what the plain per-run construction gives."""

from __future__ import annotations

import csv
import dataclasses
import signal
from pathlib import Path

import numpy as np
import pytest

from snpd.experiments.config import scenario_from_dict
from snpd.experiments.sweep import expand, load_sweep, with_seed


def test_expand_equals_one_scenario_per_run_from_its_overrides(tmp_path):
    # a formation, a CSV path, per-robot lists and an axis of words: every run as scenario_from_dict builds it
    (tmp_path / "leader.csv").write_text("t,v,w\n" + "".join(f"{0.5 * k},0.1,0.05\n" for k in range(41)))
    spec = load_sweep({
        "base": {"duration": 3, "path": {"kind": "csv", "file": str(tmp_path / "leader.csv")},
                 "formation": {"shape": "wedge", "followers": 2},
                 "camera": {"noise_xy": [0.001, 0.002, 0.003]}},
        "grid": {"formation.shape": ["wedge", "line_abreast"],
                 "robots": {"camera.noise_theta": [[0.003, 0.004, 0.005], [0.006, 0.007, 0.008]],
                            "controller.neuron.lam": [0.0, 0.01]}},
        "seeds": [4, 0, 7],
    })
    runs, scenarios = expand(spec)
    assert len(runs) == 2 * 2 * 3
    assert [r.seed for r in runs[:3]] == [4, 0, 7]
    for r, s in zip(runs, scenarios):
        assert s == scenario_from_dict(r.overrides)
        assert s.seed == r.seed == r.overrides["seed"]


def test_with_seed_is_replace_without_validating_again():
    s = scenario_from_dict({"duration": 2, "formation": {"shape": "column", "followers": 3, "chain": True}})
    out = with_seed(s, 12)
    assert out == dataclasses.replace(s, seed=12)
    assert out.seed == 12 and s.seed == 0  # a copy: the original keeps its seed
    assert out.controller is s.controller  # the sections are shared, as the batch's grouping expects
    with pytest.raises(dataclasses.FrozenInstanceError):
        out.seed = 3  # type: ignore[misc]
    assert np.array_equal(np.asarray(out.follower_initial), np.asarray(s.follower_initial))


def _rows(seed: int = 3, B: int = 40, n: int = 300):
    """Error norms, saturation and valid flags of ``B`` made-up runs that fail in every way."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / 15.0
    err = 0.3 * np.exp(-t / 2) + np.abs(rng.normal(0.0, 0.005, (B, n)))  # converges, then stays small
    err[rng.random((B, n)) < 0.05] = np.nan  # gaps of a recording
    err[0] = np.nan  # never a finite error
    err[1] = 0.2  # never converged
    err[2, 200:] = 0.5  # converged, then diverged
    sat = rng.random((B, n)) < 0.15
    sat[3, 100:] = True  # saturated
    valid = rng.random((B, n)) < 0.9
    valid[4, 120:250] = False  # no measurements for longer than the window
    valid[5] = False
    return t, err, sat, valid


def test_failures_of_many_runs_are_each_runs_own():
    from snpd.experiments.metrics import Metrics, failures

    t, err, sat, valid = _rows()
    m = Metrics()
    for v in (None, valid):
        many = failures(t, err, sat, m, 15.0, v)
        one = [failures(t, err[b:b + 1], sat[b:b + 1], m, 15.0, None if v is None else v[b:b + 1])[0] for b in range(len(err))]
        assert many == one
        assert all(type(ft) is float or ft is None for ft, _ in many)
    got = failures(t, err, sat, m, 15.0, valid)
    win = int(round(m.saturation_window * 15.0))
    assert got[0] == got[1] == (t[-1], "never converged")
    assert got[2] == (t[200], "diverged")
    assert got[3][1] == "saturated" and t[100 + win // 2] < got[3][0] <= t[100 + win]
    assert got[4] == (t[119 + win + 1], "no measurements")  # the window's frames after the last valid one
    assert got[5] == (t[win], "no measurements")  # never valid: k + 1 frames since
    assert got[6:] == [(None, None)] * (len(err) - 6)


def test_run_summaries_equal_run_summary_run_by_run():
    from snpd.experiments.metrics import Metrics, follower_metrics_many, run_summaries, run_summary

    t, err, sat, valid = _rows(B=6)
    s = scenario_from_dict({"duration": 20, "formation": {"shape": "column", "followers": 2, "chain": True}})
    scenarios = [with_seed(s, b) for b in range(len(err))]
    rng = np.random.default_rng(0)
    w = rng.random((len(err), 2, 2))
    per_follower = [follower_metrics_many(t, err, sat, w, w, Metrics(), 15.0, valid=valid)] * 2
    distance = np.abs(rng.normal(0.5, 0.1, (len(t), len(err))))
    distance[:, 2] = np.nan  # a run with no distance: no min_distance_m key
    norms = np.nan_to_num(np.stack([err.T, err.T], axis=2))  # (time, run, follower)
    many = run_summaries(per_follower, scenarios, t, valid.T, distance, (0, 1), norms)
    one = [run_summary([f[b] for f in per_follower], sc, t, valid.T[:, b], truth=True, min_distance=distance[:, b],
                       parents=(0, 1), error_norms=norms[:, b]) for b, sc in enumerate(scenarios)]
    assert repr(many) == repr(one)  # the same numbers and keys in the same order
    assert "min_distance_m" not in many[2] and "min_distance_m" in many[0]


def test_wire_gives_each_run_its_own_start():
    from snpd.experiments.build import follower_starts, formation_of, wire
    from snpd.control.formation import world_pose

    s = scenario_from_dict({"duration": 2})
    group = [with_seed(s, 0), dataclasses.replace(s, seed=1, follower_initial=(-0.8, 0.3, 0.1)), with_seed(s, 2),
             dataclasses.replace(s, seed=3, follower_initial=(-0.9, 0.2, 0.0))]  # equal to s's, another object
    w = wire(group)
    lead = np.asarray(w.path.initial_pose, dtype=float)
    want = world_pose(lead, np.stack([follower_starts(g, formation_of(g)) for g in group]))
    assert np.array_equal(w.follower_starts, want)
    assert not np.array_equal(w.follower_starts[0], w.follower_starts[1])


def test_threaded_chunks_are_whole_kernel_pieces_for_every_thread():
    # 10,000 runs of 1,500 steps: 666 runs would be pieces of 256, 256 and 154 on two threads
    pytest.importorskip("numba")  # threaded chunks are the compiled engine's
    from snpd.experiments.sweep import THREADED_CHUNK_STEPS, _chunk_size
    from snpd.sim.compiled import KERNEL_PIECE

    size = _chunk_size(10_000, None, True, 2, False, 1500)
    assert size == 2 * KERNEL_PIECE and size * 1500 <= THREADED_CHUNK_STEPS
    assert _chunk_size(10_000, 666, True, 2, False, 1500) == 666  # a chunk size given is kept
    assert _chunk_size(420, None, True, 2, False, 3600) == THREADED_CHUNK_STEPS // 3600  # less than a piece each
    assert _chunk_size(10_000, None, False, 2, False, 1500) == 500  # worker processes: as before


# --- the compiled sweep's chunks run in a thread of their own while this one writes the one before
# (snpd.experiments.sweep._pipelined): errors, Ctrl-C and the rows' order are as without it

PIPELINED = "base: {duration: 1}\ngrid:\n  controller.neuron.lam: [0.0, 0.001, 0.01]\nseeds: 4\n"  # 12 runs
CHUNK = ["--engine", "compiled", "--workers", "2", "--chunk", "4", "--no-progress"]  # three chunks


def _sweep_args(tmp_path, out: str) -> list[str]:
    (tmp_path / "s.yaml").write_text(PIPELINED)
    return ["sweep", "--config", str(tmp_path / "s.yaml"), "--out", str(tmp_path / out), *CHUNK]


def _chunk_thread_alive() -> bool:
    import threading

    return any(t.name == "snpd-sweep-chunks" for t in threading.enumerate())


def _data_lines(path) -> list[str]:
    return path.read_text().splitlines()[1:]


@pytest.fixture
def whole(tmp_path):
    """The results.csv lines of the sweep run without a fault."""
    pytest.importorskip("numba")
    from snpd.cli import main

    assert main(_sweep_args(tmp_path, "whole")) == 0
    return _data_lines(tmp_path / "whole" / "results.csv")


def test_pipelined_chunks_are_written_in_run_order(tmp_path, whole):
    # the thread runs the chunks ahead; the rows still come in the runs' order, as one process wrote them
    assert [int(line.split(",")[0]) for line in whole] == list(range(12))
    from snpd.experiments.sweep import load_sweep, run_sweep

    spec = load_sweep(str(tmp_path / "s.yaml"))
    alone = run_sweep(spec, tmp_path / "numpy", workers=1, progress=False, engine="numpy")
    assert sorted(_data_lines(alone)) == sorted(whole)  # the same rows as the numpy engine's, to the last digit
    assert not _chunk_thread_alive()


def test_the_pipeline_gives_back_the_interpreters_settings(tmp_path):
    import gc
    import sys

    pytest.importorskip("numba")
    from snpd.cli import main

    assert gc.get_freeze_count() == 0  # (nothing frozen before: what the sweep freezes is seen below)
    before = sys.getswitchinterval()
    sys.setswitchinterval(0.002)
    try:
        assert main(_sweep_args(tmp_path, "s")) == 0
        assert sys.getswitchinterval() == 0.002  # the pipeline's longer interval ended with it
    finally:
        sys.setswitchinterval(before)
    assert gc.get_freeze_count() == 0  # every object frozen for the sweep given back to the collector
    gc.freeze()
    try:  # objects frozen by the caller stay so
        assert main(_sweep_args(tmp_path, "t")) == 0
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()


def test_an_error_in_the_chunks_thread_is_the_commands_error(tmp_path, capsys, monkeypatch, whole):
    from snpd.cli import main
    from snpd.errors import ParameterError
    from snpd.sim import compiled

    real, calls = compiled.simulate_compiled, []

    def second_fails(*args, **kwargs):
        calls.append(1)
        if len(calls) == 2:
            raise ParameterError("camera.noise_xy", -1.0, "must be >= 0")
        return real(*args, **kwargs)

    monkeypatch.setattr(compiled, "simulate_compiled", second_fails)
    capsys.readouterr()
    assert main(_sweep_args(tmp_path, "cut")) == 2
    err = capsys.readouterr().err
    assert "snpd sweep: error: camera.noise_xy=-1.0: must be >= 0" in err and "Traceback" not in err
    out = tmp_path / "cut"
    assert _data_lines(out / "results.csv") == whole[:4]  # the first chunk, whole
    assert sorted(p.name for p in out.iterdir()) == ["results.csv", "sweep.yaml"]  # no summary, no figures
    assert len(calls) == 2 and not _chunk_thread_alive()  # nothing run after the error, the thread ended


def test_a_failed_write_leaves_whole_chunks_and_says_so(tmp_path, capsys, monkeypatch, whole):
    import errno

    from snpd.cli import main

    real, calls = csv.writer, []

    class DiskFull:
        """The second chunk's rows: half a row reaches the file, then the disk is full."""

        def __init__(self, fh, *args, **kwargs):
            self.fh, self.inner = fh, real(fh, *args, **kwargs)

        def writerow(self, row):
            return self.inner.writerow(row)

        def writerows(self, rows):
            calls.append(1)
            if len(calls) == 2:
                self.fh.write("4,0,0.0,0.12")
                raise OSError(errno.ENOSPC, "No space left on device")
            return self.inner.writerows(rows)

    monkeypatch.setattr(csv, "writer", DiskFull)
    capsys.readouterr()
    assert main(_sweep_args(tmp_path, "full")) == 2
    err = capsys.readouterr().err
    out = tmp_path / "full"
    assert (f"snpd sweep: error: --out={str(out)!r}: could not write results.csv: [Errno 28] No space left on "
            "device; the chunks before are kept whole, --resume continues") in err and "Traceback" not in err
    assert (out / "results.csv").read_text().endswith("\n")
    assert _data_lines(out / "results.csv") == whole[:4]
    assert not _chunk_thread_alive()
    monkeypatch.setattr(csv, "writer", real)
    assert main([*_sweep_args(tmp_path, "full"), "--resume"]) == 0  # and it continues from there
    assert (out / "summary.csv").read_bytes() == (tmp_path / "whole" / "summary.csv").read_bytes()


def test_ctrl_c_while_a_chunk_runs_ahead_keeps_the_chunks_written(tmp_path, capsys, monkeypatch, whole):
    from snpd.cli import main
    from snpd.experiments import batch

    real, calls = batch.summaries_of, []

    def second_interrupted(*args, **kwargs):  # this thread, the third chunk running in the other
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(batch, "summaries_of", second_interrupted)
    assert main(_sweep_args(tmp_path, "cut")) == 130
    assert "snpd sweep: interrupted; results so far kept in" in capsys.readouterr().err
    out = tmp_path / "cut"
    assert _data_lines(out / "results.csv") == whole[:4]
    assert not _chunk_thread_alive()
    monkeypatch.setattr(batch, "summaries_of", real)
    assert main([*_sweep_args(tmp_path, "cut"), "--resume"]) == 0
    assert (out / "summary.csv").read_bytes() == (tmp_path / "whole" / "summary.csv").read_bytes()
    assert sorted(_data_lines(out / "results.csv")) == sorted(whole)


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc (Linux)")
@pytest.mark.parametrize("sig,code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_the_pipelined_sweep_with_whole_chunks(tmp_path, sig, code):
    pytest.importorskip("numba")
    from test_interrupts import snpd, wait_for

    # 100 s runs: chunks of 64 runs (KERNEL_PIECE per thread), each a fraction of a second; 40 chunks
    (tmp_path / "long.yaml").write_text("base: {duration: 100}\ngrid:\n  controller.neuron.lam: [0.0, 0.001]\nseeds: 1280\n")
    out = tmp_path / "out"
    p, err = snpd(["sweep", "--config", "long.yaml", "--out", str(out), "--engine", "compiled", "--workers", "2",
                   "--chunk", "64", "--quiet"], tmp_path)
    results = out / "results.csv"
    try:
        assert wait_for(lambda: results.is_file() and len(results.read_text().splitlines()) > 1), "no chunk written"
        p.send_signal(sig)
        rc = p.wait(timeout=60)  # at most the chunk that runs and the one written
    finally:
        if p.poll() is None:
            p.kill()
    text = err.read_text()
    assert rc == code and "Traceback" not in text
    assert text.strip().splitlines()[-1] == f"snpd sweep: interrupted; results so far kept in {results}; --resume continues"
    with results.open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert (len(rows) - 1) % 64 == 0 and 64 <= len(rows) - 1 < 2560  # whole chunks, not all of them
    assert {len(r) for r in rows} == {len(rows[0])}
    assert sorted(q.name for q in out.iterdir()) == ["results.csv", "sweep.yaml"]


def test_a_seeds_key_is_its_fresh_generators_first_key():
    from snpd.errors import ParameterError
    from snpd.sim.measurement import BatchNoisyPoses, MeasurementParams
    from snpd.sim.noise import key_from, seed_key

    seeds = [0, 1, 7, 2**40 + 3, 123456789]
    for seed in seeds:
        assert seed_key(seed) == key_from(np.random.default_rng(seed))
        assert seed_key(seed) == seed_key(seed)  # remembered, the same number again
    assert len({int(seed_key(s)) for s in seeds}) == len(seeds)
    params = [MeasurementParams()] * len(seeds)
    by_seed = BatchNoisyPoses(params, seeds=seeds)
    by_rng = BatchNoisyPoses(params, [np.random.default_rng(s) for s in seeds])
    assert by_seed.keys.tolist() == by_rng.keys.tolist()
    for wrong in ({}, {"rngs": [np.random.default_rng(0)] * 5, "seeds": seeds}):  # neither, both
        with pytest.raises(ParameterError, match="rngs/seeds"):
            BatchNoisyPoses(params, **wrong)
    with pytest.raises(ParameterError, match="seeds.*need one per run \\(5 runs\\)"):
        BatchNoisyPoses(params, seeds=seeds[:2])


def test_a_groups_chunks_share_their_inputs_and_another_group_gets_its_own(tmp_path):
    pytest.importorskip("numba")
    from snpd.experiments import batch

    def chunk(seeds, **over):
        base = scenario_from_dict({"duration": 2, **over})
        return [dataclasses.replace(base, seed=s) for s in seeds]

    def series(scenarios):  # the group's runs simulated with their inputs made anew
        return batch.build_run(scenarios).simulate("metrics", "compiled")

    first, second = chunk([0, 1]), chunk([2, 3])
    a = batch._simulate(first, "metrics", "compiled")
    kept = dict(batch._INPUTS)
    b = batch._simulate(second, "metrics", "compiled")
    assert len(kept) == 1 and batch._INPUTS == kept  # the second chunk used the first's
    other = chunk([2, 3], path={"kind": "circle", "radius": -0.8, "speed": 0.12},
                  formation={"shape": "column", "followers": 1, "spacing": 0.7},
                  formation_switches=[{"time": 1.0, "blend": 0.5, "shape": "column", "spacing": 0.5}])
    c = batch._simulate(other, "metrics", "compiled")
    assert batch._INPUTS != kept  # a new group: its own path and references
    for got, scenarios in ((a, first), (b, second), (c, other)):
        want = series(scenarios)
        for name in want:
            assert np.array_equal(got[name], want[name], equal_nan=True), name
    assert not np.array_equal(c["error_norm"], b["error_norm"], equal_nan=True)

    (tmp_path / "leader.csv").write_text("t,v,w\n0,0.1,0.0\n2,0.1,0.0\n")
    csv_run = chunk([0], path={"kind": "csv", "file": str(tmp_path / "leader.csv")})
    batch._simulate(csv_run, "metrics", "compiled")
    (tmp_path / "leader.csv").write_text("t,v,w\n0,0.1,0.3\n2,0.1,0.3\n")  # the recording changed
    turned = batch._simulate(csv_run, "metrics", "compiled")
    assert np.array_equal(turned["error_norm"], series(csv_run)["error_norm"], equal_nan=True)
