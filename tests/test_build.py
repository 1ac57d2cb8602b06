"""The one builder of a run: start poses, parents, references, slip, camera and neurons from a scenario."""

from dataclasses import replace

import numpy as np
import pytest

from snpd.control.baselines import FixedPD
from snpd.control.neuron import SNPD
from snpd.errors import ParameterError
from snpd.experiments.build import build_run, run_scenario, wire
from snpd.experiments.config import scenario_from_dict
from snpd.sim.measurement import BatchNoisyPoses, NoisyPoses, OdometryPoses

CHAIN = {
    "duration": 3.0,
    "formation": {"shape": "column", "followers": 3, "spacing": 0.6, "chain": True},
    "disturbances": [{"robot": 2, "wheel": "right", "start": 1.0, "duration": 0.5, "slip": 0.8}],
    "formation_switches": [{"time": 1.0, "blend": 1.0, "shape": "column", "spacing": 0.4, "chain": True}],
}


def test_start_poses_are_the_leaders_frame_placed_at_the_path_start():
    # leader at (0.4, -0.2) heading +y: leader-frame (x, y) = (-0.9, 0.2) is world (0.4 - 0.2, -0.2 - 0.9)
    s = scenario_from_dict({"path": {"kind": "straight", "speed": 0.1, "initial_pose": [0.4, -0.2, np.pi / 2]},
                            "follower_initial": [-0.9, 0.2, 0.1]})
    w = wire(s)
    np.testing.assert_allclose(w.initial_poses, [[[0.4, -0.2, np.pi / 2], [0.2, -1.1, np.pi / 2 + 0.1]]], atol=1e-15)
    assert w.wheel_time_constant is None  # a single run: the robot parameters' lag


def test_wiring_of_a_chain_with_a_switch_and_a_slip():
    w = wire(scenario_from_dict(CHAIN))
    assert w.formation.parents == (0, 1, 2)
    # each follower 0.6 m behind its leader, then 0.4 m after the 1 s blend from t = 1 s; halfway at 1.5 s
    np.testing.assert_allclose(w.schedule.at(0.0), [[-0.6, 0.0]] * 3)
    np.testing.assert_allclose(w.schedule.at(1.5), [[-0.5, 0.0]] * 3)
    np.testing.assert_allclose(w.schedule.at(2.5), [[-0.4, 0.0]] * 3)
    # robot 2 (follower 2), right wheel, 80 % from 1.0 s to 1.5 s; nothing else slips
    expected = np.zeros((4, 2))
    expected[2, 1] = 0.8
    np.testing.assert_array_equal(w.slip(1.2), expected)
    np.testing.assert_array_equal(w.slip(1.5), np.zeros((4, 2)))
    np.testing.assert_array_equal(w.slip(0.9), np.zeros((4, 2)))


def test_a_batch_is_wired_as_its_runs_one_by_one():
    base = scenario_from_dict(CHAIN)
    runs = [replace(base, seed=k, follower_initial=((-0.7 - 0.1 * k, 0.1, 0.0),) * 3,
                    robot=replace(base.robot, wheel_time_constant=0.05 * k)) for k in range(3)]
    batch = wire(runs)
    np.testing.assert_array_equal(batch.wheel_time_constant, [0.0, 0.05, 0.1])
    for b, s in enumerate(runs):
        one = wire(s)
        np.testing.assert_array_equal(batch.initial_poses[b], one.initial_poses[0])
        assert one.formation == batch.formation
        np.testing.assert_array_equal(one.schedule.at(1.7), batch.schedule.at(1.7))
    assert not np.array_equal(batch.initial_poses[0], batch.initial_poses[2])


def test_cameras_by_kind_and_by_batch():
    s = scenario_from_dict(CHAIN)
    assert isinstance(build_run(s).camera, NoisyPoses)
    assert isinstance(build_run(replace(s, camera_kind="odometry")).camera, OdometryPoses)
    assert isinstance(build_run([s, replace(s, seed=1)]).camera, BatchNoisyPoses)
    with pytest.raises(ParameterError) as e:
        build_run([replace(s, camera_kind="odometry")] * 2)
    assert e.value.name == "camera_kind"
    with pytest.raises(ParameterError):
        build_run([])


def test_neurons_are_injected_or_the_scenarios_own():
    s = scenario_from_dict({"duration": 1.0, "controller": {"neuron_x": {"lam": 0.004}}})
    pair = (FixedPD(2.0, 0.5), FixedPD(1.0, 0.2))
    run = build_run(s, neurons=pair)
    assert run.controller.neuron_x is pair[0] and run.controller.neuron_y is pair[1]
    fresh = build_run(s, neurons=lambda: (FixedPD(2.0), FixedPD(2.0))).controller
    assert isinstance(fresh.neuron_x, FixedPD)
    own = build_run(s).controller
    assert isinstance(own.neuron_x, SNPD) and float(own.neuron_x.lam) == 0.004
    # a batch: one parameter value per run, broadcast over the followers
    batch = build_run([s, replace(s, controller=replace(s.controller, neuron_x=replace(s.controller.neuron_x, lam=0.0)))])
    np.testing.assert_array_equal(batch.controller.neuron_x.lam, [[0.004], [0.0]])


def test_injected_neurons_drive_the_run():
    s = scenario_from_dict({"duration": 2.0})
    pd = run_scenario(s, neurons=(FixedPD(3.0, 1.0), FixedPD(3.0, 1.0)))
    np.testing.assert_array_equal(pd["weights_x"][-1], [[3.0, 1.0]])  # a fixed PD's gains never move
    assert not np.array_equal(pd["v"], run_scenario(s)["v"])


def test_a_single_run_records_everything_on_numpy():
    run = build_run(scenario_from_dict({"duration": 1.0}))
    for kwargs, name in (({"record": "metrics"}, "record"), ({"engine": "compiled"}, "engine")):
        with pytest.raises(ParameterError) as e:
            run.simulate(**kwargs)
        assert e.value.name == name
