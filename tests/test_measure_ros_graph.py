"""scripts/measure_ros_graph.py reads the numbers the graph tests print: each test's own lines (a
pytest -v -s log interleaves them with node ids), every measure found, nothing written on a failure.
The script itself runs the ROS tests (minutes); here its reading is checked on a log as pytest writes it."""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("measure_ros_graph", ROOT / "scripts" / "measure_ros_graph.py")
mrg = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(mrg)

LOST_IN, LOST_APART = f"{mrg.LOST}[localizer_in_controller]", f"{mrg.LOST}[localizer_apart]"
LOG = f"""============================= test session starts ==============================
collecting ... collected 7 items

{mrg.MODEL} true formation error >= 20 s: max 0.41 cm
markers: 121 arrays, per array median 0.52 ms, p99 3.10 ms
latency pose->cmd_vel: {{'samples': 611, 'median_s': 0.0031, 'p99_s': 0.0377, 'max_s': 0.05}}
PASSED
{mrg.EDGES} pose loss -> zero command: 467 ms (stale limit 500 ms)
PASSED
{mrg.RENDER}
render mode: true formation error >= 20 s: max 0.29 cm
localizer stop -> zero cmd_vel: 470 ms after the last pose's stamp, 380 ms after its arrival (stale limit 500 ms)
latency exposure->cmd_vel: median 86.0 ms; image publication->cmd_vel (nominal 66.7 ms image delay): median 19.3, p99 48.0 ms (720 steps); pose->cmd_vel at the recorder: median 3.1, p99 9.0 ms
localizer per frame: 731 frames, median 11.5 ms, p99 28.0 ms, max 33.0 ms; 720 poses published
twin: 740 frames, median 10.5 ms, p99 14.0 ms
PASSED
{LOST_IN} tb3_1 after tb3_3 was lost: 150 commands in 5 s, v 0.050..0.088 m/s
tb3_2: zero 477 ms after tb3_3's last pose (stale limit 500 ms)
tb3_3: zero 478 ms after tb3_3's last pose (stale limit 500 ms)
PASSED
{LOST_APART} tb3_1 after tb3_3 was lost: 149 commands in 5 s, v 0.051..0.086 m/s
tb3_2: zero 461 ms after tb3_3's last pose (stale limit 500 ms)
tb3_3: zero 462 ms after tb3_3's last pose (stale limit 500 ms)
PASSED
{mrg.CRASH}[model]
model: zero on every cmd_vel 63 ms after kill -9; bringup exited 1.2 s after it
PASSED
{mrg.CRASH}[render_composed]
render_composed: zero on every cmd_vel 118 ms after kill -9; bringup exited 1.4 s after it
PASSED

============================== 7 passed in 200.00s ==============================
"""


def test_every_measure_is_read_from_its_own_tests_lines():
    out = mrg.outputs(LOG)
    assert set(out) == set(mrg.TESTS)
    got = {m.what: mrg.value(m, out[m.test]) for m in mrg.MEASURES}
    by = {re.sub(r"\W+", " ", k): v for k, v in got.items()}

    def one(*words):
        (value,) = [v for k, v in by.items() if all(w in k for w in words)]
        return value

    assert one("model camera", "true formation error") == 0.41 and one("rendered", "true formation error") == 0.29
    assert one("pose cmd_vel at the recorder median") == pytest.approx(3.1)  # the dict's seconds, in ms
    assert one("pose cmd_vel at the recorder p99") == pytest.approx(37.7)
    assert one("markers", "median") == 0.52 and one("markers", "p99") == 3.10
    assert one("poses stop") == 467
    assert one("after the last pose s stamp") == 470 and one("after the last pose s arrival") == 380
    assert one("exposure") == 86.0 and one("image publication", "median") == 19.3 and one("image publication", "p99") == 48.0
    assert one("detect", "median") == 11.5 and one("detect", "p99") == 28.0 and one("render per frame") == 10.5
    # each variant's own numbers: the localizer apart is not read from the in-controller test's lines
    assert one("localizer in the controller", "tb3_2 zero") == 477 and one("localizer apart", "tb3_2 zero") == 461
    assert one("localizer apart", "tb3_3 zero") == 462 and one("localizer apart", "least") == 0.051
    assert one("localizer in the controller", "greatest") == 0.088
    assert got["model camera: kill -9 of the controller -> zero on every robot's cmd_vel (bringup's stop_robots)"] == 63
    assert got["rendered, localizer in the controller: kill -9 of the controller -> zero on every robot's cmd_vel "
               "(bringup's stop_robots)"] == 118


def test_a_failed_tests_summary_line_does_not_replace_its_output():
    out = mrg.outputs(LOG + f"FAILED {mrg.EDGES} - AssertionError\n")
    assert "pose loss -> zero command: 467 ms" in out[mrg.EDGES]


def test_a_missing_line_names_the_test_and_the_pattern():
    log = LOG.replace("tb3_2: zero 461 ms", "tb3_2: no zero")
    out = mrg.outputs(log)
    (measure,) = [m for m in mrg.MEASURES if m.test == LOST_APART and "tb3_2" in m.what]
    with pytest.raises(ValueError, match=re.escape(LOST_APART)):
        mrg.value(measure, out[LOST_APART])


def test_the_page_has_every_measure_per_run_and_its_range(monkeypatch):
    out = mrg.outputs(LOG)
    run = {m.what: mrg.value(m, out[m.test]) for m in mrg.MEASURES}
    faster = {k: v * 0.5 for k, v in run.items()}
    text = mrg.page([run, faster], "--runs 2", (0.5, 1.0))
    assert "| what | run 1 | run 2 | range |" in text
    row = next(line for line in text.splitlines() if line.startswith("| model camera: poses stop"))
    assert row.endswith("| 467.0 | 233.5 | 233.5–467.0 |"), row
    assert sum(line.startswith("| ") for line in text.splitlines()) == 1 + len(mrg.MEASURES)  # the header and a row each


def test_page_only_writes_the_page_again_from_the_numbers_beside_it(tmp_path):
    import json

    out = mrg.outputs(LOG)
    run = {m.what: mrg.value(m, out[m.test]) for m in mrg.MEASURES}
    kept = {"argline": "--runs 1", "loads": [0.2, 0.4], "day": "2026-12-17", "runs": [run]}
    (tmp_path / "ros_measured.json").write_text(json.dumps(kept))
    assert mrg.main(["--out", str(tmp_path / "ros_measured.md"), "--page-only"]) == 0
    text = (tmp_path / "ros_measured.md").read_text()
    assert text == mrg.page([run], "--runs 1", (0.2, 0.4), "2026-12-17")
    assert "| 467 | 467–467 |" in text and "2026-12-17" in text  # whole milliseconds as the test printed them
