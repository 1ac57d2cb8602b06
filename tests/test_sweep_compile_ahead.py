"""A sweep compiles, before its first chunk, the compiled engine's kernel of every controller kind
among its runs (a sweep over ``controller.kind`` needs both), saying so once."""

from __future__ import annotations

import pytest

pytest.importorskip("numba")

from snpd.experiments import sweep  # noqa: E402
from snpd.experiments.sweep import load_sweep, run_sweep  # noqa: E402


def test_a_sweep_over_controller_kind_compiles_both_kernels_ahead_with_one_notice(tmp_path, monkeypatch):
    calls, notices = [], []

    def fake_compile_ahead(scenario, base_dir=None, compiling=None):
        calls.append(scenario.controller.kind)
        compiling()  # as if this machine had no kernel cached
        return True

    monkeypatch.setattr(sweep, "compile_ahead", fake_compile_ahead)
    spec = load_sweep({"base": {"duration": 2.0, "formation": {"shape": "wedge", "followers": 2, "spacing": 0.4}},
                       "grid": {"controller.kind": ["leader_follower", "consensus"]}, "seeds": 2})
    run_sweep(spec, tmp_path / "out", workers=1, progress=False, engine="compiled", compiling=lambda: notices.append(1))
    assert calls == ["leader_follower", "consensus"] and notices == [1]
    assert (tmp_path / "out" / "results.csv").read_text().count("\n") == 1 + 4


def test_consensus_with_links_has_a_kernel_of_its_own(tmp_path, monkeypatch):
    """Runs with consensus.link_delay/link_loss run on a third kernel, cached on its own: the sweep
    compiles it ahead too, and the auto engine asks for its cache, not the link-free one's."""
    from snpd.experiments import batch
    from snpd.experiments.batch import kernel_kind

    calls = []
    monkeypatch.setattr(sweep, "compile_ahead", lambda s, base_dir=None, compiling=None: calls.append(kernel_kind(s)))
    spec = load_sweep({"base": {"duration": 2.0, "controller": {"kind": "consensus"},
                                "formation": {"shape": "wedge", "followers": 2, "spacing": 0.4}},
                       "grid": {"consensus.link_delay": [0.0, 0.1]}, "seeds": 1})
    run_sweep(spec, tmp_path / "out", workers=1, progress=False, engine="compiled")
    assert calls == ["consensus", "consensus_links"]
    asked = []
    monkeypatch.setattr(batch._compiled_module(), "is_cached", lambda kind="leader_follower": asked.append(kind) is None)
    monkeypatch.setattr(batch, "AUTO_CACHED_STEPS", 0)  # these few steps: decided by the cache
    monkeypatch.setattr(batch, "AUTO_MIN_STEPS", 10**12)
    _, scenarios = sweep.expand(spec)
    assert batch.choose_engine("auto", scenarios) == "compiled"  # both cached (as the fake says)
    assert asked == ["consensus", "consensus_links"]


def test_every_kernel_kind_names_a_compiled_kernel():
    # batch.kernel_kind's names are the keys of the compiled module's kernels, spelled twice by hand
    from snpd.control.formation import CONTROLLER_KINDS
    from snpd.experiments.batch import kernel_kind
    from snpd.experiments.config import scenario_from_dict
    from snpd.sim import compiled

    wedge = {"formation": {"shape": "wedge", "followers": 2, "spacing": 0.4}}
    kinds = {kernel_kind(scenario_from_dict({**wedge, "controller": {"kind": k}})) for k in CONTROLLER_KINDS}
    kinds.add(kernel_kind(scenario_from_dict({**wedge, "controller": {"kind": "consensus"},
                                              "consensus": {"link_loss": 0.1}})))
    assert kinds == set(compiled._KERNELS)
    for name in compiled._KERNELS.values():
        assert callable(getattr(compiled, name))
