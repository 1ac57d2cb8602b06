"""Many runs at once: scenarios that differ only in per-run parameters advance in lockstep.

:func:`run_batch` groups scenarios by everything that must be shared by a lockstep batch (path,
duration, rates, limits, reference, offset distance, robot geometry, metrics) and runs each group
through :func:`snpd.sim.loop.simulate` with per-run arrays for what may differ: the seed, every
neuron parameter (R, eta, lambda, P0, Q, w0), the camera's noise, latency, latency jitter and drop
probability, the wheel lag, and the follower's start. The arithmetic is the same as a single run's — the same
neuron, kinematics and robot functions on arrays — and so are the random streams, so a batch
member reproduces the single run with its seed (the tests check it to the last bit).

Two engines run a group: ``"numpy"`` (:func:`snpd.sim.loop.simulate` on arrays) and ``"compiled"``
(:func:`snpd.sim.compiled.simulate_compiled`: the same functions compiled with numba and fused per
run, on every core; ``pip install 'snpd[fast]'``). They give the same metrics (tested to the last bit
on this machine). ``"auto"`` takes the compiled engine when numba is installed and the work is
large enough to pay for compiling (once per machine and version: the kernels are cached on disk)
or the kernels are already compiled, and numpy otherwise. Both engines run the leader-follower and
the consensus controllers (``controller.kind``); what the compiled engine does not simulate (full
time series, an estimated leader velocity) goes to numpy on either engine, with a warning.
"""

from __future__ import annotations

import functools
import logging
import operator
from dataclasses import fields
from pathlib import Path
from typing import Any, Callable, NamedTuple, Sequence

import numpy as np

from snpd.errors import ParameterError
from snpd.experiments.build import Run, build_run, formation_of, run_scenario
from snpd.experiments.metrics import follower_metrics_many, run_summaries, summarize
from snpd.experiments.scenario import Scenario
from snpd.sim.loop import ControlInputs

log = logging.getLogger(__name__)

__all__ = ["run_batch", "simulate_batch", "summarize_batch", "summaries_of", "Simulated", "compile_ahead", "kernel_kind", "simulate_group", "group_key", "group_keys", "resolve_engine", "choose_engine", "compiled_available", "control_steps", "ENGINES"]

ENGINES = ("auto", "compiled", "numpy")
# "auto" compiles for at least this many control steps (about 5 s of the numpy engine), and loads
# kernels compiled before on this machine for at least AUTO_CACHED_STEPS (about 0.3 s of numpy)
AUTO_MIN_STEPS = 3_000_000
AUTO_CACHED_STEPS = 200_000


_PER_RUN = {
    "": {"seed", "follower_initial"},
    "controller": {"neuron_x", "neuron_y"},
    "camera": {"noise_xy", "noise_theta", "drop_probability", "latency_frames", "latency_jitter_frames"},
    "robot": {"wheel_time_constant"},
}


@functools.cache
def _kept(cls: type, section: str) -> tuple[str, ...]:
    return tuple(f.name for f in fields(cls) if f.name not in _PER_RUN[section])


@functools.cache
def _getter(cls: type) -> Callable[[Any], tuple[Any, ...]]:
    """The fields :func:`group_key` compares, fetched at once (a scenario has more than one)."""
    return operator.attrgetter(*_kept(cls, ""))


def group_key(s: Scenario) -> str:
    """Scenarios with equal keys can share one lockstep batch: everything but the per-run fields."""
    parts = []
    for name in _kept(type(s), ""):
        value = getattr(s, name)
        if name in _PER_RUN:
            value = tuple(getattr(value, g) for g in _kept(type(value), name))
        parts.append(value)
    return repr(parts)


def group_keys(scenarios: Sequence[Scenario]) -> list[str]:
    """:func:`group_key` of each scenario; scenarios sharing their non-per-run parts as objects (as
    the seeds of a sweep point do) share one computation."""
    memo: dict[tuple[int, ...], str] = {}
    out = []
    for s in scenarios:
        ident = (id(type(s)), *map(id, _getter(type(s))(s)))
        if ident not in memo:
            memo[ident] = group_key(s)
        out.append(memo[ident])
    return out


def _compiled_module():
    try:
        from snpd.sim import compiled
    except ImportError:  # numba is an optional extra
        return None
    return compiled


def compiled_available() -> bool:
    """Whether the compiled engine can run here (numba installed)."""
    return _compiled_module() is not None


def control_steps(scenarios: Sequence[Scenario]) -> int:
    """The work of some runs: their control steps in all."""
    return sum(int(round(s.duration * s.camera.rate)) for s in scenarios)


