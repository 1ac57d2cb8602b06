"""``snpd view`` (issue 13, Rerun): the .rrd of a reproduce folder read back with Rerun's own reader
(entities, time range, values against timeseries.csv), the command's errors, and the web viewer in
headless Chromium. Tests that need rerun-sdk (the optional ``snpd[view]`` extra) skip without it."""

from __future__ import annotations

import importlib.util
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import snpd
from snpd.cli import main
from snpd.experiments.records import read_timeseries

from rerun_helpers import NEEDS_RERUN, PrintedLines
from rerun_helpers import chunks as _chunks
from rerun_helpers import column as _column

SRC = Path(snpd.__file__).resolve().parents[1]
LABELS = ("regularized", "unregularized")


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("view") / "paper"
    assert main(["reproduce", "--duration", "5", "--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def rrd(reproduced: Path) -> Path:
    pytest.importorskip("rerun", reason=NEEDS_RERUN)
    path = reproduced.parent / "paper.rrd"
    assert main(["view", str(reproduced), "--out", str(path)]) == 0
    return path


def test_recording_holds_both_runs_on_the_floor_and_in_figs_5_to_7(rrd: Path, reproduced: Path):
    from rerun.chunk import RrdReader

    chunks = _chunks(rrd)
    for label in LABELS:
        for path in ("floor/leader", "floor/follower_1", "floor/leader/body", "floor/leader/heading",
                     "floor/trails/leader", "floor/trails/follower_1", "floor/targets/follower_1",
                     "floor/offset_points/follower_1", "errors/follower_1/e_x", "errors/follower_1/e_y",
                     "errors/follower_1/norm", "weights/follower_1/x/w1", "weights/follower_1/y/w2",
                     "commands/follower_1/v", "commands/follower_1/omega",
                     "flags/follower_1/saturated", "flags/valid"):
            assert f"/{label}/{path}" in chunks, f"/{label}/{path} missing"
    # both runs have the same limits: drawn once
    assert [p for p in chunks if p.endswith("/commands/limits/minus_w_max")] == ["/unregularized/commands/limits/minus_w_max"]
    # the default camera is the noise model: no floor tag
    assert not any(p.endswith("reference_tag") for p in chunks)
    assert len(RrdReader(rrd).blueprints()) == 1  # the layout travels with the recording


def test_recording_time_range_and_values_are_the_runs(rrd: Path, reproduced: Path):
    chunks = _chunks(rrd)
    for label in LABELS:
        cols = read_timeseries(reproduced / label / "timeseries.csv")
        robot = chunks[f"/{label}/floor/follower_1"]
        t = _column(robot, "t")
        # every step, on the run's own clock (Rerun keeps nanoseconds)
        np.testing.assert_allclose(t, cols["t"], rtol=0, atol=1e-9)
        w1 = chunks[f"/{label}/weights/follower_1/x/w1"]
        assert _column(w1, "t")[-1] == pytest.approx(cols["t"][-1], abs=1e-9)
        assert _column(w1, "Scalars:scalars")[-1] == cols["w1_x"][-1]  # doubles: exact
        k = 75
        xyz = np.array([row[0] for b in robot for row in b.column("Transform3D:translation").to_pylist()])
        np.testing.assert_allclose(xyz[k], [cols["follower_x"][k], cols["follower_y"][k], 0.0], rtol=1e-6, atol=1e-7)
        np.testing.assert_allclose(_column(chunks[f"/{label}/commands/follower_1/omega"], "Scalars:scalars"), cols["w"])


def test_formation_target_is_the_reference_in_the_leaders_frame(rrd: Path, reproduced: Path):
    # eq (1) inverted: the target of the follower's offset point is the leader's position plus the
    # reference (-0.6, 0) of the config, turned by the leader's heading; the recording derives it
    # from the errors instead, so this checks that derivation
    chunks = _chunks(rrd)
    cols = read_timeseries(reproduced / "regularized" / "timeseries.csv")
    target = np.array([row[0] for b in chunks["/regularized/floor/targets/follower_1"]
                       for row in b.column("Points3D:positions").to_pylist()])
    th = cols["leader_theta"]
    expected = np.column_stack([cols["leader_x"] - 0.6 * np.cos(th), cols["leader_y"] - 0.6 * np.sin(th)])
    np.testing.assert_allclose(target[:, :2], expected, atol=2e-6)


def test_in_a_chain_a_followers_target_is_behind_the_follower_it_follows(tmp_path: Path):
    pytest.importorskip("rerun", reason=NEEDS_RERUN)
    config = tmp_path / "chain.yaml"
    config.write_text("formation: {shape: column, followers: 3, spacing: 0.6, chain: true}\n")
    assert main(["reproduce", "--config", str(config), "--duration", "2", "--out", str(tmp_path / "chain")]) == 0
    out = tmp_path / "chain.rrd"
    assert main(["view", str(tmp_path / "chain" / "regularized"), "--out", str(out)]) == 0
    cols = read_timeseries(tmp_path / "chain" / "regularized" / "timeseries.csv")
    target = np.array([row[0] for b in _chunks(out)["/regularized/floor/targets/follower_3"]
                       for row in b.column("Points3D:positions").to_pylist()])
    th = cols["follower_theta_2"]  # follower 3 follows follower 2, 0.6 m behind it
    expected = np.column_stack([cols["follower_x_2"] - 0.6 * np.cos(th), cols["follower_y_2"] - 0.6 * np.sin(th)])
    np.testing.assert_allclose(target[:, :2], expected, atol=2e-6)


def test_one_run_folder_goes_under_its_name(reproduced: Path, tmp_path: Path):
    pytest.importorskip("rerun", reason=NEEDS_RERUN)
    out = tmp_path / "one.rrd"
    assert main(["view", str(reproduced / "unregularized"), "--out", str(out)]) == 0
    paths = set(_chunks(out))
    assert "/unregularized/floor/follower_1" in paths and not any(p.startswith("/regularized") for p in paths)


def test_a_rendered_run_shows_the_floor_reference_tag(tmp_path: Path):
    pytest.importorskip("rerun", reason=NEEDS_RERUN)
    pytest.importorskip("cv2")
    from snpd.cli.view import load_runs

    run = tmp_path / "render"
    run.mkdir()
    (run / "config.yaml").write_text("camera_kind: render\nrender: {center: [0.5, 1.0]}\n")
    # the scene comes from config.yaml alone; one step of columns is not needed to read it
    (run / "timeseries.csv").write_text("t\n0\n")
    scene = load_runs(run)["render"][1]
    # the renderer's tag, (-0.7, -0.45) from the camera's centre, moved with the centre
    tid, size, where = scene.reference_tag
    assert (tid, size) == (20, 0.30) and where == pytest.approx((-0.2, 0.55, 0.0))


def _err(capsys) -> str:
    return capsys.readouterr().err


@pytest.mark.parametrize("make, says", [
    (lambda d: d / "missing", "RUN_DIR="),
    (lambda d: d, "is not a run folder"),
    (lambda d: (d / "file.txt").write_text("x") and d / "file.txt", "is a file"),
])
def test_not_a_run_folder_is_exit_2_naming_run_dir(tmp_path: Path, capsys, make, says):
    out = tmp_path / "out.rrd"
    assert main(["view", str(make(tmp_path)), "--out", str(out)]) == 2
    err = _err(capsys)
    assert "snpd view: error: RUN_DIR=" in err and says in err and "Traceback" not in err
    assert not out.exists()


def test_a_broken_timeseries_is_exit_2(reproduced: Path, tmp_path: Path, capsys):
    run = tmp_path / "run"
    shutil.copytree(reproduced / "regularized", run)
    (run / "timeseries.csv").write_text("t,valid\n0,0\n1\n")
    assert main(["view", str(run), "--out", str(tmp_path / "x.rrd")]) == 2
    assert "timeseries.csv" in _err(capsys) and not (tmp_path / "x.rrd").exists()


def test_a_bad_config_is_exit_2_naming_the_file_and_key(reproduced: Path, tmp_path: Path, capsys):
    run = tmp_path / "run"
    shutil.copytree(reproduced / "regularized", run)
    (run / "config.yaml").write_text("controller: {d: -1}\n")
    assert main(["view", str(run), "--out", str(tmp_path / "x.rrd")]) == 2
    err = _err(capsys)
    assert "config.yaml: controller.d" in err and not (tmp_path / "x.rrd").exists()


@pytest.mark.parametrize("out, says", [
    ("missing/x.rrd", "does not exist"),
    ("x.png", "must name an .rrd file"),
    (".", "must name an .rrd file"),
])
def test_a_bad_out_is_exit_2_naming_out(reproduced: Path, tmp_path: Path, capsys, monkeypatch, out, says):
    monkeypatch.chdir(tmp_path)
    assert main(["view", str(reproduced), "--out", out]) == 2
    err = _err(capsys)
    assert "snpd view: error: --out=" in err and says in err
    assert list(tmp_path.iterdir()) == []


def test_without_rerun_sdk_it_says_to_install_the_view_extra(reproduced: Path, tmp_path: Path, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun raises ImportError
    assert main(["view", str(reproduced), "--out", str(tmp_path / "x.rrd")]) == 2
    err = _err(capsys)
    assert "rerun-sdk" in err and "pip install 'snpd[view]'" in err and not (tmp_path / "x.rrd").exists()


def test_without_a_display_it_says_how_to_open_the_recording(reproduced: Path, capsys, monkeypatch):
    pytest.importorskip("rerun", reason=NEEDS_RERUN)
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    assert main(["view", str(reproduced)]) == 1
    err = _err(capsys)
    assert "no display" in err and "--serve" in err and "--out" in err


def test_with_a_display_the_viewer_is_spawned_with_the_blueprint(reproduced: Path, tmp_path: Path, monkeypatch):
    rr = pytest.importorskip("rerun", reason=NEEDS_RERUN)
    from rerun.chunk import RrdReader

    spawned = tmp_path / "spawned.rrd"

    def spawn(self, default_blueprint=None, **kwargs):  # the viewer's place taken by a file
        self.save(spawned, default_blueprint=default_blueprint)

    monkeypatch.setenv("DISPLAY", ":0")
    monkeypatch.setattr(rr.RecordingStream, "spawn", spawn)
    assert main(["view", str(reproduced)]) == 0
    reader = RrdReader(spawned)
    assert len(reader.blueprints()) == 1 and "/regularized/floor/leader" in _chunks(spawned)


# --- the web viewer ------------------------------------------------------------------------------


def _listening(port: int) -> list[str]:
    """The local addresses (hex, as /proc/net/tcp writes them) of the sockets listening on ``port``."""
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            if state == "0A" and int(local.rsplit(":", 1)[1], 16) == port:
                out.append(local.rsplit(":", 1)[0])
    return out


def _serve(reproduced: Path, cwd: Path) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(SRC))
    return subprocess.Popen([sys.executable, "-m", "snpd.cli", "view", str(reproduced), "--serve"], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, cwd=cwd)


def _stop(proc: subprocess.Popen) -> None:
    proc.send_signal(signal.SIGTERM)  # snpd view stops the rerun server with it
    proc.wait(timeout=30)
    proc.stdout.close()


def test_serve_listens_on_loopback_only_and_stops_with_snpd(reproduced: Path, tmp_path: Path):
    pytest.importorskip("rerun", reason=NEEDS_RERUN)
    if not Path("/proc/net/tcp").exists():
        pytest.skip("reads the listening sockets from /proc/net/tcp (Linux)")
    from urllib.parse import parse_qs, unquote, urlparse

    proc = _serve(reproduced, tmp_path)
    try:
        url = urlparse(_address(proc))
        grpc = urlparse(unquote(parse_qs(url.query)["url"][0]))
        ports = (url.port, grpc.port)
        assert url.hostname == grpc.hostname == "127.0.0.1"
        for port in ports:  # the web viewer and the gRPC server, on 127.0.0.1 (0100007F) alone
            assert _listening(port) == ["0100007F"], (port, _listening(port))
    finally:
        _stop(proc)
    assert proc.returncode == 0
    assert [_listening(port) for port in ports] == [[], []]  # the rerun server ended with it


# --- the web viewer in headless Chromium -------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]


def _screenshots():
    """scripts/viewer_screenshot.py, whose headless Chromium the README's screenshots are taken with."""
    spec = importlib.util.spec_from_file_location("viewer_screenshot", ROOT / "scripts" / "viewer_screenshot.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


SCREENSHOTS = _screenshots()
CHROMIUM = SCREENSHOTS.find_chromium()


def _near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 40) -> int:
    """How many pixels of ``img`` (h, w, 3) are within ``tol`` of colour ``rgb`` in every channel."""
    return int(np.sum(np.all(np.abs(img.astype(int) - rgb) <= tol, axis=-1)))


def _address(proc: subprocess.Popen, timeout: float = 120.0) -> str:
    """The web viewer's address from the line ``snpd view --serve`` prints once it answers."""
    line = PrintedLines(proc, "snpd view --serve").wait_for("serving on ", timeout)
    return line.split("serving on ", 1)[1].split()[0]


def test_served_web_viewer_shows_the_recording(reproduced: Path, tmp_path: Path):
    pytest.importorskip("rerun", reason=NEEDS_RERUN)
    if CHROMIUM is None:
        pytest.skip("needs Chromium (Debian: apt-get install chromium) to open the web viewer")
    pytest.importorskip("playwright.sync_api", reason="needs the playwright package to drive "
                        "Chromium (pip install playwright; its own browsers are not needed)")
    from PIL import Image

    proc = _serve(reproduced, tmp_path)
    shot = tmp_path / "rerun_view.png"
    try:
        url = _address(proc)
        assert url.startswith("http://127.0.0.1:")
        with SCREENSHOTS.browser_page(url, CHROMIUM) as page:
            # the viewer draws into a canvas: wait (generously: software rendering on a shared
            # machine) until the floor and the plots show the runs' colours
            deadline = time.monotonic() + 180
            while True:
                page.screenshot(path=str(shot))
                img = np.asarray(Image.open(shot).convert("RGB"))
                h, w = img.shape[:2]
                floor, plots = img[int(0.08 * h):int(0.8 * h), :int(0.42 * w)], img[int(0.08 * h):int(0.8 * h), int(0.5 * w):]
                seen = {
                    # the robots' colours, red being in no part of the viewer's own screens
                    "floor: leader": _near(floor, (40, 40, 40)), "floor: follower": _near(floor, (214, 39, 40)),
                    "plots: regularized": _near(plots, (31, 119, 180)), "plots: unregularized": _near(plots, (214, 39, 40)),
                }
                if min(seen.values()) >= 200 or time.monotonic() > deadline:
                    break
                time.sleep(2)
        assert min(seen.values()) >= 200, f"the viewer did not show the recording (pixels of each colour {seen}); see {shot}"
        assert floor.std() > 10 and plots.std() > 10  # not one flat colour
    finally:
        _stop(proc)
