"""The ROS graph runs the consensus controller (issue 14): a step of every follower that hears them
once robot 0's and the followers' poses of one frame are in, the safety gates per follower over the
robots it hears, the graph's links on /formation/markers, and the twin with three robots on a ring.

The node tests build the controller in this process on the test's clock and call its callbacks
with real messages (as tests/ros/test_safety_live.py does): the node's logic without timing races.
"""

import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from ros_helpers import Clocked, send_poses

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/: doc_blocks
import doc_blocks as db  # noqa: E402

from snpd.control.consensus import ConsensusController
from snpd.control.formation import saturate
from snpd.experiments.build import formation_of, graph_of
from snpd.ros.consensus_steps import graph_links
from snpd.ros.markers import FormationMarkers
from snpd.ros.settings import settings_from_dict
from snpd.ros.state_layout import STATE_FIELDS

FOLLOWERS = ["tb3_1", "tb3_2", "tb3_3"]
# docs/ros.md's "Consensus" block, run on the twin below as written; without its path and duration
# for the node tests
RING_YAML = next(b.text for b in db.blocks(db.ROOT / "docs" / "ros.md") if b.lang == "yaml" and "kind: consensus" in b.text)
RING_TWIN = yaml.safe_load(RING_YAML)
RING = {k: v for k, v in RING_TWIN.items() if k not in ("duration", "path")}
assert RING["ros"]["followers"] == FOLLOWERS and RING["consensus"] == {"graph": "ring"}
LINE = {**RING, "consensus": {"graph": "line"}}
# off their places (-0.5, 0.5), (-0.5, -0.5), (-1, 1) by a few cm, each its own way (d = 0.1)
WHERE = {"tb3_0": (0.0, 0.0, 0.0), "tb3_1": (-0.65, 0.55, 0.1), "tb3_2": (-0.55, -0.45, -0.1), "tb3_3": (-1.1, 0.95, 0.0)}
LEAD_CMD = (0.1, 0.05)


def _cmds(node, f):
    from snpd.ros import conversions as cv

    return [(t, *cv.twist_from_msg(m)) for t, m in node.cmd_pub[f].sent]


def _node(node_factory, config):
    from snpd.ros import conversions as cv

    node, clock, log = node_factory(config)
    node.state_pub = {f: Clocked(clock) for f in node.state_pub}
    node._on_leader_cmd(cv.make_twist("TwistStamped", *LEAD_CMD, clock[0]))
    return node, clock, log


def test_every_follower_steps_once_its_frame_is_in_and_as_the_consensus_controller_does(node_factory):
    node, clock, log = _node(node_factory, RING)
    stamp = clock[0]
    send_poses(node, stamp, {n: WHERE[n] for n in ("tb3_0", "tb3_1", "tb3_2")})
    assert all(_cmds(node, f) == [] for f in FOLLOWERS), "a ring follower stepped without every pose it hears"
    send_poses(node, stamp, {"tb3_3": WHERE["tb3_3"]})
    # what the controller of the simulator computes on the same frame
    s = settings_from_dict(RING)
    expected = ConsensusController(graph_of(s.scenario), s.scenario.controller)
    expected.reference = formation_of(s.scenario).positions()
    got = {n: node.gates[n].pose for n in WHERE}  # as the messages carried them (theta by a quaternion)
    np.testing.assert_allclose(np.array(list(got.values())), np.array(list(WHERE.values())), atol=1e-12)
    stamp = node.gates["tb3_0"].stamp
    out = expected.step(got["tb3_0"], [got[f] for f in FOLLOWERS], np.array([LEAD_CMD] * 3), stamp)
    lim = s.scenario.controller.limits
    v, w, _ = saturate(out.v, out.w, lim.v_max, lim.w_max)
    assert node.consensus.controller.neuron_x.k == 1, "not one step of all followers together"
    for j, f in enumerate(FOLLOWERS):
        cmds = _cmds(node, f)
        assert len(cmds) == 1 and cmds[0][1:] == (v[j], w[j]), (f, cmds, v[j], w[j])
        assert abs(cmds[0][1]) + abs(cmds[0][2]) > 0.01, cmds
        (_, state), = node.state_pub[f].sent
        row = dict(zip(STATE_FIELDS, state.data))
        assert row["valid"] == 1.0 and row["stamp"] == stamp
        assert (row["e_x"], row["e_y"]) == (out.e_x[j], out.e_y[j])  # the consensus errors
        assert (row["leader_x"], row["follower_x"]) == (got["tb3_0"][0], got[f][0])
    assert "ready: fresh poses of every robot" in log
    # the same frame again steps nobody
    send_poses(node, stamp, WHERE)
    assert all(len(_cmds(node, f)) == 1 for f in FOLLOWERS)