def kernel_kind(s: Scenario) -> str:
    """Which of the compiled engine's kernels runs ``s`` (each is compiled and cached on its own):
    its ``controller.kind``, or ``"consensus_links"`` for consensus with per-link delay or loss."""
    if s.controller.kind == "consensus" and s.consensus is not None and s.consensus.lossy_links():
        return "consensus_links"
    return s.controller.kind


def _cached(module: Any, kinds: Sequence[str]) -> bool:
    """Whether the compiled kernels of runs of these kinds (:func:`kernel_kind`) are on disk (each kind's own)."""
    return all(module.is_cached() if kind == "leader_follower" else module.is_cached(kind) for kind in kinds)


def resolve_engine(engine: str, steps: int = 0, kinds: Sequence[str] = ("leader_follower",)) -> str:
    """The engine ``engine`` stands for, for ``steps`` control steps of work of runs of the
    controllers ``kinds``: "compiled" or "numpy". Raises :class:`ParameterError` for an unknown
    engine or "compiled" without numba."""
    if engine not in ENGINES:
        raise ParameterError("engine", engine, f"must be one of {', '.join(ENGINES)}")
    if engine == "numpy":
        return engine
    module = _compiled_module()
    if engine == "compiled":
        if module is None:
            raise ParameterError("engine", engine, "needs numba (pip install 'snpd[fast]')")
        return engine
    if module is None or steps < AUTO_CACHED_STEPS:
        return "numpy"
    return "compiled" if steps >= AUTO_MIN_STEPS or _cached(module, kinds) else "numpy"


def choose_engine(engine: str, scenarios: Sequence[Scenario]) -> str:
    """:func:`resolve_engine` for these runs, "auto" by their work (leader-follower and consensus
    runs alike) and whether the kernels of their controllers are compiled."""
    return resolve_engine(engine, control_steps(scenarios), sorted({kernel_kind(s) for s in scenarios}))


def simulate_group(scenarios: Sequence[Scenario], record: str = "metrics", engine: str = "auto",
                   base_dir: str | Path | None = None) -> dict[str, np.ndarray]:
    """Simulate scenarios of one group (equal :func:`group_key`) in lockstep; series have axes
    (time, run, ...). The compiled engine records metrics only. ``base_dir``: the folder a CSV
    path of the scenarios is relative to (their config file's)."""
    keys = set(group_keys(scenarios))
    if len(keys) != 1:
        raise ParameterError("scenarios", len(keys), "must share everything but per-run parameters (one group)")
    return _simulate(scenarios, record, choose_engine(engine, scenarios), base_dir)


def _simulate(scenarios: Sequence[Scenario], record: str, engine: str,
              base_dir: str | Path | None = None, key: str | None = None) -> dict[str, np.ndarray]:
    """One group on a resolved engine ("compiled" or "numpy"); each run's SNPD has its own parameters.
    ``key``: the group's :func:`group_key`, if known."""
    run = build_run(scenarios, base_dir)
    if engine == "compiled":
        unsupported = _not_compiled(record, scenarios[0])
        if unsupported:
            _say_once(f"the compiled engine does not support {unsupported}: these runs go to the numpy engine "
                      "(the same results, several times slower)")
            engine = "numpy"
    if engine == "compiled":
        return run.simulate(record, engine, inputs=_group_inputs(scenarios[0], base_dir, run, key))
    return run.simulate(record, engine)


# the last group's per-step inputs (_group_inputs)
_INPUTS: dict[tuple[str, str], ControlInputs] = {}


def _group_inputs(s: Scenario, base_dir: str | Path | None, run: Run, key: str | None = None) -> ControlInputs:
    """``run.inputs()`` of a group's runs (path, references and slip are the group's: group_key),
    made once for the chunks of one group: 5 ms a chunk, a tenth of a second of a sweep of 10,000
    runs of 50 s (measured). The last group's alone are kept: a sweep's chunks come group by group.
    A recorded path is read anew for each chunk (its file may have changed since)."""
    if getattr(s.path, "kind", None) == "csv":
        return run.inputs()
    at = (group_key(s) if key is None else key, str(base_dir))
    inputs = _INPUTS.get(at)
    if inputs is None:
        inputs = run.inputs()
        _INPUTS.clear()
        _INPUTS[at] = inputs
    return inputs


