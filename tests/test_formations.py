"""Formations of N robots: presets, chains, switches, the closed loop and its metrics."""

import numpy as np
import pytest

from snpd.experiments.batch import simulate_group
from snpd.experiments.config import ConfigError, scenario_from_dict, scenario_to_dict
from snpd.errors import ParameterError
from snpd.experiments.build import follower_starts, formation_of, run_scenario, schedule_of
from snpd.experiments.metrics import summarize
from snpd.control.shapes import Formation, ReferenceSchedule, preset, smoothstep

WEDGE_EIGHT = {
    "duration": 120.0,
    "path": {"kind": "figure_eight", "size": 0.8, "period": 120.0},
    "formation": {"shape": "wedge", "followers": 4, "spacing": 0.3},
}


def test_presets_by_hand():
    w = preset("wedge", 4, 0.5)
    assert w.parents == (0, 0, 0, 0)
    assert w.references == ((-0.5, 0.5), (-0.5, -0.5), (-1.0, 1.0), (-1.0, -1.0))
    assert preset("line_abreast", 3, 0.4).references == ((0.0, 0.4), (0.0, -0.4), (0.0, 0.8))
    np.testing.assert_allclose(preset("column", 3, 0.6).references, [(-0.6, 0.0), (-1.2, 0.0), (-1.8, 0.0)])
    d = preset("diamond", 4, 0.5)
    assert d.references == ((-0.5, 0.5), (-0.5, -0.5), (-1.0, 0.0), (-1.5, 0.5))
    chain = preset("column", 3, 0.6, chain=True)
    assert chain.parents == (0, 1, 2)
    np.testing.assert_allclose(chain.positions(), [[-0.6, 0.0], [-1.2, 0.0], [-1.8, 0.0]])


@pytest.mark.parametrize("parents, name", [
    ((0, 3), "formation.followers[1].leader"),   # out of range
    ((2, 1), "formation.followers[0].leader"),   # a cycle
    ((1,), "formation.followers[0].leader"),     # follows itself
    ((True,), "formation.followers[0].leader"),  # a bool is not the lead robot's index 1
])
def test_bad_formations(parents, name):
    with pytest.raises(ParameterError) as info:
        Formation(parents, tuple((-0.5, 0.0) for _ in parents))
    assert info.value.name == name


@pytest.mark.parametrize("spec, name", [
    ({"shape": "wedge", "followers": 2.0}, "formation.followers"),
    ({"shape": "wedge", "followers": 2, "spacing": True}, "formation.spacing"),
    ({"shape": "column", "followers": 2, "chain": 1}, "formation.chain"),
    ({"shape": "star"}, "formation.shape"),
    ({"followers": [{"reference": [-0.5, "x"]}]}, "formation.followers[0].reference[1]"),
    ({"followers": [{"reference": [-0.5, 0.0, 0.0]}]}, "formation.followers[0].reference"),
])
def test_bad_formation_specs(spec, name):
    with pytest.raises(ParameterError) as info:
        scenario_from_dict({"formation": spec})
    assert info.value.name == name


def test_bad_switches():
    a = preset("wedge", 2, 0.5)
    with pytest.raises(ParameterError, match=r"formation_switches\[1\].time"):
        ReferenceSchedule(a, [(5.0, a, 1.0), (5.0, a, 1.0)])
    with pytest.raises(ParameterError, match=r"formation_switches\[0\].blend"):
        ReferenceSchedule(a, [(5.0, a, -1.0)])


def test_bad_formation_config_is_named():
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"formation": {"shape": "triangle", "followers": 3}})
    assert info.value.name == "formation.shape"
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"formation": {"shape": "wedge", "followers": 2},
                            "formation_switches": [{"time": 5, "followers": [{"leader": 0, "reference": [-1, 0]},
                                                                              {"leader": 1, "reference": [-1, 0]}]}]})
    assert info.value.name == "formation_switches[0]"  # a switch may not change who follows whom


@pytest.mark.parametrize("switch, name", [
    ({"time": 5, "blend": -1, "shape": "line_abreast"}, "formation_switches[0].blend"),
    ({"blend": 2, "shape": "line_abreast"}, "formation_switches[0].time"),
    ({"time": 5, "shape": "line_abreast", "spacing": 0}, "formation_switches[0].spacing"),
    ({"time": 5, "shape": "circle"}, "formation_switches[0].shape"),
    ({"time": 5, "followers": [{"leader": 0, "reference": [-1, 0]}, {"leader": 0, "reference": [-1]}]},
     "formation_switches[0].followers[1].reference"),
])
def test_bad_switches_name_the_key(switch, name):
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"formation": {"shape": "wedge", "followers": 2}, "formation_switches": [switch]})
    assert info.value.name == name, str(info.value)


def test_a_switch_keeps_the_follower_count_and_the_flat_form():
    s = scenario_from_dict({"formation": {"shape": "wedge", "followers": 3},
                            "formation_switches": [{"time": 4.0, "shape": "diamond", "spacing": 0.4}]})
    sw = s.formation_switches[0]
    assert (sw.time, sw.blend, sw.formation.followers) == (4.0, 2.0, 3)  # blend 2 s by default; the wedge's three
    assert scenario_to_dict(s)["formation_switches"] == [
        {"time": 4.0, "blend": 2.0, "shape": "diamond", "followers": 3, "spacing": 0.4, "chain": False}]
    np.testing.assert_allclose(schedule_of(s).at(6.0), preset("diamond", 3, 0.4).references)


