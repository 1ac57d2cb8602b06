"""The graph with real ROS 2 middleware: separate processes, LOCALHOST discovery, a unique domain per test."""

import math
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from ros_helpers import OFF_03, node_cmd, twin_graph, wait_first_control_step  # noqa: E402
from ros_helpers import true_formation_error as _true_error  # noqa: E402

from snpd.ros.analyze import analyze, read_bag  # noqa: E402


def test_twin_holds_formation_and_sigterm_leaves_zero(tmp_path, ros_env):
    settings, graph, bag = twin_graph(tmp_path, ros_env, {"duration": 60, "follower_initial": OFF_03})
    graph.start()
    try:
        # discovery takes a few seconds: wait for the first control step, then 20 s of formation
        wait_first_control_step(graph, tmp_path / "formation_controller.log")
        # + 3.5 s: the recorder may discover the state topic a second or two after the first step
        assert graph.wait(timeout=24.5) == "timeout", "a node died"
        ctrl = graph.nodes["formation_controller"].proc
        ctrl.send_signal(signal.SIGTERM)
        assert ctrl.wait(5) == 0
        time.sleep(0.5)
    finally:
        graph.stop()
    data = read_bag(bag, settings)
    f = settings.ros.followers[0]
    # formation: started 0.3 m off, under 3 cm from 20 s after the first control step on
    st = data["state"][f]
    t_first = st[st[:, 3] == 1.0][0, 2]  # stamp column of the first control step
    t, err = _true_error(data, settings)
    from snpd.control.formation import offset_point, relative_pose
    from snpd.ros.twin import initial_poses

    start = initial_poses(settings)  # where the twin put the robots
    xh, yh = offset_point(relative_pose(start[0], start[1]), settings.scenario.controller.d)
    assert math.isclose(math.hypot(-0.6 - xh, 0.0 - yh), 0.3)
    late = (t >= t_first + 20.0) & (t <= st[-1, 1])
    assert late.sum() > 20, "the run did not last 20 s past the first control step"
    print(f"true formation error >= 20 s: max {err[late].max() * 100:.2f} cm")
    assert err[late].max() < 0.03
    # SIGTERM: the last command on cmd_vel is zero, and it was moving before
    cmd = data["cmd"][f]
    assert np.abs(cmd[:-5, 1]).max() > 0.05
    assert cmd[-1, 1] == 0.0 and cmd[-1, 2] == 0.0
    log = (tmp_path / "formation_controller.log").read_text()
    assert log.count("shutdown: zero velocity sent") == 1
    markers = re.search(r"markers: (\d+) arrays, per array median ([\d.]+) ms, p99 ([\d.]+) ms", log)
    assert markers and int(markers.group(1)) > 50, "the controller logged no markers' cost"  # 5 Hz over ~24 s
    print(f"markers: {markers.group(0).split(': ', 1)[1]}")
    # the recording analyses into the figures and summary of `snpd reproduce`
    s = analyze(bag, tmp_path / "analysis")
    for name in ("fig5_errors.png", "fig6_weights.png", "fig7_controls.png", "summary.json", "timeseries.csv"):
        assert (tmp_path / "analysis" / name).is_file()
    assert s["error_source"] == "ground_truth" and s["recording"]["latency"]["samples"] > 100
    print("latency pose->cmd_vel:", s["recording"]["latency"])


def _spin_for(node, seconds, tick=None, rate=30.0):
    import rclpy

    end = time.monotonic() + seconds
    nxt = time.monotonic()
    while time.monotonic() < end:
        if tick is not None and time.monotonic() >= nxt:
            tick()
            nxt += 1.0 / rate
        rclpy.spin_once(node, timeout_sec=0.002)


