"""The sweep benchmark's verdicts on the 1.5x target (benchmarks/core.py), on hand-numbered repeats:
the page's conclusion comes from this arithmetic, so a wrong sign or a swapped term must fail here."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def core():
    spec = importlib.util.spec_from_file_location("benchmarks_core", ROOT / "benchmarks" / "core.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def repeat(kernel=2.0, **over):
    """A repeat: process 4.0 s (script 3.9 s), kernel from 0.6 s to 3.4 s (2.0 s of calls), figures 0.3 s."""
    p = {"wall": 4.0, "script": 3.9, "kernel": kernel, "kernel from": 0.6, "kernel to": 3.4, "expand from": 0.35,
         "expand": 0.1, "figures": 0.3, "kernel cpu": 3.6, "cpu own": 4.4, "cpu figures": 1.2}
    return {**p, **over}


def test_before_and_after_the_kernel_are_the_process_s_ends(core):
    p = repeat()
    assert core.before_kernel(p) == pytest.approx(0.1 + 0.6)  # the interpreter's start, then the script's
    assert core.after_kernel(p) == pytest.approx(3.9 - 3.4)
    assert core.imports_wall(p) == pytest.approx(0.1 + 0.35)


def test_the_ends_verdict_says_impossible_when_the_fixed_parts_exceed_what_the_target_leaves(core):
    # loading 0.6 + expansion 0.1 + figures 0.3 = 1.0 s against 0.5 x 2.0 s: not below
    text = core.ends_verdict([repeat(), repeat()], loading=0.6)
    assert "0.60×" in text  # (0.7 + 0.5) / 2.0, before and after together
    assert "0.50× (medians): as much as the target leaves" in text
    assert "0.10× the kernel) would have to take no time" in text  # 0.60 - 0.50


def test_the_ends_verdict_says_what_is_left_when_the_fixed_parts_fit(core):
    text = core.ends_verdict([repeat(figures=0.1), repeat(figures=0.1)], loading=0.5)
    # (0.5 + 0.1 + 0.1) / 2.0 = 0.35x: 0.15x, 0.30 s left for the rest
    assert "0.35×" in text and "0.15× the kernel, 0.30 s" in text
    assert "no time" not in text


def test_the_ends_verdict_takes_medians_not_the_best_repeat(core):
    fast = repeat(figures=0.05)  # one undisturbed repeat does not decide it
    text = core.ends_verdict([fast, repeat(), repeat()], loading=0.6)
    assert "0.50× (medians): as much as the target leaves" in text
    more = core.ends_verdict([repeat(), repeat()], loading=0.8)  # (0.8 + 0.1 + 0.3) / 2.0
    assert "0.60× (medians): more than the target leaves" in more


def test_the_cpu_bound_counts_every_process_over_the_cores(core, monkeypatch):
    monkeypatch.setattr(core, "CORES", 2)
    p = repeat()
    assert core.cpu_bound(p) == pytest.approx((4.4 + 1.2) / 2 / 2.0)
    assert core.allowed_beside(p) == pytest.approx(1.5 * 2 * 2.0 - 3.6)
    below = core.bound_verdict([p], p)  # 1.40: within the target
    assert "within the target" in below
    over = repeat(**{"cpu own": 5.0})
    text = core.bound_verdict([over], over)  # (5.0 + 1.2) / 4 = 1.55
    assert "1.55" in text and "from 2.60 s to at most 2.40 s" in text
