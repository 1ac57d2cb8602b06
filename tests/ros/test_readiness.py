"""Nothing moves before everything is ready (issue 11, items 1-3): the leader driver waits for the
controller's fresh poses of every robot and the recorder's subscriptions, commanding zero, and
gives up naming what never became ready; bringup leaves no working folder behind.

The leader driver's logic runs in this process on the test's clock; the graph tests run
``snpd ros bringup`` with ``TMPDIR`` pointed at a folder of the test's."""

import json
import signal
import subprocess

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from ros_helpers import OFF_03, bag_messages, bringup_cmd, in_process, wait_for_line  # noqa: E402

from snpd.ros import conversions as cv  # noqa: E402


class _Sent:
    def __init__(self):
        self.sent = []

    def publish(self, msg):
        self.sent.append(tuple(cv.twist_from_msg(msg)))


@pytest.fixture
def leader(tmp_path, ros_env, monkeypatch):
    """``make(config, wait_for) -> (node, clock, log)``: a leader driver on the test's clock, its
    log lines in ``log``, its commands in ``node.pub.sent``."""
    from snpd.ros import leader_driver as ld

    clock = [100.0]
    monkeypatch.setattr(ld.LeaderDriverNode, "now_s", lambda self: clock[0])
    with in_process(tmp_path, monkeypatch, ld.LeaderDriverNode, clock) as build:
        def make(config, wait_for):
            node, log = build(config, wait_for=wait_for)
            node.pub = _Sent()
            return node, clock, log

        yield make


def _say(node, name, ready, waiting=""):
    node._on_ready(cv.String(data=json.dumps({"node": name, "ready": ready, "waiting": waiting})))


def test_leader_waits_for_every_node_then_drives(leader):
    node, clock, log = leader({"ros": {"ready_timeout": 5.0}}, "formation_controller,recorder")
    for _ in range(10):
        clock[0] += 0.1
        node._tick()
    _say(node, "formation_controller", False, "no fresh pose of tb3_1")
    _say(node, "someone_else", True)  # not waited for
    _say(node, "recorder", True)
    node._tick()
    assert node.pub.sent and all(c == (0.0, 0.0) for c in node.pub.sent), node.pub.sent
    assert any("formation_controller: no fresh pose of tb3_1" in m for m in log), log
    assert not any("recorder:" in m for m in log[-1:]), log
    _say(node, "formation_controller", True)
    clock[0] += 0.1
    t_ready = clock[0]
    node._tick()
    for _ in range(5):
        clock[0] += 0.1
        node._tick()
    moving = [c for c in node.pub.sent if c != (0.0, 0.0)]
    assert moving and node.t0 == t_ready and not node.done  # the path starts at its time 0 now
    # the path from its start: the command of path time 0.5 s at the last tick
    np.testing.assert_allclose(node.pub.sent[-1], node.path.command(0.5))


def test_leader_gives_up_naming_what_never_became_ready(leader):
    node, clock, log = leader({"ros": {"ready_timeout": 2.0}}, "formation_controller,recorder")
    _say(node, "formation_controller", False, "no fresh pose of tb3_1")
    while not node.done:
        assert clock[0] < 110, "no timeout"
        clock[0] += 0.1
        node._tick()
    assert node.exit_code == 1 and all(c == (0.0, 0.0) for c in node.pub.sent)
    said = log[-1]
    assert "ros.ready_timeout" in said and "formation_controller: no fresh pose of tb3_1" in said, said
    assert "recorder: not heard from" in said and "not moved" in said, said
    assert clock[0] >= 102.0 - 1e-9


def test_leader_without_wait_for_starts_at_once(leader):
    node, clock, _ = leader({}, "''")  # YAML for the empty string
    node._tick()
    assert node.t0 == clock[0]


# --- the graph -----------------------------------------------------------------------------------


def _leftovers(tmp):
    return sorted(p.name for p in tmp.glob("snpd_bringup_*"))


def _logged_at(log, text: str) -> float:
    """The time (the ROS clock, s) of the first line of a node's log that holds ``text``."""
    line = next(ln for ln in log.read_text().splitlines() if text in ln)
    return float(line.split("] [", 2)[1])  # "[INFO] [1797478448.572022949] [node]: ..."