@pytest.mark.parametrize("config, stopped", [(RING, FOLLOWERS), (LINE, ["tb3_2", "tb3_3"])])
def test_a_follower_whose_poses_stop_stops_those_that_hear_it_within_the_stale_limit(node_factory, config, stopped):
    """tb3_3's poses stop (a lost tag): on the ring every follower hears it, on the line 1 - 2 - 3 only
    tb3_2 (and tb3_3 itself); the others keep being controlled."""
    node, clock, log = _node(node_factory, config)
    limit = node.settings.ros.stale_limit
    frame = 1.0 / 30.0
    last_full = None
    for k in range(90):  # 3 s of frames; tb3_3 is lost from 1 s on
        from snpd.ros import conversions as cv

        node._on_leader_cmd(cv.make_twist("TwistStamped", *LEAD_CMD, clock[0]))
        seen = {n: p for n, p in WHERE.items() if k < 30 or n != "tb3_3"}
        send_poses(node, clock[0], seen)
        if k < 30:
            last_full = clock[0]
        for _ in range(2):  # the 50 Hz watchdog between frames
            clock[0] += frame / 2
            node._watchdog()
    for f in FOLLOWERS:
        cmds = np.array(_cmds(node, f))
        moving = cmds[np.abs(cmds[:, 1]) + np.abs(cmds[:, 2]) > 0]
        assert moving.size and moving[0, 0] < last_full, f"{f} was never commanded"
        if f in stopped:
            after = cmds[cmds[:, 0] > last_full]
            zero = np.flatnonzero((after[:, 1] == 0.0) & (after[:, 2] == 0.0))
            assert zero.size, f"{f} got no zero"
            t_zero = after[zero[0], 0]
            assert t_zero - last_full <= limit, (f, t_zero - last_full)
            assert np.all(after[zero[0]:, 1:] == 0.0), f"{f} moved again without the poses it hears"
            assert np.all(np.abs(cmds[:, 1]) <= 0.2) and np.all(np.abs(cmds[:, 2]) <= 0.9)  # no wild command
        else:  # a step every frame to the end, never a zero
            assert moving[-1, 0] > clock[0] - 2 * frame and len(moving) == len(cmds) == 90, (f, len(moving), len(cmds))


def test_an_impossible_jump_stops_those_that_hear_the_robot_at_once(node_factory):
    node, clock, log = _node(node_factory, LINE)
    send_poses(node, clock[0], WHERE)
    assert all(abs(_cmds(node, f)[-1][1]) > 0 for f in FOLLOWERS)
    clock[0] += 1.0 / 30.0
    send_poses(node, clock[0], {"tb3_3": (2.0, 2.0, 0.0)})  # 3 m in a frame
    assert [_cmds(node, f)[-1][1:] for f in FOLLOWERS] != [(0.0, 0.0)] * 3
    assert _cmds(node, "tb3_2")[-1][1:] == _cmds(node, "tb3_3")[-1][1:] == (0.0, 0.0)
    assert len(_cmds(node, "tb3_1")) == 1, "tb3_1 does not hear tb3_3: no zero for it"


def test_the_markers_draw_the_graphs_links():
    ring = graph_of(settings_from_dict(RING).scenario)
    assert graph_links(ring, "tb3_0", FOLLOWERS) == [("tb3_1", "tb3_2"), ("tb3_1", "tb3_3"), ("tb3_2", "tb3_3"),
                                                     ("tb3_0", "tb3_1"), ("tb3_0", "tb3_2"), ("tb3_0", "tb3_3")]
    line = graph_of(settings_from_dict({**LINE, "consensus": {"graph": "line", "pinning": "first"}}).scenario)
    links = graph_links(line, "tb3_0", FOLLOWERS)
    assert links == [("tb3_1", "tb3_2"), ("tb3_2", "tb3_3"), ("tb3_0", "tb3_1")]
    fm = FormationMarkers(["tb3_0", *FOLLOWERS], dict.fromkeys(FOLLOWERS, "tb3_0"), 0.1, links)
    poses = {n: (p, 1.0) for n, p in WHERE.items() if n != "tb3_2"}  # tb3_2 not seen: its links not drawn
    m = fm.build(poses, dict.fromkeys(FOLLOWERS, (-0.5, 0.5)), dict.fromkeys(FOLLOWERS, (0, 0, 0, 0)))
    drawn = {k.id: [p[:2] for p in k.points] for k in m if k.ns == "links"}
    assert drawn == {2: [WHERE["tb3_0"][:2], WHERE["tb3_1"][:2]]}


