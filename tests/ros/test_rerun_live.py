"""``snpd ros bringup --twin --rerun [FILE.rrd] [--serve]`` (issue 13, "A live twin or ROS run
streams while it runs"): the stream written while the twin runs holds the poses and series with
the entities ``snpd view BAG`` gives the recording of the same run, times increasing; the web viewer
listens on 127.0.0.1 only; bad ``--rerun`` values are exit 2 before any node starts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rclpy")
pytest.importorskip("rerun", reason="needs rerun-sdk, the optional view extra (pip install 'snpd[view]')")

from ros_helpers import HERE, OFF_03, bringup_cmd  # noqa: E402

sys.path.insert(0, str(HERE.parent))  # tests/: rerun_helpers
from rerun_helpers import PrintedLines  # noqa: E402
from rerun_helpers import chunks as _chunks  # noqa: E402
from rerun_helpers import times as _times  # noqa: E402

from snpd.cli.main import main  # noqa: E402
from snpd.ros import bringup as bu  # noqa: E402


def test_twin_run_streams_to_a_file_with_the_recordings_entities(tmp_path, ros_env):
    (tmp_path / "twin.yaml").write_text(f"follower_initial: {OFF_03}\n")
    p = subprocess.run(bringup_cmd("--twin", "--config", "twin.yaml", "--duration", 5, "--record", "bag",
                                   "--rerun", "live.rrd", "--log-dir", "logs"),
                       env=ros_env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "streaming to Rerun (file:" in p.stdout and "rerun_bridge" in p.stdout
    live = _chunks(tmp_path / "live.rrd")
    for path in ("floor/leader", "floor/follower_1", "floor/trails/follower_1", "floor/targets/follower_1",
                 "errors/follower_1/norm", "weights/follower_1/x/w1", "commands/follower_1/v", "flags/valid"):
        assert live.get(f"/bag/{path}"), f"/bag/{path} missing or empty: {sorted(live)}"
    # batch after batch, each row once more at most (a batch starts with the last row logged)
    t = _times(live["/bag/floor/follower_1"])
    assert np.all(np.diff(t) >= 0) and t[0] == 0.0 and 2.0 < t[-1] < 60.0, t
    assert np.unique(t).size > 0.8 * t.size
    # afterwards the bag shows the same entities (the name of the run: the --record folder's)
    v = subprocess.run([sys.executable, "-m", "snpd.cli", "view", "bag", "--out", "view.rrd"], env=ros_env,
                       cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert v.returncode == 0, v.stderr
    assert set(live) - {"/"} == set(_chunks(tmp_path / "view.rrd")) - {"/"}
    from rerun.chunk import RrdReader

    assert len(RrdReader(tmp_path / "live.rrd").blueprints()) == 1  # the layout travels with the stream
    assert "batches" in (tmp_path / "logs" / "rerun_bridge.log").read_text()  # its cost, logged at the end


def test_a_consensus_run_streams_its_graphs_links(tmp_path, ros_env):
    """Under consensus the live stream draws the graph's links between the robots (the scene code
    of the recording's view, fed batch by batch): docs/ros.md's ring of three on the twin."""
    import doc_blocks as db
    import yaml

    ring = next(b.text for b in db.blocks(db.ROOT / "docs" / "ros.md") if b.lang == "yaml" and "kind: consensus" in b.text)
    assert yaml.safe_load(ring)["consensus"] == {"graph": "ring"}
    (tmp_path / "ring.yaml").write_text(ring)
    p = subprocess.run(bringup_cmd("--twin", "--config", "ring.yaml", "--duration", 5, "--rerun", "live.rrd",
                                   "--log-dir", "logs"),
                       env=ros_env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    live = _chunks(tmp_path / "live.rrd")
    root = "/live"  # the run's name without --record: the stream's
    links = live.get(f"{root}/floor/links")
    assert links, f"no {root}/floor/links in the stream: {sorted(live)}"
    labels = [row for b in links for row in b.column("LineStrips3D:labels").to_pylist()]
    ring_links = ["1, 2 hear each other", "1, 3 hear each other", "2, 3 hear each other", "1 hears 0", "2 hears 0",
                  "3 hears 0"]
    assert sum(row == ring_links for row in labels) > 0.8 * len(labels), labels[:3]
    strips = [row for b in links for row in b.column("LineStrips3D:strips").to_pylist()]
    ends = np.array([strip for row in strips if len(row) == len(ring_links) for strip in row])
    assert np.all(np.isfinite(ends)) and np.ptp(ends[:, :, 0]) > 0.3, "the links do not join the robots' places"
    for name in ("follower_1", "follower_2", "follower_3"):
        assert live.get(f"{root}/floor/{name}") and live.get(f"{root}/errors/{name}/norm"), name


def _listening(port: int) -> list[str]:
    out = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for row in Path(table).read_text().splitlines()[1:] if Path(table).exists() else []:
            local, state = row.split()[1], row.split()[3]
            if state == "0A" and int(local.rsplit(":", 1)[1], 16) == port:
                out.append(local.rsplit(":", 1)[0])
    return out


def _still_running(pid: int) -> str:
    """What a process that did not end is doing: its children and its threads' wait channels."""
    out = subprocess.run(["ps", "-o", "pid,stat,etime,cmd", "--ppid", str(pid)], capture_output=True, text=True).stdout
    chans = [Path(t, "wchan").read_text() for t in Path(f"/proc/{pid}/task").iterdir()] if Path(f"/proc/{pid}").exists() else []
    return f"children:\n{out}threads waiting in: {chans}"


