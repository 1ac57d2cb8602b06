"""A node that dies without its shutdown leaves no robot driving (issue 13): ``kill -9`` of the
formation controller (separately, and in render mode the controller with the localizer in its
process) on the live twin graph of ``snpd ros bringup --twin``; bringup's guard sends zero on every
robot's cmd_vel, the twin's robots stop, bringup exits non-zero naming the dead node.

The twin keeps a robot's last command until a new one comes (snpd.ros.twin ``_on_cmd`` ->
``TurtleBot3.command``; no timeout, as turtlebot3_node has none): without the guard the follower,
whose driver was killed, keeps its last non-zero command and moves until the twin stops.
Bounds are generous (a noisy 2-core machine): the order of events is what is checked, not a time."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")

from ros_helpers import OFF_03, CmdProbe, bringup_cmd, wait_for_line  # noqa: E402

ROBOTS = ["tb3_0", "tb3_1"]


def _child(pid: int, module: str, timeout: float = 10.0) -> int:
    """The pid of bringup's child process running ``python -m module``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for task in os.listdir(f"/proc/{pid}/task"):
            for child in open(f"/proc/{pid}/task/{task}/children").read().split():
                try:
                    cmdline = open(f"/proc/{child}/cmdline").read().split("\0")
                except FileNotFoundError:
                    continue
                if module in cmdline:
                    return int(child)
        time.sleep(0.1)
    raise AssertionError(f"no child process {module} of bringup")


@pytest.mark.parametrize("mode", ["model", "render_composed"])
def test_kill_9_of_the_controller_stops_every_robot(tmp_path, ros_env, mode):
    if mode == "render_composed":
        pytest.importorskip("cv2")
    config = {"duration": 300, "follower_initial": OFF_03}
    if mode == "render_composed":
        config.update(camera_kind="render", ros={"localizer_in_controller": True})
    cfg = tmp_path / "in.yaml"
    cfg.write_text(yaml.safe_dump(config))
    logs = tmp_path / "logs"
    proc = subprocess.Popen(bringup_cmd("--twin", "--config", cfg, "--log-dir", logs), env=ros_env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    probe = CmdProbe(ROBOTS)
    try:
        wait_for_line(logs / "formation_controller.log", "first control step", proc, timeout=120)
        probe.spin(3.0)  # the follower follows the moving leader
        for n in ROBOTS:
            last = np.array(probe.truth[n][-10:])
            assert np.hypot(*(last[-1, 1:] - last[0, 1:])) > 0.005, f"{n} is not moving before the kill"
        assert abs(probe.cmd["tb3_1"][-1][1]) > 0.01, "the follower is not commanded to move before the kill"
        victim = _child(proc.pid, "snpd.ros.formation_controller")
        os.kill(victim, signal.SIGKILL)
        t_kill = time.monotonic()
        probe.spin(60.0, until=lambda: proc.poll() is not None)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.wait(30)
        probe.close()
    first_zero = {}
    for n in ROBOTS:
        after = [c for c in probe.cmd[n] if c[0] > t_kill]
        assert after and after[-1][1:] == (0.0, 0.0), f"{n}: the last command after the kill is not zero: {after[-3:]}"
        first_zero[n] = next(c[0] for c in after if c[1:] == (0.0, 0.0)) - t_kill
        # the twin's ground truth came to rest before the twin stopped: its last 0.2 s do not move
        truth = np.array([p for p in probe.truth[n] if p[0] > t_kill])
        assert truth.size, f"{n}: no ground truth after the kill"
        rest = truth[truth[:, 0] >= truth[-1, 0] - 0.2]
        moved = np.hypot(*(rest[-1, 1:] - rest[0, 1:]))
        assert len(rest) >= 2 and moved < 1e-3, f"{n} still moving at the end ({moved * 1e3:.1f} mm in 0.2 s)"
    assert proc.returncode == 1, (out, err)
    assert "ERROR: formation_controller died (return code -9, killed by SIGKILL)" in err, err
    assert "formation_controller exited (-9)" in out, out
    print(f"\n{mode}: zero on every cmd_vel {1e3 * max(first_zero.values()):.0f} ms after kill -9; "
          f"bringup exited {time.monotonic() - t_kill:.1f} s after it")


def test_snpd_ros_stop_sends_zeros_of_the_configured_type_alone(tmp_path, ros_env):
    cfg = tmp_path / "twist.yaml"
    cfg.write_text(yaml.safe_dump({"ros": {"cmd_vel_type": "Twist"}}))
    probe = CmdProbe(ROBOTS, "Twist", truth=False)
    try:
        stop = subprocess.Popen([sys.executable, "-m", "snpd.cli", "ros", "stop", "--config", str(cfg)], env=ros_env,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        probe.spin(60.0, until=lambda: stop.poll() is not None)
        out = stop.communicate(timeout=30)[0]
        probe.spin(0.5)
    finally:
        probe.close()
    assert stop.returncode == 0, out
    for n in ROBOTS:
        assert len(probe.cmd[n]) >= 3 and all(c[1:] == (0.0, 0.0) for c in probe.cmd[n]), (n, probe.cmd[n])


def test_snpd_ros_stop_names_a_bad_key_and_sends_nothing(tmp_path):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(yaml.safe_dump({"ros": {"cmd_vel_type": "Twst"}}))
    p = subprocess.run([sys.executable, "-m", "snpd.cli", "ros", "stop", "--config", str(cfg)], capture_output=True, text=True)
    assert p.returncode == 2 and p.stderr.startswith("snpd ros stop: error: ros.cmd_vel_type='Twst'"), p.stderr
    assert "Traceback" not in p.stderr


def test_orderly_exit_codes_are_not_crashes():
    from snpd.ros.bringup import crashed

    assert [crashed(c) for c in (None, 0, 1, 2)] == [False] * 4
    assert [crashed(c) for c in (-9, -11, -15, 3, 134)] == [True] * 5