def test_the_graph_is_checked_with_the_settings():
    from snpd.experiments.config import ConfigError
    from snpd.errors import ParameterError

    with pytest.raises((ConfigError, ParameterError)) as e:
        settings_from_dict({**RING, "consensus": {"graph": {"edges": [[1, 4]]}}})
    assert e.value.name == "consensus.graph.edges[0]", str(e.value)


def test_analyze_measures_a_consensus_run_against_the_places():
    from snpd.ros.analyze import _parents_and_places

    parents, places = _parents_and_places(settings_from_dict(RING), 3)
    assert parents == (0, 0, 0)
    np.testing.assert_array_equal(places, [[-0.5, 0.5], [-0.5, -0.5], [-1.0, 1.0]])
    lf = settings_from_dict({"follower_initial": [-0.7, 0.3, 0.0]})
    parents, places = _parents_and_places(lf, 1)
    assert parents == (0,)
    np.testing.assert_array_equal(places, [[-0.6, 0.0]])


# --- the whole graph against the twin --------------------------------------------------------------

# RING_TWIN: a straight path (the default circle asks the outer robot of a 0.5 m wedge for the speed
# limit), starting off by the default initial_offset (-0.2, 0.2): 283 mm from the places.
# The numpy simulation of RING_TWIN (snpd.experiments.build.run_scenario, seed 0): the true error
# of every follower 266 mm at 1 s, 48-50 mm at 5 s, 14 mm at 8 s, 9-11 mm over the last 5 s.


def _simulated_final(scenario) -> float:
    """The largest true error of any follower over the last 2 s of the numpy simulation (m)."""
    from snpd.experiments.build import run_scenario

    out = run_scenario(scenario)
    return float(np.hypot(out["e_x_true"], out["e_y_true"])[out["t"] > out["t"][-1] - 2.0].max())


def _true_errors(data, settings):
    """``(stamps, errors (n, followers))``: each follower's true distance from its place in robot 0's
    frame, from the ground truth of the frames that have every robot's."""
    from snpd.control.formation import offset_point, relative_pose

    r = settings.ros
    rows = {n: {round(s, 6): p for s, *p in data["truth"][n][:, 1:5]} for n in r.robots}
    stamps = sorted(set.intersection(*(set(v) for v in rows.values())))
    lead = np.array([rows[r.leader][s] for s in stamps])
    places = formation_of(settings.scenario).positions()
    err = []
    for j, f in enumerate(r.followers):
        xh, yh = offset_point(relative_pose(lead, np.array([rows[f][s] for s in stamps])), settings.scenario.controller.d)
        err.append(np.hypot(places[j, 0] - xh, places[j, 1] - yh))
    return np.array(stamps), np.stack(err, axis=1)


def _snpd(args, env, timeout=180):
    import subprocess
    import sys

    return subprocess.run([sys.executable, "-m", "snpd.cli", *map(str, args)], env=env, capture_output=True, text=True,
                          timeout=timeout)


