"""The compiled batch engine against the numpy one (the same functions, compiled for scalars)."""

import math

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from snpd import elementwise  # noqa: E402
from snpd.experiments.batch import resolve_engine, run_batch, simulate_group  # noqa: E402
from snpd.experiments.config import scenario_from_dict  # noqa: E402
from snpd.errors import ParameterError  # noqa: E402
from snpd.experiments.build import run_scenario
from snpd.experiments.metrics import summarize  # noqa: E402
from snpd.sim import compiled, noise  # noqa: E402

from test_batch import varied_scenarios  # noqa: E402

METRICS = ("valid", "saturated", "error_norm", "min_distance", "weights_final", "weights_max")


def assert_same_metrics(a, b):
    for name in METRICS:
        assert a[name].shape == b[name].shape, name
        np.testing.assert_array_equal(a[name], b[name], err_msg=name)


def test_compiled_equals_numpy_on_varied_runs():
    # per-run lambda, eta, R, w0, noise, latency 0-4, drops up to 30 %, wheel lags 0 / 0.05 / 0.2 s
    scenarios = varied_scenarios(12, duration=15.0)
    assert_same_metrics(simulate_group(scenarios, engine="compiled"), simulate_group(scenarios, engine="numpy"))


def test_compiled_equals_numpy_for_a_chain_with_switches_slip_and_substeps():
    base = {
        "duration": 20.0,
        "formation": {"shape": "column", "followers": 3, "spacing": 0.5, "chain": True},
        "formation_switches": [{"time": 8.0, "blend": 2.0, "shape": "column", "spacing": 0.7, "chain": True}],
        "disturbances": [{"robot": 2, "wheel": "left", "start": 12.0, "duration": 2.0, "slip": 0.7},
                         {"robot": 0, "wheel": "both", "start": 3.0, "duration": 0.5, "slip": 0.3}],
        "robot": {"substeps": 2, "command_resolution": 0.0},
        "path": {"kind": "figure_eight", "size": 0.8, "period": 60.0},
    }
    scenarios = [scenario_from_dict({**base, "seed": seed, "controller": {"neuron": {"lam": lam}}})
                 for seed, lam in ((0, 0.0), (1, 1e-3), (2, 5e-3), (3, 1e-3))]
    a = simulate_group(scenarios, engine="compiled")
    b = simulate_group(scenarios, engine="numpy")
    assert a["error_norm"].shape[-1] == 3
    assert_same_metrics(a, b)


def test_compiled_batch_member_equals_the_single_run():
    scenarios = varied_scenarios(4, duration=12.0)
    for s, r in zip(scenarios, run_batch(scenarios, engine="compiled")):
        assert r == summarize(run_scenario(s), s)


def test_a_run_does_not_depend_on_its_batch():
    scenarios = varied_scenarios(9, duration=8.0)
    whole = simulate_group(scenarios, engine="compiled")
    part = simulate_group(scenarios[5:1:-1], engine="compiled")  # other members, other order
    for j, b in enumerate(range(5, 1, -1)):
        np.testing.assert_array_equal(part["error_norm"][:, j], whole["error_norm"][:, b])
        np.testing.assert_array_equal(part["weights_final"][:, j], whole["weights_final"][:, b])


def test_engine_choice_and_errors(monkeypatch):
    assert resolve_engine("numpy", 10**9) == "numpy"
    assert resolve_engine("compiled", 1) == "compiled"
    assert resolve_engine("auto", 10) == "numpy"  # not worth compiling
    assert resolve_engine("auto", 10**8) == "compiled"
    monkeypatch.setattr(compiled, "is_cached", lambda: False)
    assert resolve_engine("auto", 10**6) == "numpy"
    monkeypatch.setattr(compiled, "is_cached", lambda: True)
    assert resolve_engine("auto", 10**6) == "compiled"  # compiled before: worth loading
    with pytest.raises(ParameterError) as info:
        resolve_engine("fortran")
    assert info.value.name == "engine" and info.value.value == "fortran"
    monkeypatch.setattr("snpd.experiments.batch._compiled_module", lambda: None)
    assert resolve_engine("auto", 10**8) == "numpy"
    with pytest.raises(ParameterError, match="numba"):
        resolve_engine("compiled")