def test_controller_edges_nan_out_of_order_stale(tmp_path, ros_env):
    """The controller alone, fed by this test: NaN pose -> zero; out-of-order -> dropped, logged;
    poses stop -> zero within the stale limit; a bad parameter change is rejected with its reason."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile

    from snpd.ros import conversions as cv

    log = open(tmp_path / "ctrl.log", "w")
    proc = subprocess.Popen(node_cmd("formation_controller", **{"ros.log_period": 0.2}), env=ros_env, stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("edge_tester")
    try:
        qos = QoSProfile(depth=50)
        pub = {n: node.create_publisher(cv.PoseStamped, f"/{n}/pose", qos) for n in ("tb3_0", "tb3_1")}
        got = []
        node.create_subscription(cv.TwistStamped, "/tb3_1/cmd_vel",
                                 lambda m: got.append((time.monotonic(), *cv.twist_from_msg(m))), qos)
        state = {"nan": False, "old": False, "last_stamp": None}

        def tick():
            now = node.get_clock().now().nanoseconds * 1e-9
            stamp = now - 0.1 if state["old"] else now
            pub["tb3_0"].publish(cv.pose_to_msg((0.0, 0.0, 0.0), stamp))
            pub["tb3_1"].publish(cv.pose_to_msg((math.nan, 0, 0) if state["nan"] else (-0.8, 0.25, 0.0), stamp))
            state["last_stamp"] = (time.monotonic(), stamp)

        deadline = time.monotonic() + 15
        while node.count_subscribers("/tb3_1/pose") == 0 or node.count_publishers("/tb3_1/cmd_vel") == 0:
            assert time.monotonic() < deadline, "controller did not come up"
            _spin_for(node, 0.1)
        _spin_for(node, 1.5, tick)
        moving = [g for g in got if g[1] != 0.0 or g[2] != 0.0]
        assert moving, "no command from valid poses"
        assert all(abs(v) <= 0.2 + 1e-12 and abs(w) <= 0.9 + 1e-12 for _, v, w in got)
        # NaN pose -> zero at once
        n0 = len(got)
        state["nan"] = True
        _spin_for(node, 0.1, tick)
        state["nan"] = False
        assert any(v == 0.0 and w == 0.0 for _, v, w in got[n0:])
        _spin_for(node, 0.5, tick)
        # out-of-order stamps -> dropped (no new command from them), logged
        state["old"] = True
        _spin_for(node, 0.2, tick)
        state["old"] = False
        _spin_for(node, 0.5, tick)
        # a bad parameter change is rejected with its reason
        from rcl_interfaces.srv import SetParameters

        cli = node.create_client(SetParameters, "/formation_controller/set_parameters")
        assert cli.wait_for_service(timeout_sec=5)
        req = SetParameters.Request(parameters=[Parameter("ros.stale_limit", value=-1.0).to_parameter_msg()])
        fut = cli.call_async(req)
        while not fut.done():
            _spin_for(node, 0.05, tick)
        res = fut.result().results[0]
        assert not res.successful and "ros.stale_limit" in res.reason
        # poses stop -> zero within the stale limit of the last pose
        _spin_for(node, 0.3, tick)
        t_last, _ = state["last_stamp"]
        n1 = len(got)
        _spin_for(node, 1.0)
        zeros = [t for t, v, w in got[n1:] if v == 0.0 and w == 0.0]
        assert zeros, "no zero command after the poses stopped"
        dt = zeros[0] - t_last
        print(f"pose loss -> zero command: {dt * 1e3:.0f} ms (stale limit 500 ms)")
        assert 0.3 < dt <= 0.5 + 0.03
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.send_signal(signal.SIGTERM)
        proc.wait(5)
        log.close()
    text = (tmp_path / "ctrl.log").read_text()
    assert "non-finite pose" in text and "commanding zero velocity: bad pose of tb3_1" in text
    assert "out of order" in text and "stale pose" in text and "rejected parameter change" in text


def test_bad_parameter_exits_with_reason(ros_env):
    r = subprocess.run(node_cmd("formation_controller", **{"ros.cmd_vel_type": "Twistie"}), env=ros_env,
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and "ros.cmd_vel_type" in r.stderr


def test_localizer_rejects_bad_images_and_camera_info(tmp_path, ros_env):
    import rclpy
    from rclpy.qos import QoSProfile, qos_profile_sensor_data

    from snpd.ros import conversions as cv
    from snpd.ros.images import Intrinsics

    log = open(tmp_path / "loc.log", "w")
    proc = subprocess.Popen(node_cmd("localizer", **{"ros.locator": "fake_vision:make_locate", "ros.log_period": 0.1}),
                            env=ros_env, stdout=log, stderr=subprocess.STDOUT)
    rclpy.init()
    node = rclpy.create_node("loc_tester")
    try:
        qos = QoSProfile(depth=50)
        img_pub = node.create_publisher(cv.Image, "/camera/image_raw", qos_profile_sensor_data)
        info_pub = node.create_publisher(cv.CameraInfo, "/camera/camera_info", qos)
        poses = []
        node.create_subscription(cv.PoseStamped, "/tb3_0/pose", lambda m: poses.append(cv.pose_from_msg(m)), qos)
        deadline = time.monotonic() + 15
        while node.count_subscribers("/camera/image_raw") == 0 or node.count_publishers("/tb3_0/pose") == 0:
            assert time.monotonic() < deadline, "localizer did not come up"
            _spin_for(node, 0.1)
        good = Intrinsics(8, 6, 500.0, 500.0, 4.0, 3.0)
        img = np.full((6, 8), 50, np.uint8)

        def send(info, image, stamp):
            if info is not None:
                info_pub.publish(info)
            _spin_for(node, 0.05)
            img_pub.publish(image)
            _spin_for(node, 0.15)

        # the graph shows the localizer's subscriptions before its readers have matched these
        # publishers (a best-effort image sent then is lost): valid frames until one gives a pose
        k = 0
        while not poses:
            assert time.monotonic() < deadline + 15, "no pose from a valid image"
            k += 1
            send(cv.camera_info_msg(good, 0.01 * k), cv.image_msg(img, 0.01 * k), 0.01 * k)
        poses.clear()
        bad_info = cv.camera_info_msg(good, 1.0)
        bad_info.k = [0.0] * 9
        send(bad_info, cv.image_msg(img, 1.0), 1.0)          # zero focal length: no pose
        send(cv.camera_info_msg(good, 2.0), cv.image_msg(np.zeros((4, 4), np.uint8), 2.0), 2.0)  # wrong size
        m = cv.image_msg(img, 3.0)
        m.encoding = "yuv422"
        send(None, m, 3.0)                                   # unsupported encoding
        m = cv.image_msg(img, 4.0)
        m.data = b""
        send(None, m, 4.0)                                   # empty
        send(None, cv.image_msg(np.full((6, 8), 255, np.uint8), 5.0), 5.0)  # locate returns NaN
        assert poses == []
        send(None, cv.image_msg(img, 6.0), 6.0)              # valid
        _spin_for(node, 0.3)
        assert len(poses) == 1 and poses[0][1] == 6.0 and np.allclose(poses[0][0], (0.5, 0.0, 0.0))
    finally:
        node.destroy_node()
        rclpy.shutdown()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(5) == 0
        log.close()
    text = (tmp_path / "loc.log").read_text()
    for reason in ("focal length", "camera_info says 8x6", "unsupported encoding", "has no data", "bad pose for tb3_0"):
        assert reason in text, reason


def test_cli_bringup_twin_record_and_analyze(tmp_path, ros_env):
    bag, out = tmp_path / "bag", tmp_path / "out"
    r = subprocess.run([sys.executable, "-m", "snpd.cli", "ros", "bringup", "--twin", "--duration", "4", "--record", str(bag),
                        "--log-dir", str(tmp_path / "logs")], env=ros_env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    r = subprocess.run([sys.executable, "-m", "snpd.cli", "analyze", str(bag), "--out", str(out)], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr
    assert (out / "fig5_errors.png").is_file() and (out / "summary.json").is_file()