def test_three_robots_on_a_ring_converge_in_the_twin_and_the_recording_analyses(tmp_path, ros_env):
    pytest.importorskip("rclpy")
    import json

    from snpd.ros.analyze import read_bag
    from snpd.ros.settings import load_settings

    cfg, bag, logs = tmp_path / "ring.yaml", tmp_path / "bag", tmp_path / "logs"
    cfg.write_text(RING_YAML)
    r = _snpd(["ros", "bringup", "--twin", "--config", cfg, "--record", bag, "--log-dir", logs], ros_env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    assert "by consensus on the links" in (logs / "formation_controller.log").read_text()
    settings = load_settings(cfg)
    data = read_bag(bag, settings)
    stamps, err = _true_errors(data, settings)
    first_step = min(st[st[:, 3] == 1.0][0, 2] for st in data["state"].values())  # t of the first valid state
    start = err[np.searchsorted(stamps, first_step)]
    final = err[stamps > stamps[-1] - 2.0].max(axis=0)
    sim = _simulated_final(settings.scenario)
    print(f"\nring of three in the twin: true error at the first recorded step {np.round(start * 1e3, 1)} mm, "
          f"over the last 2 s at most {np.round(final * 1e3, 1)} mm (numpy simulation: {sim * 1e3:.1f} mm)")
    assert np.all(start > 0.2), start
    assert stamps[-1] - first_step > 15.0, "the run did not last 15 s past the first control step"
    assert 0.005 < sim < 0.015, sim  # the scenario is the one measured above
    assert np.all(final < 4 * sim), final  # four times the simulation's: a loaded machine's jitter
    for f in settings.ros.followers:
        v = data["cmd"][f][:, 1]
        assert np.abs(v).max() > 0.05, f"{f} was never driven"
        st = data["state"][f]
        ok = st[st[:, 3] == 1.0]
        e = np.hypot(ok[:, 1 + STATE_FIELDS.index("e_x")], ok[:, 1 + STATE_FIELDS.index("e_y")])
        # the consensus errors fell too (normalized: 283 mm / 3 at the start, the neighbours' terms cancel)
        assert e[0] > 0.05 and e[-30:].max() < e[0] / 4, (f, e[0], e[-30:].max())
    a = _snpd(["analyze", bag, "--out", tmp_path / "analysis"], {**ros_env, "MPLBACKEND": "Agg"})
    assert a.returncode == 0, a.stderr
    summary = json.loads((tmp_path / "analysis" / "summary.json").read_text())
    assert (tmp_path / "analysis" / "fig5_errors.png").is_file()
    print("snpd analyze:", {k: v for k, v in summary.items() if "rms" in k.lower() or "final" in k.lower()})
    pytest.importorskip("rerun", reason="snpd view needs rerun-sdk, the optional view extra")
    v = _snpd(["view", bag, "--out", tmp_path / "view.rrd"], ros_env)
    assert v.returncode == 0 and (tmp_path / "view.rrd").is_file(), v.stderr
    _view_draws_the_ring(tmp_path / "view.rrd")


def _view_draws_the_ring(rrd):
    """The view of the bag draws the ring's links between the robots as recorded (the floor's
    transforms), at a few steps: pairs of followers that hear each other, robot 0 to each pinned one."""
    from rerun_helpers import chunks, times

    c = chunks(rrd)
    links = c["/bag/floor/links"]
    t = times(links)
    strips = [row for b in links for row in b.column("LineStrips3D:strips").to_pylist()]
    labels = [row for b in links for row in b.column("LineStrips3D:labels").to_pylist()]
    robots = ["leader", "follower_1", "follower_2", "follower_3"]
    where = {}
    for r in robots:
        tr = c[f"/bag/floor/{r}"]
        xyz = [row[0] if row else [np.nan] * 3 for b in tr for row in b.column("Transform3D:translation").to_pylist()]
        where[r] = dict(zip(np.round(times(tr), 9), np.array(xyz)[:, :2]))
    ring = ["1, 2 hear each other", "1, 3 hear each other", "2, 3 hear each other", "1 hears 0", "2 hears 0", "3 hears 0"]
    ends = [(1, 2), (1, 3), (2, 3), (0, 1), (0, 2), (0, 3)]
    whole = [k for k, row in enumerate(labels) if row == ring]
    assert len(whole) > 0.8 * len(labels), "most steps have every robot's pose"
    for k in (whole[0], whole[len(whole) // 2], whole[-1]):
        at = round(float(t[k]), 9)
        for (a, b), strip in zip(ends, strips[k], strict=True):
            np.testing.assert_allclose(np.array(strip)[:, :2], [where[robots[a]][at], where[robots[b]][at]], atol=1e-6)


@pytest.mark.parametrize("in_controller", [True, False], ids=["localizer_in_controller", "localizer_apart"])
def test_a_lost_robot_in_the_twin_stops_the_followers_that_hear_it(tmp_path, ros_env, in_controller):
    """The line 1 - 2 - 3 in render mode, tb3_3's tag lost for good once the lead robot has driven
    0.3 m (tests/ros/pose_pixels_vision.py): tb3_2 and tb3_3 get zero within the stale limit of
    tb3_3's last pose, and stay stopped; tb3_1 drives on. With the localizer in the controller's
    process (the default: poses handed over in process) and in a process of its own (the poses
    through DDS, as on robots with the camera on another machine)."""
    pytest.importorskip("rclpy")
    from snpd.ros.analyze import read_bag
    from snpd.ros.settings import load_settings

    config = {**LINE, "duration": 14, "path": {"kind": "straight", "speed": 0.1}, "camera_kind": "render",
              "ros": {**LINE["ros"], "renderer": "pose_pixels_vision:make_render", "locator": "pose_pixels_vision:make_locate",
                      "localizer_in_controller": in_controller}}
    cfg, bag, logs = tmp_path / "line.yaml", tmp_path / "bag", tmp_path / "logs"
    cfg.write_text(yaml.safe_dump(config))
    r = _snpd(["ros", "bringup", "--twin", "--config", cfg, "--record", bag, "--log-dir", logs], ros_env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    settings = load_settings(cfg)
    assert settings.ros.localizer_in_controller == in_controller
    nodes = {p.stem for p in logs.glob("*.log")}
    assert ("localizer" in nodes) != in_controller, nodes  # its own node (and log) only when apart
    data = read_bag(bag, settings)
    last = data["pose"]["tb3_3"][-1, 1]  # the stamp of tb3_3's last pose
    assert data["pose"]["tb3_1"][-1, 1] > last + 3.0, "the run did not go on 3 s after tb3_3 was lost"
    limit = settings.ros.stale_limit
    for f in settings.ros.followers:
        cmd = data["cmd"][f]  # (arrival, v, w, stamp): the stamp is the controller's clock, as the poses' are
        assert np.all(np.abs(cmd[:, 1]) <= 0.2 + 1e-12) and np.all(np.abs(cmd[:, 2]) <= 0.9 + 1e-12), "a wild command"
        before = cmd[(cmd[:, 3] > last - 1.0) & (cmd[:, 3] <= last)]
        assert np.abs(before[:, 1]).max() > 0.05, f"{f} was not driving before tb3_3 was lost"
        after = cmd[cmd[:, 3] > last]
        if f == "tb3_1":
            # while the lead robot still drives (it stops 14 s after its start, tb3_3 is lost after 3 s)
            on = after[(after[:, 3] > last + 1.0) & (after[:, 3] < last + 6.0)]
            print(f"tb3_1 after tb3_3 was lost: {len(on)} commands in 5 s, v {on[:, 1].min():.3f}..{on[:, 1].max():.3f} m/s")
            # not stopped: no zero (the safety stop's exact (0, 0)) among its commands, and driving. Not
            # |v| > 0.02 throughout: its transient can still be running here (the followers move while
            # the leader waits for readiness, as long as discovery takes), v dipping to 0.013 m/s in one run
            stopped = (on[:, 1] == 0.0) & (on[:, 2] == 0.0)
            assert len(on) > 60 and not stopped.any() and np.median(np.abs(on[:, 1])) > 0.02, \
                "tb3_1, which does not hear tb3_3, stopped"
            continue
        zero = np.flatnonzero((after[:, 1] == 0.0) & (after[:, 2] == 0.0))
        assert zero.size, f"{f}: no zero after tb3_3 was lost"
        t_zero = after[zero[0], 3]
        print(f"{f}: zero {1e3 * (t_zero - last):.0f} ms after tb3_3's last pose (stale limit {1e3 * limit:.0f} ms)")
        assert t_zero - last <= limit + 0.1, t_zero - last  # the watchdog fires two of its periods early; a loaded host
        assert np.all(after[zero[0]:, 1:3] == 0.0), f"{f} moved again without tb3_3's pose"


def test_estimated_feedforward_needs_no_leader_command(node_factory):
    """controller.leader_velocity estimated: every follower steps from robot 0's poses alone."""
    node, clock, log = node_factory({**RING, "controller": {"kind": "consensus", "leader_velocity": "estimated"}})
    for k in range(3):
        send_poses(node, clock[0], {**WHERE, "tb3_0": (0.01 * k, 0.0, 0.0)})
        clock[0] += 1.0 / 30.0
    assert all(len(_cmds(node, f)) == 3 for f in FOLLOWERS)
    assert not any("cmd_vel received" in line for line in log)


def test_a_formation_message_moves_the_places(node_factory):
    """A /formation message under consensus gives its shape's places in robot 0's frame (a chain
    preset too: the consensus controller has no chains)."""
    import json

    from std_msgs.msg import String

    node, clock, log = _node(node_factory, RING)
    node._on_formation(String(data=json.dumps({"shape": "column", "spacing": 0.5, "chain": True, "blend": 0})))
    assert any("formation switch" in line for line in log), log
    send_poses(node, clock[0], WHERE)
    np.testing.assert_allclose(node.consensus.controller.reference, [[-0.5, 0.0], [-1.0, 0.0], [-1.5, 0.0]])