def test_cache_folder_follows_the_sources(tmp_path, monkeypatch):
    monkeypatch.setenv("SNPD_CACHE_DIR", str(tmp_path))
    first = compiled.cache_dir()
    assert first.parent == tmp_path and first.name.startswith("numba-")
    changed = tmp_path / "formation.py"
    changed.write_text("# the math changed\n")
    monkeypatch.setattr(compiled.formation, "__file__", str(changed))
    assert compiled.cache_dir() != first  # a changed source never reuses a compiled kernel


@numba.njit
def _mod_scalar(x):
    return elementwise.mod_2pi(x)


def test_compiled_mod_2pi_has_numpys_bits():
    two_pi = 2.0 * np.pi
    edges = [0.0, -0.0, 1e-300, -1e-300, -1e-17, np.pi, -np.pi, two_pi, -two_pi, np.nextafter(two_pi, 0),
             np.nextafter(-two_pi, 0), 2 * two_pi, np.nextafter(2 * two_pi, 0), -2 * two_pi, 100.0, -1e6, 3.0e10]
    xs = np.concatenate([edges, np.random.default_rng(0).uniform(-20, 20, 20000)])
    got = np.array([_mod_scalar(x) for x in xs])
    want = np.mod(xs, two_pi)
    np.testing.assert_array_equal(got, want)
    assert np.array_equal(np.signbit(got), np.signbit(want))
    assert math.isnan(_mod_scalar(np.nan)) and math.isnan(_mod_scalar(np.inf))


@numba.njit
def _quantile_scalar(u):
    return noise.normal_quantile(u)


def test_normal_quantile_accuracy_numpy_and_compiled():
    u = np.concatenate([np.linspace(1e-12, 1 - 1e-12, 4001), [1e-300, 1e-30, noise.P_LOW, 1 - noise.P_LOW, 0.5]])
    x = noise.normal_quantile(u)
    np.testing.assert_array_equal(np.array([_quantile_scalar(v) for v in u]), x)
    assert x[-1] == 0.0 and np.all(np.diff(x[:4001]) > 0)
    for v, p in zip(x, u):  # Acklam: relative error of the quantile below 1.2e-9
        exact = v
        for _ in range(3):  # Newton on Phi(x) = p, from the approximation
            exact -= (0.5 * math.erfc(-exact / math.sqrt(2.0)) - p) * math.sqrt(2 * math.pi) * math.exp(exact * exact / 2)
        assert abs(v - exact) <= 1.2e-9 * abs(exact) + 1e-15


def test_counter_based_normals_are_standard_and_independent():
    keys = np.array([noise.key_from(np.random.default_rng(s)) for s in range(4)], dtype=np.uint64)[:, None]
    z = noise.normal(keys, np.arange(250_000, dtype=np.uint64))  # (4 streams, 250k)
    assert abs(z.mean()) < 0.005 and abs(z.std() - 1.0) < 0.005
    assert abs(np.mean(np.abs(z) > 1.959964) - 0.05) < 0.002  # the tails, too
    c = np.corrcoef(np.vstack([z, np.roll(z, 1, axis=1)]))
    assert np.max(np.abs(c - np.eye(8))) < 0.01  # across streams and lag 1 within a stream
    u = noise.uniform(keys[0], np.arange(100_000, dtype=np.uint64))
    assert 0.0 < u.min() and u.max() < 1.0 and abs(u.mean() - 0.5) < 0.005


def test_unwritable_cache_compiles_without_caching(tmp_path):
    # numba's own fallback would cache next to compiled.py, where a change to the math goes unseen
    import os
    import subprocess
    import sys
    from pathlib import Path

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    pycache = Path(compiled.__file__).parent / "__pycache__"
    before = set(pycache.glob("*.nbi")) if pycache.is_dir() else set()
    code = ("from dataclasses import replace; from snpd.experiments.config import scenario_from_dict; "
            "from snpd.experiments.batch import simulate_group; "
            "r = simulate_group([replace(scenario_from_dict({'duration': 1.0}), seed=i) for i in range(2)], engine='compiled'); "
            "print(r['error_norm'].shape)")
    env = {**os.environ, "SNPD_CACHE_DIR": str(blocker / "cache")}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "(30, 2, 1)"
    after = set(pycache.glob("*.nbi")) if pycache.is_dir() else set()
    assert after == before