def compile_ahead(scenario: Scenario, base_dir: str | Path | None = None,
                  compiling: Callable[[], None] | None = None) -> bool:
    """Compile the compiled engine's kernels for runs like ``scenario`` (model camera) unless this
    machine has them cached, by simulating it once (the result dropped: a fresh run of its own, so
    nothing else changes); ``compiling()`` is called first. Returns whether it compiled."""
    module = _compiled_module()
    if module is None or _cached(module, (kernel_kind(scenario),)) or _not_compiled("metrics", scenario):
        return False
    if compiling is not None:
        compiling()
    summaries_of(_simulate([scenario], "metrics", "compiled", base_dir), [scenario], compiled=True)  # both kernels
    return True


def _not_compiled(record: str, s: Scenario) -> str | None:
    """What of a group the compiled engine cannot simulate (None: it can)."""
    if record != "metrics":
        return f"record={record!r} (full time series)"
    if s.controller.leader_velocity != "commanded":
        return f"controller.leader_velocity={s.controller.leader_velocity!r}"
    return None


@functools.cache
def _say_once(message: str) -> None:
    log.warning(message)


def summaries_of(series: dict[str, np.ndarray], scenarios: Sequence[Scenario], compiled: bool = False) -> list[dict[str, Any]]:
    """The summaries (:func:`snpd.experiments.metrics.summarize`'s, in :func:`run_batch`'s order) of
    the runs of one group from their series (:func:`simulate_group`'s with ``record="metrics"`` or
    more), for work that needs the series too; ``compiled``: the metrics by the compiled engine's
    kernel (the same numbers; numba installed)."""
    t, s0 = series["t"], scenarios[0]
    err, sat = series["error_norm"], series["saturated"]  # (time, run, follower)
    wf, wm = series["weights_final"], series["weights_max"]  # (2 neurons, run, follower, 2)
    # a group shares its metrics thresholds and rate (group_key), so every run's metrics come at once
    per_follower = [follower_metrics_many(t, err[:, :, j].T, sat[:, :, j].T, np.moveaxis(wf[:, :, j], 0, 1),
                                          np.moveaxis(wm[:, :, j], 0, 1), s0.metrics, s0.camera.rate,
                                          valid=series["valid"].T, compiled=compiled)
                    for j in range(err.shape[2])]
    return run_summaries(per_follower, scenarios, t, series["valid"], series["min_distance"], formation_of(s0).parents, err)


def run_batch(scenarios: Sequence[Scenario], max_batch: int = 10_000, engine: str = "auto",
              base_dir: str | Path | None = None) -> list[dict[str, Any]]:
    """Summaries of many runs, in the order given. Model-camera scenarios run in lockstep groups of
    at most ``max_batch`` runs on ``engine``; rendered-camera scenarios run one by one. ``base_dir``:
    the folder a CSV path of the scenarios is relative to (their config file's)."""
    return summarize_batch(simulate_batch(scenarios, max_batch, engine, base_dir))


class Simulated(NamedTuple):
    """:func:`simulate_batch`'s runs before their metrics: the summaries of the runs done one by one
    (None for the others), and each lockstep piece's indices, series, scenarios and engine."""

    results: list[dict[str, Any] | None]
    pieces: list[tuple[list[int], dict[str, np.ndarray], list[Scenario], str]]


def simulate_batch(scenarios: Sequence[Scenario], max_batch: int = 10_000, engine: str = "auto",
                   base_dir: str | Path | None = None) -> Simulated:
    """The simulation half of :func:`run_batch` (:func:`summarize_batch` the other): a sweep
    computes one chunk's metrics while the next chunk's kernel runs."""
    results: list[dict[str, Any] | None] = [None] * len(scenarios)
    groups: dict[str, list[int]] = {}
    for i, (s, key) in enumerate(zip(scenarios, group_keys(scenarios))):
        if s.camera_kind != "model":
            results[i] = summarize(run_scenario(s, base_dir), s)
        else:
            groups.setdefault(key, []).append(i)
    # one decision for all the work, so that "auto" does not switch engines between groups
    engine = choose_engine(engine, [scenarios[i] for idx in groups.values() for i in idx])
    pieces = []
    for key, idx in groups.items():
        for start in range(0, len(idx), max_batch):
            chunk = idx[start:start + max_batch]
            members = [scenarios[i] for i in chunk]
            pieces.append((chunk, _simulate(members, "metrics", engine, base_dir, key), members, engine))
    return Simulated(results, pieces)


def summarize_batch(done: Simulated) -> list[dict[str, Any]]:
    """The runs' summaries of a :func:`simulate_batch`, in the order its scenarios were given."""
    results = list(done.results)
    for chunk, series, members, engine in done.pieces:
        for i, summary in zip(chunk, summaries_of(series, members, engine == "compiled")):
            results[i] = summary
    return results  # type: ignore[return-value]
