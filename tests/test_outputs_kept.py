"""Nothing a user made is lost (issue 11): a run folder is written whole or not at all, and an
--out that is a file or a folder that is not a run is an exit-2 error before anything runs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from snpd.cli import main
from snpd.experiments import compare as compare_mod
from snpd.experiments import disturbance as disturbance_mod
from snpd.experiments import reproduce as reproduce_mod
from snpd.experiments.records import folder_written_whole
from snpd.experiments.scenario import Scenario
from snpd.errors import ParameterError

SHORT = Scenario(duration=2.0)
SLIP = {"robot": 1, "wheel": "right", "start": 0.5, "duration": 0.5, "slip": 1.0}


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path, with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def interrupting(real, exc):
    """A figure writer that writes its first figures, then fails as a crash or a Ctrl-C would."""
    def fail(*args, **kwargs):
        real(*args, **kwargs)
        raise exc
    return fail


def test_interrupted_reproduce_leaves_the_previous_run_exactly(tmp_path, monkeypatch):
    out = tmp_path / "paper"
    reproduce_mod.reproduce(SHORT, out)
    before = snapshot(out)
    assert "regularized/summary.json" in before and "unregularized/timeseries.csv" in before
    monkeypatch.setattr(reproduce_mod, "write_figures", interrupting(reproduce_mod.write_figures, KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        reproduce_mod.reproduce(Scenario(duration=2.0, seed=5), out)
    assert snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["paper"]  # no temporary folder left beside it


def test_completed_reproduce_replaces_the_previous_run_whole(tmp_path):
    out, fresh = tmp_path / "paper", tmp_path / "fresh"
    reproduce_mod.reproduce(SHORT, out)
    (out / "regularized" / "fig_from_an_older_version.png").write_bytes(b"stale")
    reproduce_mod.reproduce(Scenario(duration=2.0, seed=5), out)
    reproduce_mod.reproduce(Scenario(duration=2.0, seed=5), fresh)
    assert snapshot(out).keys() == snapshot(fresh).keys()
    assert (out / "summary.json").read_bytes() == (fresh / "summary.json").read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fresh", "paper"]


def test_interrupted_compare_leaves_the_previous_run_exactly(tmp_path, monkeypatch):
    out = tmp_path / "cmp"
    compare_mod.compare(SHORT, out, seeds=[0], controllers=["regularized"])
    before = snapshot(out)
    assert "table.md" in before
    monkeypatch.setattr(compare_mod, "write_figures", interrupting(compare_mod.write_figures, RuntimeError("disk full")))
    with pytest.raises(RuntimeError, match="disk full"):
        compare_mod.compare(SHORT, out, seeds=[1], controllers=["regularized"])
    assert snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["cmp"]


def test_interrupted_disturbance_leaves_the_previous_run_exactly(tmp_path, monkeypatch):
    from snpd.experiments.config import scenario_from_dict

    s = scenario_from_dict({"duration": 7.0, "disturbances": [SLIP]})
    out = tmp_path / "dist"
    disturbance_mod.run_disturbance(s, out)
    before = snapshot(out)
    assert "disturbance.png" in before and "odometry/summary.json" in before
    monkeypatch.setattr(disturbance_mod, "plot_disturbance",
                        interrupting(disturbance_mod.plot_disturbance, KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        disturbance_mod.run_disturbance(scenario_from_dict({"duration": 7.0, "seed": 3, "disturbances": [SLIP]}), out)
    assert snapshot(out) == before
    assert [p.name for p in tmp_path.iterdir()] == ["dist"]


COMMANDS = {
    "reproduce": ["reproduce", "--duration", "1"],
    "compare": ["compare", "--duration", "1", "--seeds", "1"],
    "disturbance": ["experiment", "disturbance", "--duration", "7"],
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_out_is_an_existing_file_exit_2(tmp_path, capsys, command):
    target = tmp_path / "notes.txt"
    target.write_text("mine")
    assert main([*COMMANDS[command], "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(target) in err and "is a file" in err
    assert target.read_text() == "mine"
    assert [p.name for p in tmp_path.iterdir()] == ["notes.txt"]


@pytest.mark.parametrize("command", list(COMMANDS))
def test_out_is_a_folder_that_is_not_a_run_exit_2(tmp_path, capsys, command):
    (tmp_path / "thesis.tex").write_text("mine")
    assert main([*COMMANDS[command], "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(tmp_path) in err and "previous run" in err
    assert snapshot(tmp_path) == {"thesis.tex": b"mine"}


def test_out_below_a_file_exit_2(tmp_path, capsys):
    (tmp_path / "afile").write_text("mine")
    target = tmp_path / "afile" / "run"
    assert main([*COMMANDS["reproduce"], "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and str(target) in err and "not a folder" in err


def test_replacing_a_previous_run_says_so_in_one_line(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main([*COMMANDS["reproduce"], "--out", str(out)]) == 0
    assert "previous run" not in capsys.readouterr().err
    assert main([*COMMANDS["reproduce"], "--out", str(out)]) == 0
    said = [line for line in capsys.readouterr().err.splitlines() if "previous run" in line]
    assert said == [f"snpd reproduce: {out} holds a previous run; it is replaced once this run is complete"]


def test_folder_written_whole_restores_the_previous_run_if_the_swap_fails(tmp_path, monkeypatch):
    import os

    out = tmp_path / "run"
    out.mkdir()
    (out / "summary.json").write_text("{}")
    real = os.replace

    def failing(src, dst):
        if Path(dst) == out:  # the second move (the new folder into place) fails
            if Path(src).name != "run":
                raise OSError(18, "Invalid cross-device link")
        return real(src, dst)

    monkeypatch.setattr(os, "replace", failing)
    with pytest.raises(OSError):
        with folder_written_whole(out) as tmp:
            (tmp / "summary.json").write_text(json.dumps({"new": 1}))
    assert snapshot(out) == {"summary.json": b"{}"}
    assert [p.name for p in tmp_path.iterdir()] == ["run"]


def test_folder_written_whole_error_names_the_key(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    with pytest.raises(ParameterError, match=r"^out_dir="):
        with folder_written_whole(f, name="out_dir"):
            pass


def test_out_holding_the_working_folder_exit_2(tmp_path, monkeypatch, capsys):
    out = tmp_path / "paper"
    reproduce_mod.reproduce(SHORT, out)
    before = snapshot(out)
    monkeypatch.chdir(out / "regularized")
    assert main([*COMMANDS["reproduce"], "--out", ".."]) == 2
    assert "working folder" in capsys.readouterr().err
    assert snapshot(out) == before
