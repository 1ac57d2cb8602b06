"""Many runs at once: scenarios that differ only in per-run parameters advance in lockstep.

:func:`run_batch` groups scenarios by everything that must be shared by a lockstep batch (path,
duration, rates, limits, reference, offset distance, robot geometry, metrics) and runs each group
through :func:`snpd.sim.loop.simulate` with per-run arrays for what may differ: the seed, every
neuron parameter (R, eta, lambda, P0, Q, w0), the camera's noise, latency and drop probability,
the wheel lag, and the follower's start. The arithmetic is the same as a single run's — the same
neuron, kinematics and robot functions on arrays — and so are the random streams, so a batch
member reproduces the single run with its seed (the tests check it to the last bit).
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any, Sequence

import numpy as np

from snpd.errors import ParameterError
from snpd.experiment import Scenario, follower_metrics, follower_starts, formation_of, run_scenario, run_summary, schedule_of, slip_schedule, summarize
from snpd.formation import FormationController, NeuronParams, world_pose
from snpd.neuron import SNPD
from snpd.sim.camera_model import BatchModelCamera
from snpd.sim.loop import simulate
from snpd.sim.paths import make_path

__all__ = ["run_batch", "simulate_group", "group_key"]


_PER_RUN = {
    "": {"seed", "follower_initial"},
    "controller": {"neuron_x", "neuron_y"},
    "camera": {"noise_xy", "noise_theta", "drop_probability", "latency_frames"},
    "robot": {"wheel_time_constant"},
}


def group_key(s: Scenario) -> str:
    """Scenarios with equal keys can share one lockstep batch: everything but the per-run fields."""
    parts = []
    for f in fields(s):
        if f.name in _PER_RUN[""]:
            continue
        value = getattr(s, f.name)
        if f.name in _PER_RUN:
            value = tuple((g.name, getattr(value, g.name)) for g in fields(value) if g.name not in _PER_RUN[f.name])
        parts.append((f.name, value))
    return repr(parts)


def _neurons(params: Sequence[NeuronParams]) -> SNPD:
    col = lambda name: np.array([getattr(p, name) for p in params], dtype=float)  # noqa: E731
    # (B, 1): one value per run, broadcast over its followers
    return SNPD(R=col("R")[:, None], eta=col("eta")[:, None], lam=col("lam")[:, None],
                P0=col("P0")[:, None], Q=col("Q")[:, None], w0=col("w0")[:, None])


def simulate_group(scenarios: Sequence[Scenario], record: str = "metrics") -> dict[str, np.ndarray]:
    """Simulate scenarios of one group (equal :func:`group_key`) in lockstep; series have axes (time, run, ...)."""
    keys = {group_key(s) for s in scenarios}
    if len(keys) != 1:
        raise ParameterError("scenarios", len(keys), "must share everything but per-run parameters (one group)")
    s0 = scenarios[0]
    if s0.camera_kind != "model":
        raise ParameterError("camera_kind", s0.camera_kind, "lockstep batches need the model camera")
    path = make_path(s0.path)
    form = formation_of(s0)
    rel0 = np.stack([follower_starts(s, form) for s in scenarios])
    follower0 = world_pose(np.asarray(path.initial_pose), rel0)
    controller = FormationController(
        s0.controller,
        neuron_x=_neurons([s.controller.neuron_x for s in scenarios]),
        neuron_y=_neurons([s.controller.neuron_y for s in scenarios]),
    )
    camera = BatchModelCamera([s.camera for s in scenarios], [np.random.default_rng(s.seed) for s in scenarios])
    tau = np.array([s.robot.wheel_time_constant for s in scenarios])
    return simulate(path, follower0, controller, camera, s0.duration, s0.camera.rate, s0.robot,
                    wheel_time_constant=tau, record=record, parents=form.parents, references=schedule_of(s0, form).at,
                    slip=slip_schedule(s0.disturbances, form.n + 1))


def _summaries(series: dict[str, np.ndarray], scenarios: Sequence[Scenario]) -> list[dict[str, Any]]:
    t = series["t"]
    out = []
    for b, s in enumerate(scenarios):
        err, sat = series["error_norm"][:, b], series["saturated"][:, b]
        wf, wm = series["weights_final"][:, b], series["weights_max"][:, b]  # (2 neurons, F, 2)
        followers = [follower_metrics(t, err[:, j], sat[:, j], wf[:, j], wm[:, j], s.metrics, s.camera.rate)
                     for j in range(err.shape[1])]
        out.append(run_summary(followers, s, t, series["valid"][:, b], truth=True, min_distance=series["min_distance"][:, b]))
    return out


def run_batch(scenarios: Sequence[Scenario], max_batch: int = 10_000) -> list[dict[str, Any]]:
    """Summaries of many runs, in the order given. Model-camera scenarios run in lockstep groups of
    at most ``max_batch`` runs; rendered-camera scenarios run one by one."""
    results: list[dict[str, Any] | None] = [None] * len(scenarios)
    groups: dict[str, list[int]] = {}
    for i, s in enumerate(scenarios):
        if s.camera_kind != "model":
            results[i] = summarize(run_scenario(s), s)
        else:
            groups.setdefault(group_key(s), []).append(i)
    for idx in groups.values():
        for start in range(0, len(idx), max_batch):
            chunk = idx[start:start + max_batch]
            members = [scenarios[i] for i in chunk]
            for i, summary in zip(chunk, _summaries(simulate_group(members), members)):
                results[i] = summary
    return results  # type: ignore[return-value]