def test_bringup_leader_starts_after_controller_and_recorder(tmp_path, ros_env):
    """A twin run with recording: the leader's first non-zero command comes after the controller's
    first control step (its log line's time) and, in the bag, after the poses and zeros the recorder
    was subscribed to; the run ends normally and leaves no working folder."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    cfg = tmp_path / "in.yaml"
    cfg.write_text(yaml.safe_dump({"follower_initial": OFF_03}))
    bag, logs = tmp_path / "bag", tmp_path / "logs"
    r = subprocess.run(bringup_cmd("--twin", "--config", cfg, "--duration", 3, "--record", bag, "--log-dir", logs),
                       env={**ros_env, "TMPDIR": str(tmp)}, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert _leftovers(tmp) == []
    # by the messages' own times (the leader's TwistStamped stamp, the state's step time "t"), not by
    # when the recorder received them: two topics can arrive in either order
    lead = [(cv.stamp_to_sec(m.header.stamp), *cv.twist_from_msg(m)) for _, m in bag_messages(bag, "/tb3_0/cmd_vel")]
    t_move = next(t for t, v, w in lead if v != 0.0 or w != 0.0)
    # the controller's first step by its log, not the bag: the recorder may have subscribed to its
    # state after that step (the leader waits for both, so the bag's first state can come later)
    t_step = _logged_at(logs / "formation_controller.log", "first control step for tb3_1")
    assert t_step < t_move, (t_step, t_move)
    assert any(m.data[cv.STATE_FIELDS.index("valid")] == 1.0 for _, m in bag_messages(bag, "/tb3_1/formation_state"))
    assert any(t < t_move for t, _, _ in lead), "the recorder did not see the leader's zeros before the start"
    assert any(cv.pose_from_msg(m)[1] < t_move for _, m in bag_messages(bag, "/tb3_1/pose"))
    text = (logs / "leader_driver.log").read_text()
    assert "waiting, commanding zero" in text and "everything ready after" in text and "path finished" in text


def test_bringup_a_pose_that_never_arrives_never_moves_the_leader(tmp_path, ros_env):
    """The follower's pose never arrives: after ros.ready_timeout the leader driver gives up without
    having moved, bringup stops the graph (exit 1), says why, and leaves no working folder."""
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    cfg = tmp_path / "in.yaml"
    cfg.write_text(yaml.safe_dump({"camera_kind": "render", "ros": {
        "ready_timeout": 10.0, "renderer": "one_robot_vision:make_render", "locator": "one_robot_vision:make_locate"}}))
    bag, logs = tmp_path / "bag", tmp_path / "logs"
    r = subprocess.run(bringup_cmd("--twin", "--config", cfg, "--record", bag, "--log-dir", logs),
                       env={**ros_env, "TMPDIR": str(tmp)}, capture_output=True, text=True, timeout=120)
    out = r.stdout + r.stderr
    assert r.returncode == 1, out
    assert "leader_driver exited (1)" in out and "formation_controller: no fresh pose of tb3_1" in out, out
    # the localizer has a publisher on /tb3_1/pose (it never publishes on it): the recorder was ready
    assert "(ros.ready_timeout): formation_controller: no fresh pose of tb3_1; tb3_0 was not moved" in out, out
    assert _leftovers(tmp) == []
    lead = [tuple(cv.twist_from_msg(m)) for _, m in bag_messages(bag, "/tb3_0/cmd_vel")]
    assert lead and all(c == (0.0, 0.0) for c in lead), lead
    truth = [cv.pose_from_msg(m)[0] for _, m in bag_messages(bag, "/tb3_0/ground_truth")]
    assert len(truth) > 10 and np.ptp(np.array(truth)[:, :2], axis=0).max() < 1e-9  # it stayed put


def test_sigterm_to_bringup_stops_the_robots_and_cleans_up(tmp_path, ros_env):
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    logs = tmp_path / "logs"
    proc = subprocess.Popen(bringup_cmd("--twin", "--duration", 60, "--log-dir", logs),
                            env={**ros_env, "TMPDIR": str(tmp)}, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        wait_for_line(logs / "leader_driver.log", "everything ready after", proc)
        assert _leftovers(tmp), "no working folder while running: the test would prove nothing"
        proc.send_signal(signal.SIGTERM)
        out, _ = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, out
    assert "stopped (signal 15)" in out, out
    assert _leftovers(tmp) == []
    assert "shutdown: zero velocity sent" in (logs / "formation_controller.log").read_text()