def test_switch_moves_references_smoothly():
    a, b = preset("wedge", 2, 0.5), preset("line_abreast", 2, 0.5)
    sched = ReferenceSchedule(a, [(10.0, b, 4.0)])
    np.testing.assert_allclose(sched.at(9.99), a.references)
    np.testing.assert_allclose(sched.at(14.0), b.references)
    np.testing.assert_allclose(sched.at(12.0), 0.5 * (np.array(a.references) + b.references))
    ts = np.arange(9.0, 15.0, 0.01)
    refs = np.array([sched.at(t) for t in ts])
    assert np.max(np.abs(np.diff(refs, axis=0))) < 0.5 * 1.5 / 4.0 * 0.01 * 1.01  # bounded slope: no jump
    assert smoothstep(0.0) == 0.0 and smoothstep(1.0) == 1.0 and smoothstep(0.5) == 0.5


def test_starts_at_formation_places_with_offset():
    s = scenario_from_dict({"formation": {"shape": "wedge", "followers": 2, "spacing": 0.5}})
    # offset point at the reference, displaced by initial_offset (-0.2, 0.2); robot centre d behind it
    np.testing.assert_allclose(follower_starts(s), [[-0.5 - 0.1 - 0.2, 0.5 + 0.2, 0.0], [-0.8, -0.3, 0.0]])


def test_wedge_of_four_holds_formation_on_a_figure_eight():
    s = scenario_from_dict(WEDGE_EIGHT)
    series = run_scenario(s)
    summary = summarize(series, s)
    assert len(summary["followers"]) == 4
    for f in summary["followers"]:
        assert f["rms_error_m"]["last_10s"] < 0.02
        assert f["failure_time_s"] is None
    assert summary["min_distance_m"] > 0.3
    # the metric is the true minimum over all pairs of robots
    poses = np.concatenate([series["leader_pose"][:, None], series["follower_pose"]], axis=1)
    d = np.linalg.norm(poses[:, :, None, :2] - poses[:, None, :, :2], axis=-1)
    d[:, np.arange(5), np.arange(5)] = np.inf
    assert summary["min_distance_m"] == pytest.approx(float(d.min()), rel=1e-12)


def test_chain_reports_error_growth():
    s = scenario_from_dict({"duration": 60.0, "path": {"kind": "figure_eight", "size": 0.8, "period": 120.0},
                            "formation": {"shape": "column", "followers": 3, "spacing": 0.6, "chain": True}})
    assert formation_of(s).parents == (0, 1, 2)
    series = run_scenario(s)
    summary = summarize(series, s)
    st = summary["string_stability"]
    assert st["depths"] == [1, 2, 3]
    late = series["t"] >= series["t"][-1] / 2
    err = np.hypot(series["e_x_true"], series["e_y_true"])[late]
    rms = np.sqrt(np.mean(err**2, axis=0))
    np.testing.assert_allclose(st["rms_error_m"], rms, rtol=1e-12)
    np.testing.assert_allclose(st["rms_ratio"], rms[1:] / rms[:-1], rtol=1e-12)
    assert st["amplifies"] == bool(np.any(rms[1:] > rms[:-1]) or np.any(err.max(axis=0)[1:] > err.max(axis=0)[:-1]))


def test_chain_follower_is_measured_against_its_own_leader():
    s = scenario_from_dict({"duration": 2.0, "formation": {"shape": "column", "followers": 2, "spacing": 0.6, "chain": True}})
    series = run_scenario(s)
    from snpd.control.formation import offset_point, relative_pose

    xh, yh = offset_point(relative_pose(series["follower_pose"][:, 0], series["follower_pose"][:, 1]), 0.1)
    np.testing.assert_allclose(series["e_x_true"][:, 1], -0.6 - xh, atol=1e-12)
    np.testing.assert_allclose(series["e_y_true"][:, 1], 0.0 - yh, atol=1e-12)


def test_batch_of_formations_equals_single_runs():
    cfg = {**WEDGE_EIGHT, "duration": 8.0, "formation_switches": [{"time": 4.0, "blend": 2.0, "shape": "line_abreast", "spacing": 0.4}]}
    scenarios = [scenario_from_dict({**cfg, "seed": k, "controller": {"neuron": {"lam": lam}}})
                 for k, lam in enumerate((0.0, 0.001, 0.005))]
    batch = simulate_group(scenarios, record="full")
    for b, s in enumerate(scenarios):
        single = run_scenario(s)
        np.testing.assert_array_equal(batch["follower_pose"][:, b], single["follower_pose"])
        np.testing.assert_array_equal(batch["min_distance"][:, b], single["min_distance"])


def test_wedge_of_four_with_the_rendered_camera():
    pytest.importorskip("cv2")
    pytest.importorskip("apriltag")
    from pathlib import Path

    from snpd.experiments.config import load_scenario

    s = load_scenario(Path(__file__).resolve().parents[1] / "examples" / "wedge_rendered.yaml")
    assert s.camera_kind == "render" and formation_of(s).n == 4
    summary = summarize(run_scenario(s), s)
    assert summary["frames_valid_fraction"] > 0.95
    for f in summary["followers"]:
        assert f["rms_error_m"]["last_10s"] < 0.02
        assert f["failure_time_s"] is None
    assert summary["min_distance_m"] > 0.3