def test_serve_streams_to_the_web_viewer_on_loopback(tmp_path, ros_env):
    if not Path("/proc/net/tcp").exists():
        pytest.skip("reads the listening sockets from /proc/net/tcp (Linux)")
    from urllib.parse import parse_qs, unquote, urlparse

    # started as a script's background job is ('cmd &': bash starts it with SIGINT ignored, and so
    # does a test run started that way): Ctrl-C / kill -INT must still end the serving
    proc = subprocess.Popen(bringup_cmd("--twin", "--duration", 3, "--serve", "--log-dir", "logs"), env=ros_env,
                            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        lines = PrintedLines(proc)
        line = lines.wait_for("streaming to the web viewer on ")
        url = urlparse(line.split(" on ", 1)[1].split()[0])
        grpc = urlparse(unquote(parse_qs(url.query)["url"][0]))
        assert url.hostname == grpc.hostname == "127.0.0.1"
        for port in (url.port, grpc.port):
            assert _listening(port) == ["0100007F"], (port, _listening(port))
        lines.wait_for("the run has ended; the web viewer serves on")
        assert "first control step: streaming" in (tmp_path / "logs" / "rerun_bridge.log").read_text()
        assert _listening(url.port) == ["0100007F"]  # still serving after the run
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"bringup did not end within 60 s of Ctrl-C; {_still_running(proc.pid)}") from None
        assert code == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
    assert _listening(url.port) == [] and _listening(grpc.port) == []  # the viewer ended with bringup


@pytest.fixture
def no_nodes(monkeypatch, tmp_path):
    def start(self, env, log_dir=None):
        raise AssertionError(f"node {self.name} started")

    monkeypatch.setattr(bu.NodeProcess, "start", start)
    monkeypatch.chdir(tmp_path)


@pytest.mark.parametrize("args, says", [
    (["--rerun"], "--rerun=(no file: the native viewer): no display to open the viewer on: give --rerun FILE.rrd"),
    (["--rerun", "live.png"], "--rerun='live.png': must name an .rrd file"),
    (["--rerun", "missing/live.rrd"], "--rerun='missing/live.rrd': folder"),
    (["--rerun", "."], "--rerun='.': must name an .rrd file"),
])
def test_bad_rerun_is_exit_2_before_any_node(tmp_path, capsys, monkeypatch, no_nodes, args, says):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    before = sorted(os.listdir(tmp_path))
    assert main(["ros", "bringup", "--twin", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"snpd ros bringup: error: {says}"), err
    assert sorted(os.listdir(tmp_path)) == before  # nothing written


def test_without_rerun_sdk_rerun_is_exit_2(tmp_path, capsys, monkeypatch, no_nodes):
    monkeypatch.setitem(sys.modules, "rerun", None)  # import rerun fails
    assert main(["ros", "bringup", "--twin", "--rerun", "live.rrd"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snpd ros bringup: error: --rerun='live.rrd': snpd ros bringup --rerun needs rerun-sdk"), err
    assert "pip install 'snpd[view]'" in err


def test_stream_turns_detections_on_unless_the_config_says(tmp_path):
    from snpd.ros.settings import load_settings

    render = tmp_path / "render.yaml"
    render.write_text("camera_kind: render\n")
    s = bu.with_detections(load_settings(render), str(render), {}, twin=True, localizer=True)
    assert bu.detections_every(s) == bu.DETECTIONS_EVERY
    render.write_text("camera_kind: render\nvision: {detections_every: 0}\n")
    assert bu.detections_every(bu.with_detections(load_settings(render), str(render), {}, True, True)) == 0
    # the model camera has no localizer: nothing to draw
    assert bu.with_detections(load_settings(None), None, {}, True, True).vision is None
    nodes = bu.graph_nodes(s, Path("c.yaml"), twin=True, rerun="file:/x.rrd")
    bridge = next(n for n in nodes if n.name == "rerun_bridge")
    assert bridge.params["camera"] == "true" and bridge.params["label"] == "live"
    assert "rerun_bridge" in next(n for n in nodes if n.name == "leader_driver").params["wait_for"]


def test_the_bridge_alone_names_a_bad_target(ros_env):
    p = subprocess.run([sys.executable, "-m", "snpd.ros.rerun_bridge", "--ros-args", "-p", "rerun:=live.rrd"], env=ros_env,
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "rerun='live.rrd': must be file:PATH.rrd, grpc:URL" in p.stderr, p.stderr


def test_render_run_streams_the_annotated_camera(tmp_path, ros_env):
    """The bridge shows /camera/detections/compressed's JPEGs (without a recording: the stream alone
    turns the detections on)."""
    pytest.importorskip("cv2")
    (tmp_path / "render.yaml").write_text(f"camera_kind: render\nfollower_initial: {OFF_03}\n")
    p = subprocess.run(bringup_cmd("--twin", "--config", "render.yaml", "--duration", 5, "--rerun", "live.rrd",
                                   "--log-dir", "logs"), env=ros_env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    live = _chunks(tmp_path / "live.rrd")
    t = _times(live.get("/live/camera/image", []))
    assert len(t) >= 3 and np.all(np.diff(t) > 0), (sorted(live), t)
