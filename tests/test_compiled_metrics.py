"""The compiled metrics kernel (snpd.sim.compiled.follower_metric_arrays) gives follower_metrics_many's
numbers to the last bit: random batches with gaps (NaN), lost measurements, every failure reason."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("numba")

from snpd.experiments.metrics import FAILURE_REASONS, Metrics, follower_metrics_many  # noqa: E402


def _batch(rng: np.random.Generator, B: int, n: int) -> tuple[np.ndarray, ...]:
    """Error norms (time-major, as the batch records them) that converge, diverge, saturate or never
    converge, with NaN gaps; saturation flags in bursts; valid frames with long gaps and none at all."""
    t = np.arange(n) / 30.0
    level = rng.choice([0.005, 0.03, 0.2], size=(B, 1))  # converges, hovers, never converges
    err = level * np.exp(rng.normal(0.0, 0.6, size=(B, n)))
    err[rng.random(B) < 0.2, n // 2:] *= 20.0  # diverges after converging
    err[rng.random((B, n)) < 0.05] = np.nan
    err[rng.random(B) < 0.05] = np.nan  # no finite error at all
    sat = np.repeat(rng.random((B, n // 10 + 1)) < rng.random((B, 1)), 10, axis=1)[:, :n]
    valid = rng.random((B, n)) > 0.1
    for b in np.flatnonzero(rng.random(B) < 0.2):  # a gap of up to 10 s
        start = rng.integers(0, n)
        valid[b, start:start + rng.integers(1, 300)] = False
    valid[rng.random(B) < 0.05] = False
    weights = rng.random((2, B, 2, 2)) * 5
    return t, np.ascontiguousarray(err.T).T, sat, valid, weights


@pytest.mark.parametrize("with_valid", [True, False])
def test_compiled_metrics_equal_numpy_to_the_bit(with_valid: bool) -> None:
    rng = np.random.default_rng(13)
    m = Metrics()
    reasons = set()
    for B, n in ((300, 900), (7, 31), (1, 450)):  # windows longer than the run, a single run
        t, err, sat, valid, w = _batch(rng, B, n)
        v = valid if with_valid else None
        numpy = follower_metrics_many(t, err, sat, w[0], w[1], m, 30.0, block=64, valid=v)
        compiled = follower_metrics_many(t, err, sat, w[0], w[1], m, 30.0, valid=v, compiled=True)
        assert repr(compiled) == repr(numpy)  # repr: -0.0, None and every digit alike
        reasons |= {r["failure_reason"] for r in numpy}
    # the batches take every branch of the failure rule ("no measurements" needs the valid frames)
    expected = {*FAILURE_REASONS, None} - (set() if with_valid else {"no measurements"})
    assert reasons == expected


def test_compiled_metrics_of_a_batch_equal_numpy(tmp_path) -> None:
    """Through run_batch: the compiled engine's summaries with compiled metrics are numpy's."""
    from snpd.experiments import batch
    from snpd.experiments.config import scenario_from_dict

    scenarios = [scenario_from_dict({"duration": 20.0, "seed": s, "controller": {"neuron": {"lam": lam}}})
                 for s in range(6) for lam in (0.0, 0.01)]
    series = batch._simulate(scenarios, "metrics", "compiled")
    assert repr(batch.summaries_of(series, scenarios, compiled=True)) == repr(batch.summaries_of(series, scenarios))


def test_kernels_are_cached_only_with_the_metrics_kernel(tmp_path, monkeypatch) -> None:
    """Other commands compile the simulation's kernel alone: a sweep must still compile the metrics'
    ahead (with its notice), not silently in its first chunk."""
    from snpd.sim import compiled

    monkeypatch.setenv("SNPD_CACHE_DIR", str(tmp_path))
    folder = compiled.cache_dir() / "sim_0123"
    folder.mkdir(parents=True)
    (folder / "compiled._kernel-412.py311.nbi").touch()
    (folder / "compiled._leader_tracks-282.py311.nbi").touch()
    assert not compiled.is_cached()
    (folder / "compiled._metrics_kernel-484.py311.nbi").touch()
    assert compiled.is_cached()
