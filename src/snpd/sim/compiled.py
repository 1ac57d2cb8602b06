"""The lockstep batch simulator, compiled: :func:`snpd.sim.loop.simulate` fused per run with numba.

Not a second implementation of the math: the kernel below calls the component functions of
:mod:`snpd.control.neuron` (eqs 8-11), :mod:`snpd.control.formation` (eqs 1, 2, 4, saturation),
:mod:`snpd.control.consensus` (one link of the consensus error),
:mod:`snpd.sim.turtlebot3` (firmware, wheels, exact lag, quadrature) and :mod:`snpd.sim.measurement`
/ :mod:`snpd.sim.noise` (noise, drops), which numba compiles for scalars (``register_jitable``).
Both engines take their per-step inputs from :func:`snpd.sim.loop.control_inputs`. What is written
here is only the loop (:func:`_one_run`): the order of a control step of :func:`~snpd.sim.loop.simulate`
(camera, leader command, controller on a delivered frame, hold, metrics, robots), for one run at a
time, runs spread over the thread pool in chunks, with no array temporaries. A test walks both loops
through every branch (latency 0 and more, its jitter, dropped frames, a chain's feedforward, slip, switches,
wheel lag 0 and more, substeps, wheel radius and wheelbase errors, command quantization on, off and truncated, the firmware's per-wheel
limit) and checks they give the same metrics to the last bit (both call the same libm; on a platform
where numpy's own SIMD functions are used, expect agreement to round-off).

The kernel's arguments are grouped in named tuples: what every run is given at each step
(:class:`Steps`), the robots' and the controller's constants (:class:`Robot`, :class:`Control`), what
differs between runs (:class:`Runs`, :class:`Camera`) and the outputs (:class:`Metrics`).

The lead robot's path commands are the same in every run, so its trajectory is computed once per
distinct wheel lag and shared. Supports what :func:`snpd.experiments.batch.simulate_group`
needs: ``record="metrics"``, the model camera, the commanded leader velocity, formations with any
parents, reference schedules and wheel slip, and both controllers: the leader-follower one and the
consensus one (:class:`~snpd.control.consensus.ConsensusController`, each run's graph in
:class:`Links`, its per-link delay and loss in :class:`Network`: the buffer of
:class:`~snpd.control.links.LinkBuffer` per run, its loss draws by :mod:`snpd.sim.link_draws`;
tests/test_compiled_consensus.py walks both loops through it the same way).
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path
from typing import Any, Callable, NamedTuple

import numba
import numpy as np
from numba import types
from numba.cpython.unsafe.tuple import tuple_setitem
from numba.extending import overload, register_jitable

from snpd import checks, elementwise
from snpd.checks import wrap
from snpd.control import consensus, formation, neuron
from snpd.control import links as control_links
from snpd.control.consensus import ConsensusController, consensus_term
from snpd.control.links import ARRIVAL_TOLERANCE
from snpd.control.formation import (
    FormationController, command_components, offset_components, relative_components, rotated_components, saturate_components,
)
from snpd.errors import ParameterError
from snpd.control.neuron import ekf_components, input_components, pd_output, previous_error
from snpd.sim import link_draws, measurement, noise, turtlebot3
from snpd.sim.link_draws import link_draw_index, link_uniforms
from snpd.sim.loop import ControlInputs, control_inputs
from snpd.sim.measurement import BatchNoisyPoses, deliverable, draw_index, draws_per_frame, frame_jitter, kept_frame
from snpd.sim.noise import normal, uniform
from snpd.sim.paths import LeaderPath
from snpd.sim.turtlebot3 import (
    TurtleBot3Params, firmware_command, ground_components, integrate_components, lag_factors, wheel_components,
)

# runs the kernel hands a thread at a time at most (numba.parallel_chunksize); snpd.experiments.sweep
# makes a threaded chunk whole pieces for every thread so that both cores stay busy to its end
KERNEL_PIECE = 256

__all__ = ["simulate_compiled", "follower_metric_arrays", "set_threads", "cache_dir", "is_cached", "KERNEL_PIECE"]


@overload(elementwise.select)
def _select_scalar(condition, a, b):
    if isinstance(condition, types.Boolean) and isinstance(a, types.Number) and isinstance(b, types.Number):
        return lambda condition, a, b: a if condition else b
    return None


@overload(elementwise.mod_2pi)
def _mod_2pi_scalar(x):
    if not isinstance(x, types.Float):
        return None
    two_pi = elementwise.TWO_PI

    def impl(x):
        # fmod is exact, so where it needs no reduction or one subtraction of 2 pi (Sterbenz) the
        # result is x itself or one rounded addition: the same bits as np.mod, without the libm call
        if 0.0 < x < two_pi:
            return x
        if -two_pi < x < 0.0:
            return x + two_pi
        if two_pi < x < 2.0 * two_pi:
            return x - two_pi
        return np.mod(x, two_pi)
    return impl


@overload(turtlebot3.single)
def _single_scalar(x):
    if not isinstance(x, types.Number):
        return None
    return lambda x: np.float64(np.float32(x))  # to a C float and back, as the numpy function


@overload(noise.normal_quantile)
def _normal_quantile_scalar(u):
    if not isinstance(u, types.Float):
        return None
    edge = 0.5 - noise.P_LOW

    def impl(u):  # the branch taken, rather than both evaluated (95 % of draws skip the log)
        return noise.quantile_central(u) if abs(u - 0.5) <= edge else noise.quantile_tail(u)
    return impl


for _fn in (
    elementwise.clip, checks.wrap, neuron.pd_output, neuron.ekf_components, formation.relative_components, formation.rotated_components,
    formation.offset_components, formation.command_components, formation.saturate_components,
    turtlebot3.command_steps, turtlebot3.quantize, turtlebot3.wheel_goal_units, turtlebot3.firmware_command,
    turtlebot3.wheel_components, turtlebot3.body_components, turtlebot3.ground_components,
    turtlebot3.integrate_components, noise.mix64, noise.uniform, noise.quantile_central, noise.quantile_tail, noise.normal,
    measurement.draws_per_frame, measurement.draw_index, measurement.kept_frame,
    measurement.jitter_draw_index, measurement.frame_jitter, measurement.deliverable,
    elementwise.dot, neuron.input_components, neuron.previous_error, consensus.consensus_term,
    link_draws.link_draw_index,
):
    register_jitable(error_model="numpy")(_fn)  # no zero-division checks: inf and NaN as numpy


@overload(elementwise.with_item)
def _with_item_tuple(t, i, value):
    if isinstance(t, types.UniTuple):
        return lambda t, i, value: tuple_setitem(t, i, value)  # a new tuple, in registers
    return None


def cache_dir() -> Path:
    """Where compiled kernels are kept between processes: ``$SNPD_CACHE_DIR``, else
    ``$XDG_CACHE_HOME/snpd`` (``~/.cache/snpd``), in a folder named after a digest of numba's version
    and of every source file the kernels are compiled from. numba itself only watches the file of
    the jitted function; the digest makes a change to any of the math a new folder, never a stale
    kernel."""
    base = os.environ.get("SNPD_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "snpd")
    digest = hashlib.sha256(numba.__version__.encode())
    for module in (elementwise, checks, neuron, formation, consensus, control_links, turtlebot3, noise, measurement,
                   link_draws, sys.modules[__name__]):
        digest.update(Path(module.__file__).read_bytes())
    return Path(base) / f"numba-{digest.hexdigest()[:16]}"


# the simulation's kernel of each controller.kind (each compiled on its first use); consensus with
# per-link delay or loss has a kernel of its own, so that the one without links stays as fast
_KERNELS = {"leader_follower": "_kernel", "consensus": "_consensus_kernel", "consensus_links": "_linked_kernel"}


def is_cached(kind: str = "leader_follower") -> bool:
    """Whether this machine already holds the compiled kernels of these sources for ``kind``'s
    runs (the simulation's of that controller and the metrics', which other commands than a sweep
    do not compile); ``"consensus_links"``: consensus runs with per-link delay or loss."""
    folder = cache_dir()
    return folder.is_dir() and all(any(folder.rglob(f"compiled.{name}-*.nbi")) for name in (_KERNELS[kind], "_metrics_kernel"))


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def _cached_jit(**options: Any) -> Callable[[Callable], Any]:
    def decorate(fn: Callable) -> Any:
        folder = cache_dir()
        if not _writable(folder):
            # no cache rather than numba's fallback next to this file, which would not see the math change
            return numba.njit(error_model="numpy", **options)(fn)
        saved = numba.config.CACHE_DIR
        numba.config.CACHE_DIR = str(folder)  # read when the dispatcher sets up its cache
        try:
            return numba.njit(cache=True, error_model="numpy", **options)(fn)
        finally:
            numba.config.CACHE_DIR = saved
    return decorate


def set_threads(n: int) -> None:
    """Threads the compiled kernel uses (default: one per core)."""
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


class Steps(NamedTuple):
    """What every run is given at each control step ``k`` (:func:`snpd.sim.loop.control_inputs`), and
    the lead robot's poses, computed once per distinct wheel lag ``u``."""

    path_cmd: np.ndarray  # (k, 2): the lead robot's path command (v, w)
    references: np.ndarray  # (k, F, 2)
    slip: np.ndarray  # (k, robot, 2): left, right
    leader_pose: np.ndarray  # (k, u, 3)
    leader_cs: np.ndarray  # (k, u, 2): cos and sin of its heading


class Robot(NamedTuple):
    """The robots' constants (:class:`~snpd.sim.turtlebot3.TurtleBot3Params`) and the substep ``h``."""

    h: float
    substeps: int
    radius: float
    separation: float
    resolution: float
    v_max: float
    w_max: float
    truncate: bool
    wheel_limit: int
    real: np.ndarray  # (robot, 3): each robot's real left and right wheel radius and wheelbase


class Control(NamedTuple):
    """The formation controller's constants: each follower's leader (0 the lead robot, ``k`` follower ``k``;
    all 0 under consensus), ``d`` and the command limits."""

    parents: np.ndarray
    d: float
    v_max: float
    w_max: float


class Links(NamedTuple):
    """Each run's communication graph (:class:`~snpd.control.graphs.Graph`) under consensus
    (:func:`_consensus_kernel`; the leader-follower kernel has none)."""

    adjacency: np.ndarray  # (B, F, F): a_ij, robot i + 1 hears robot j + 1
    pinning: np.ndarray  # (B, F): b_i
    divisor: np.ndarray  # (B, F): what each robot's error sum is divided by (Graph.divisor)


class Network(NamedTuple):
    """Each run's per-link delay and loss under consensus (:class:`~snpd.control.links.LinkBuffer`'s;
    :func:`_hear_late`), for :func:`_linked_kernel`."""

    t: np.ndarray  # (k,): each step's time, the one the numpy loop gives the buffer
    delay: np.ndarray  # (B, F, F) s: robot i + 1 hears robot j + 1 this late
    loss: np.ndarray  # (B, F, F): the probability that a copy is lost on that link
    longest: float  # the longest delay of all runs: a message this old has arrived on every link
    size: int  # the most messages in flight at once (_flight_size)


class Runs(NamedTuple):
    """What differs between runs (first axis): the followers' start poses, the wheel lag factors and
    which lead robot track they make, the neurons of the x and y errors (:func:`_neuron_table`)."""

    follower0: np.ndarray  # (B, F, 3)
    lag: np.ndarray  # (B, 8): turtlebot3.lag_factors
    leader_of_run: np.ndarray  # (B,): index u of Steps.leader_pose
    neuron_x: np.ndarray  # (B, F, 13)
    neuron_y: np.ndarray


class Camera(NamedTuple):
    """The model camera of every run (:class:`~snpd.sim.measurement.BatchNoisyPoses`)."""

    keys: np.ndarray  # (B,): random stream keys
    sigma: np.ndarray  # (B, robot, 3): noise standard deviations
    latency: np.ndarray  # (B,): frames
    jitter: np.ndarray  # (B,): frames, the most a frame's latency exceeds latency
    drop: np.ndarray  # (B,): drop probability


class Metrics(NamedTuple):
    """The outputs, run-major: ``record="metrics"`` of :func:`snpd.sim.loop.simulate`."""

    valid: np.ndarray  # (B, k)
    saturated: np.ndarray  # (B, k, F)
    error_norm: np.ndarray  # (B, k, F)
    min_distance: np.ndarray  # (B, k)
    weights_final: np.ndarray  # (2 neurons, B, F, 2)
    weights_max: np.ndarray  # (2 neurons, B, F, 2)


# one neuron's state in the kernel: w1, w2, P11, P12, P21, P22, e(k-1), started (0 or 1)
_W, _P, _E_PREV, _STARTED, _NEURON_STATE = 0, 2, 6, 7, 8
# and its parameters (_neuron_table): the initial state (w, P), R, eta, lam, Q
_R, _ETA, _LAM, _Q = 6, 7, 8, 9


@numba.njit(inline="always", error_model="numpy")
def _neuron_step(s, prm, e):
    """One step of an SNPD on its state ``s`` with its parameters ``prm``; returns ``u(k)``. The
    kernel steps a run's neurons only on a delivered frame, so there is no ``active`` mask here;
    the rest is :meth:`snpd.control.neuron.Neuron.step` with the math of
    :class:`~snpd.control.neuron.SNPD`, by the same component functions."""
    x = input_components(e, previous_error(e, s[_E_PREV], s[_STARTED] != 0.0))
    w = (s[_W], s[_W + 1])
    P = ((s[_P], s[_P + 1]), (s[_P + 2], s[_P + 3]))
    Q = ((prm[_Q], prm[_Q + 1]), (prm[_Q + 2], prm[_Q + 3]))
    u = pd_output(w, x)
    w, P, _ = ekf_components(w, P, x, e, prm[_R], prm[_ETA], prm[_LAM], Q)
    s[_W], s[_W + 1] = w
    s[_P], s[_P + 1] = P[0]
    s[_P + 2], s[_P + 3] = P[1]
    s[_E_PREV], s[_STARTED] = e, 1.0
    return u


@numba.njit(inline="always", error_model="numpy")
def _command(j, u_x, u_y, xr, yr, tr, lv, lw, robot, control, hold, sat, cmd):
    """Follower ``j``'s command from its neurons' outputs: eq 4 with the feedforward ``(lv, lw)``, the
    controller's limits (:meth:`snpd.control.formation.NeuronPairController._command`), then its
    firmware's."""
    v_raw, w_raw = command_components(u_x, u_y, xr, yr, tr, lv, lw, control.d)
    v, w, clipped = saturate_components(v_raw, w_raw, control.v_max, control.w_max)
    hold[j, 0], hold[j, 1], sat[j] = v, w, clipped
    cmd[j, 0], cmd[j, 1] = firmware_command(v, w, robot.resolution, robot.v_max, robot.w_max, robot.truncate,
                                            robot.wheel_limit, robot.radius, robot.separation)


@numba.njit(inline="always", error_model="numpy")
def _gaps(meas, refs, d, rel, gap):
    """Every follower's pose in robot 0's frame (eq 1) and its offset point's gap to its place,
    ``g = p - delta`` (eq 2; :meth:`snpd.control.consensus.ConsensusController.step`)."""
    for j in range(rel.shape[0]):
        xr, yr, tr = relative_components(meas[0, 0], meas[0, 1], meas[0, 2], meas[j + 1, 0], meas[j + 1, 1], meas[j + 1, 2])
        xh, yh = offset_components(xr, yr, tr, d)
        rel[j, 0], rel[j, 1], rel[j, 2] = xr, yr, tr
        gap[j, 0], gap[j, 1] = xh - refs[j, 0], yh - refs[j, 1]


@numba.njit(inline="always", error_model="numpy")
def _hear(gap, heard):
    """What each robot ``i`` hears of each robot ``j``'s gap, ``heard[i, j]``: ``j``'s gap of this
    step (no link delay or loss; :func:`_hear_late` with them)."""
    for i in range(gap.shape[0]):
        for j in range(gap.shape[0]):
            heard[i, j, 0], heard[i, j, 1] = gap[j, 0], gap[j, 1]


@numba.njit(inline="always", error_model="numpy")
def _hear_late(b, k, m, key, gap, net, heard, flight_t, flight_gap, flight_kept, head, count):
    """:meth:`snpd.control.links.LinkBuffer.exchange` of run ``b`` at step ``k``, in its order: every
    robot sends its gap ``gap`` as its message ``m`` (under the model camera every robot sends on
    every delivered frame, so all have sent ``m`` before: one count, one first message); ``heard``
    is what each robot holds of each neighbour's (``heard[i, j]``), updated in place. The messages
    in flight are a ring of ``net.size`` from ``head``, ``count`` of them; returns the new head and count."""
    t, n, size = net.t[k], gap.shape[0], net.size
    if m == 0:  # before anything arrives a link holds the sender's first gap (as if sent before the start)
        _hear(gap, heard)
    s = head + count
    if s >= size:
        s -= size
    flight_t[s] = t
    for j in range(n):
        flight_gap[s, j, 0], flight_gap[s, j, 1] = gap[j, 0], gap[j, 1]
    for i in range(n):
        for j in range(n):
            q = net.loss[b, i, j]
            # no draw on a link that loses nothing: u in (0, 1) is never below 0, as numpy's draw
            lost = q > 0.0 and uniform(key, link_draw_index(m, np.uint64(n), np.uint64(i), np.uint64(j))) < q
            flight_kept[s, i, j] = not lost
    count += 1
    for o in range(count):  # oldest first: each link ends on its newest arrival
        s = head + o
        if s >= size:
            s -= size
        for i in range(n):
            for j in range(n):
                if flight_kept[s, i, j] and flight_t[s] + net.delay[b, i, j] <= t + ARRIVAL_TOLERANCE:
                    heard[i, j, 0], heard[i, j, 1] = flight_gap[s, j, 0], flight_gap[s, j, 1]
    while count > 0 and flight_t[head] + net.longest <= t + ARRIVAL_TOLERANCE:  # arrived on every link
        head = head + 1 if head + 1 < size else 0
        count -= 1
    return head, count


@numba.njit(inline="always", error_model="numpy")
def _consensus_error(i, gap, heard, A, pin, div):
    """Robot ``i``'s consensus error ``(e_x, e_y)``: :func:`snpd.control.consensus.consensus_error`'s
    sum in its order (neighbours ``j = 1..N``, every term, zero weights too, then the reference's),
    then its one division."""
    e_x, e_y = 0.0, 0.0
    for j in range(gap.shape[0]):
        e_x = consensus_term(e_x, A[i, j], gap[i, 0], heard[i, j, 0])
        e_y = consensus_term(e_y, A[i, j], gap[i, 1], heard[i, j, 1])
    return consensus_term(e_x, pin[i], gap[i, 0], 0.0) / div[i], consensus_term(e_y, pin[i], gap[i, 1], 0.0) / div[i]


@numba.njit(inline="always", error_model="numpy")
def _advance(x, y, th, wl, wr, cmd_v, cmd_w, sl, sr, L, robot, r):
    """:meth:`snpd.sim.turtlebot3.TurtleBot3.advance` of robot ``r`` (0 the lead robot), without the odometry."""
    tl, tr = wheel_components(cmd_v, cmd_w, robot.radius, robot.separation)
    rl, rr, b = robot.real[r, 0], robot.real[r, 1], robot.real[r, 2]
    e_end = L[6]
    for _ in range(robot.substeps):
        gl, gr = wl - tl, wr - tr
        v_t, w_t = ground_components(tl, tr, rl, rr, b, sl, sr)
        dv, dw = ground_components(gl, gr, rl, rr, b, sl, sr)
        x, y, th = integrate_components(x, y, th, v_t, w_t, dv, dw, L, robot.h)
        wl, wr = tl + gl * e_end, tr + gr * e_end
    return x, y, wrap(th), wl, wr


@_cached_jit()
def _leader_tracks(lead0, path_cmd, slip, lags, robot):
    """The lead robot's poses at every step, and their cos and sin, once per distinct wheel lag."""
    n, U = path_cmd.shape[0], lags.shape[0]
    track = np.empty((n, U, 3))
    cs = np.empty((n, U, 2))
    for u in range(U):
        L = (lags[u, 0], lags[u, 1], lags[u, 2], lags[u, 3], lags[u, 4], lags[u, 5], lags[u, 6], lags[u, 7])
        x, y, th, wl, wr = lead0[0], lead0[1], lead0[2], 0.0, 0.0
        for k in range(n):
            track[k, u, 0], track[k, u, 1], track[k, u, 2] = x, y, th
            cs[k, u, 0], cs[k, u, 1] = np.cos(th), np.sin(th)
            cmd_v, cmd_w = firmware_command(path_cmd[k, 0], path_cmd[k, 1], robot.resolution, robot.v_max, robot.w_max,
                                           robot.truncate, robot.wheel_limit, robot.radius, robot.separation)
            x, y, th, wl, wr = _advance(x, y, th, wl, wr, cmd_v, cmd_w, slip[k, 0, 0], slip[k, 0, 1], L, robot, 0)
    return track, cs


@numba.njit(error_model="numpy")
def _one_run(b, steps, robot, control, runs, camera, links, net, out):
    """Run ``b`` from start to end: the control step of :func:`snpd.sim.loop.simulate`, in its order.
    ``links``: the consensus graphs (None: leader-follower); ``net``: their per-link delay and loss
    (None: every robot hears every gap of this step).

    A function of its own rather than the body of the kernel's parallel loop: there numba (0.68)
    loses writes made through a tuple of arrays (``out``); through a call they arrive."""
    n_steps = steps.path_cmd.shape[0]
    F = runs.follower0.shape[1]
    n_robots = F + 1
    per_frame = np.uint64(draws_per_frame(n_robots))
    parents, d = control.parents, control.d
    lt = runs.leader_of_run[b]
    L = (runs.lag[b, 0], runs.lag[b, 1], runs.lag[b, 2], runs.lag[b, 3], runs.lag[b, 4], runs.lag[b, 5],
         runs.lag[b, 6], runs.lag[b, 7])
    key, latency, jitter, sigma = camera.keys[b], camera.latency[b], camera.jitter[b], camera.sigma[b]
    size = latency + jitter + 1  # the frames that may still arrive
    slot = 0  # k % size, kept without a division
    ring = np.empty((size, n_robots, 3))
    kept = np.zeros(size, dtype=np.bool_)
    arrival = np.zeros(size, dtype=np.int64)  # the step each frame arrives at
    last = -1  # the frame the controller used last
    z = np.empty(3 * n_robots)
    pose = runs.follower0[b].copy()
    wheel = np.zeros((F, 2))
    cmd = np.zeros((F, 2))  # what each robot's firmware executes
    hold = np.zeros((F, 2))  # the controller's last (saturated) command
    held = np.zeros((F, 2))
    sat = np.zeros(F, dtype=np.bool_)
    neurons = np.zeros((F, 2, _NEURON_STATE))  # per follower and axis (0: x, 1: y)
    for j in range(F):
        for i in range(_E_PREV):  # w, P: the neurons' initial state
            neurons[j, 0, i] = runs.neuron_x[b, j, i]
            neurons[j, 1, i] = runs.neuron_y[b, j, i]
    peak_w = np.zeros((F, 2, 2))
    rel = np.empty((F, 3))  # consensus: each follower's pose in robot 0's frame, its gap, what it hears
    gap = np.empty((F, 2))
    heard = np.empty((F, F, 2))
    sent, head, count = np.uint64(0), 0, 0  # the links: messages each robot has sent, the ring in flight
    if net is not None:
        flight_t = np.empty(net.size)
        flight_gap = np.empty((net.size, F, 2))
        flight_kept = np.empty((net.size, F, F), dtype=np.bool_)
    for k in range(n_steps):
        # 1. the camera exposes the true poses at t_k and delivers the newest deliverable frame
        #    (BatchNoisyPoses._deliver: no further back than latency + jitter frames)
        kk = np.uint64(k)
        for m in range(3 * n_robots):
            z[m] = normal(key, draw_index(kk, per_frame, np.uint64(m)))
        for r in range(n_robots):
            for c in range(3):
                true_rc = steps.leader_pose[k, lt, c] if r == 0 else pose[r - 1, c]
                ring[slot, r, c] = true_rc + sigma[r, c] * z[3 * r + c]
            ring[slot, r, 2] = wrap(ring[slot, r, 2])
        kept[slot] = kept_frame(key, kk, per_frame, camera.drop[b])
        arrival[slot] = k + latency + (np.int64(frame_jitter(key, kk, jitter)) if jitter > 0 else 0)  # no draw without jitter
        read = -1
        for o in range(jitter + 1):  # newest first
            s = slot - latency - o
            if s < 0:  # latency + o < size: one turn of the ring at most
                s += size
            if deliverable(k, k - latency - o, last, kept[s], arrival[s]):
                read, last = s, k - latency - o
                break
        valid = read >= 0
        # 2.-3. on a delivered frame, the controller; every robot otherwise keeps its command
        if valid and links is not None:
            # every gap first (robot 0's frame), then each robot's error, neurons and command;
            # the feedforward is robot 0's velocity for every robot
            _gaps(ring[read], steps.references[k], d, rel, gap)
            if net is None:
                _hear(gap, heard)
            else:
                head, count = _hear_late(b, k, sent, key, gap, net, heard, flight_t, flight_gap, flight_kept, head, count)
                sent += np.uint64(1)
            lv, lw = steps.path_cmd[k, 0], steps.path_cmd[k, 1]
            for j in range(F):
                e_x, e_y = _consensus_error(j, gap, heard, links.adjacency[b], links.pinning[b], links.divisor[b])
                u_x = _neuron_step(neurons[j, 0], runs.neuron_x[b, j], e_x)
                u_y = _neuron_step(neurons[j, 1], runs.neuron_y[b, j], e_y)
                _command(j, u_x, u_y, rel[j, 0], rel[j, 1], rel[j, 2], lv, lw, robot, control, hold, sat, cmd)
        elif valid:
            for j in range(F):  # a follower's feedforward is the command its leader held so far
                held[j, 0], held[j, 1] = hold[j, 0], hold[j, 1]
            for j in range(F):
                q = parents[j]
                xr, yr, tr = relative_components(ring[read, q, 0], ring[read, q, 1], ring[read, q, 2],
                                                 ring[read, j + 1, 0], ring[read, j + 1, 1], ring[read, j + 1, 2])
                xh, yh = offset_components(xr, yr, tr, d)
                u_x = _neuron_step(neurons[j, 0], runs.neuron_x[b, j], steps.references[k, j, 0] - xh)
                u_y = _neuron_step(neurons[j, 1], runs.neuron_y[b, j], steps.references[k, j, 1] - yh)
                if q == 0:
                    lv, lw = steps.path_cmd[k, 0], steps.path_cmd[k, 1]
                else:
                    lv, lw = held[q - 1, 0], held[q - 1, 1]
                _command(j, u_x, u_y, xr, yr, tr, lv, lw, robot, control, hold, sat, cmd)
        # metrics of the true poses (before the robots move, as the numpy loop records them)
        out.valid[b, k] = valid
        lx, ly, lth = steps.leader_pose[k, lt, 0], steps.leader_pose[k, lt, 1], steps.leader_pose[k, lt, 2]
        for j in range(F):
            out.saturated[b, k, j] = sat[j]
            q = parents[j]
            if q == 0:  # the shared leader's cos and sin, computed once per step
                xr, yr, tr = rotated_components(steps.leader_cs[k, lt, 0], steps.leader_cs[k, lt, 1], lx, ly, lth,
                                                pose[j, 0], pose[j, 1], pose[j, 2])
            else:
                xr, yr, tr = relative_components(pose[q - 1, 0], pose[q - 1, 1], pose[q - 1, 2],
                                                 pose[j, 0], pose[j, 1], pose[j, 2])
            xh, yh = offset_components(xr, yr, tr, d)
            out.error_norm[b, k, j] = np.hypot(steps.references[k, j, 0] - xh, steps.references[k, j, 1] - yh)
            for a in range(2):
                for i in range(2):
                    peak_w[j, a, i] = np.maximum(peak_w[j, a, i], neurons[j, a, _W + i])
        closest = np.inf
        for r1 in range(n_robots):
            for r2 in range(r1 + 1, n_robots):
                ax, ay = (lx, ly) if r1 == 0 else (pose[r1 - 1, 0], pose[r1 - 1, 1])
                closest = min(closest, np.hypot(ax - pose[r2 - 1, 0], ay - pose[r2 - 1, 1]))
        out.min_distance[b, k] = closest
        # 4. the followers move for one frame period with their commands held
        for j in range(F):
            pose[j, 0], pose[j, 1], pose[j, 2], wheel[j, 0], wheel[j, 1] = _advance(
                pose[j, 0], pose[j, 1], pose[j, 2], wheel[j, 0], wheel[j, 1], cmd[j, 0], cmd[j, 1],
                steps.slip[k, j + 1, 0], steps.slip[k, j + 1, 1], L, robot, j + 1)
        slot = slot + 1 if slot + 1 < size else 0
    for j in range(F):
        for a in range(2):
            for i in range(2):
                out.weights_final[a, b, j, i] = neurons[j, a, _W + i]
                out.weights_max[a, b, j, i] = peak_w[j, a, i]


@_cached_jit(parallel=True)
def _kernel(steps, robot, control, runs, camera, out):
    """Every leader-follower run, spread over the thread pool (:func:`_one_run` without links: numba
    compiles it without the consensus branch, a test of an argument against None being decided at
    compile time)."""
    for b in numba.prange(runs.follower0.shape[0]):
        _one_run(b, steps, robot, control, runs, camera, None, None, out)


@_cached_jit(parallel=True)
def _consensus_kernel(steps, robot, control, runs, camera, links, out):
    """Every consensus run, spread over the thread pool (:func:`_one_run` with each run's graph)."""
    for b in numba.prange(runs.follower0.shape[0]):
        _one_run(b, steps, robot, control, runs, camera, links, None, out)


@_cached_jit(parallel=True)
def _linked_kernel(steps, robot, control, runs, camera, links, net, out):
    """Every consensus run with per-link delay and loss (:func:`_one_run` with each run's graph and links)."""
    for b in numba.prange(runs.follower0.shape[0]):
        _one_run(b, steps, robot, control, runs, camera, links, net, out)


def _neuron_table(n: Any, B: int, F: int) -> np.ndarray:
    """Per run and follower: w1, w2, P (4), R, eta, lam, Q (4) of a (batch of) SNPD."""
    if n.k != 0:
        raise ValueError("the compiled simulator needs fresh neurons (reset the controller first)")
    cols = [np.broadcast_to(n.w, (B, F, 2)), np.broadcast_to(n.P, (B, F, 2, 2)).reshape(B, F, 4)]
    cols += [np.broadcast_to(x, (B, F))[..., None] for x in (n.R, n.eta, n.lam)]
    cols.append(np.broadcast_to(n.Q, (B, F, 2, 2)).reshape(B, F, 4))
    return np.ascontiguousarray(np.concatenate(cols, axis=-1))


def _links(controller: FormationController | ConsensusController, B: int, F: int, parents: np.ndarray) -> Links | None:
    """The kernel's graph arrays: each run's (one graph for all, or one per run); None under leader-follower."""
    if not isinstance(controller, ConsensusController):
        return None
    graph = controller.graph
    if graph.n != F:
        raise ParameterError("consensus.graph", graph.adjacency.tolist(), f"has {graph.n} robots for {F} followers")
    if np.any(parents != 0):
        raise ParameterError("parents", parents.tolist(), "must all be 0 under consensus: every follower is taken "
                             "against robot 0")
    try:
        return Links(*(np.ascontiguousarray(np.broadcast_to(a, (B,) + a.shape[-n:]), dtype=float)
                       for a, n in ((graph.adjacency, 2), (graph.pinning, 1), (graph.divisor, 1))))
    except ValueError:
        raise ParameterError("consensus.graph", graph.batch_shape,
                             f"must be one graph or one per run ({B}), not batch shape {graph.batch_shape}") from None


def _network(controller: FormationController | ConsensusController, camera: BatchNoisyPoses, t: np.ndarray,
             B: int, F: int) -> Network | None:
    """The kernel's per-link delays and losses of the consensus controller's links (None: none).
    Its loss draws are taken as :func:`snpd.experiments.build.links_of` makes them, keyed by each
    run's camera key; links that draw otherwise are refused rather than given other losses."""
    buffer = getattr(controller, "links", None)
    if buffer is None:
        return None
    try:
        delay, loss = (np.ascontiguousarray(np.broadcast_to(a, (B, F, F)), dtype=float) for a in (buffer.delay, buffer.loss))
    except ValueError:
        raise ParameterError("consensus.link_delay", buffer.delay.shape, f"must be one ({F}, {F}) matrix for all runs or "
                             f"one per run ({B}, {F}, {F}), as the losses (shape {buffer.loss.shape})") from None
    if buffer.lossy:
        m = np.zeros((B, F), dtype=np.uint64)
        if not np.array_equal(np.asarray(buffer.draws(m)), link_uniforms(camera.keys, m)):
            raise ParameterError("consensus.links", "draws", "the compiled engine draws the links' losses from each "
                                 "run's camera key (snpd.sim.link_draws.link_uniforms(camera.keys, m)); these draws "
                                 "differ: run them on the numpy engine")
    longest = float(delay.max())
    return Network(t, delay, loss, longest, _flight_size(t, longest))


def _flight_size(t: np.ndarray, longest: float) -> int:
    """The most messages in flight at once when one is sent at every step of times ``t``: after a
    step's, those sent at steps ``s`` with ``t_s + longest > t + ARRIVAL_TOLERANCE`` (the buffer's
    own test, in its rounding), and the next step's."""
    first = np.searchsorted(t + longest, t + ARRIVAL_TOLERANCE, side="right")  # the oldest still in flight
    return int(np.max(np.arange(t.size) - first + 1, initial=0)) + 1


def simulate_compiled(
    path: LeaderPath,
    follower_initial: Any,
    controller: FormationController | ConsensusController,
    camera: BatchNoisyPoses,
    duration: float,
    rate: float,
    robot: TurtleBot3Params | None = None,
    wheel_time_constant: Any = None,
    leader_initial: Any = None,
    parents: Any = None,
    references: Callable[[float], np.ndarray] | None = None,
    slip: Callable[[float], np.ndarray] | None = None,
    inputs: ControlInputs | None = None,
) -> dict[str, np.ndarray]:
    """:func:`snpd.sim.loop.simulate` with ``record="metrics"``, compiled; same arguments, same output
    (series with time first, then the run axis; views of run-major arrays). The controller is the
    leader-follower one or the consensus one (its graph one for all runs or one per run; its
    followers all follow robot 0, ``parents`` all 0; its links' delays and losses, if any, one for all
    runs or one per run, their loss draws keyed by the camera's keys as :func:`~snpd.experiments.build.links_of`
    makes them). ``inputs``: :func:`~snpd.sim.loop.control_inputs` of these arguments, made before
    (the chunks of a sweep's group share them), read and not changed; by default made here."""
    if not isinstance(controller, (FormationController, ConsensusController)):
        raise ParameterError("controller.kind", getattr(controller, "kind", type(controller).__name__),
                             "the compiled engine runs the leader-follower and the consensus controllers only: "
                             "run this on the numpy engine")
    if controller.params.leader_velocity != "commanded":
        raise ValueError("the compiled simulator supports the commanded leader velocity only")
    if not isinstance(camera, BatchNoisyPoses):
        raise ValueError("the compiled simulator needs the model camera (BatchNoisyPoses)")
    robot = robot or TurtleBot3Params()
    fol0 = np.ascontiguousarray(np.asarray(follower_initial, dtype=float))
    B, F = fol0.shape[:2]
    if camera.keys.shape[0] != B:
        raise ValueError(f"camera has {camera.keys.shape[0]} runs, the followers {B}")
    par = np.zeros(F, dtype=np.int64) if parents is None else np.asarray(parents, dtype=np.int64)
    links = _links(controller, B, F, par)
    tau = np.broadcast_to(np.asarray(robot.wheel_time_constant if wheel_time_constant is None else wheel_time_constant,
                                     dtype=float), (B,))
    taus, leader_of_run = np.unique(tau, return_inverse=True)
    lead0 = np.asarray(path.initial_pose if leader_initial is None else leader_initial, dtype=float)
    if inputs is None:
        inputs = control_inputs(path, duration, rate, F, controller.reference, references, slip)
    n_steps = inputs.t.shape[0]
    net = _network(controller, camera, np.ascontiguousarray(inputs.t, dtype=float), B, F)
    slips = np.zeros((n_steps, F + 1, 2)) if inputs.slip is None else inputs.slip
    robot.check_robots(F + 1)
    real = np.column_stack([np.broadcast_to(g, F + 1) for g in robot.real_geometry(slice(None))])  # (robot, 3)
    consts = Robot(inputs.dt / robot.substeps, robot.substeps, robot.wheel_radius, robot.wheel_separation,
                   robot.command_resolution, robot.v_max, robot.w_max, robot.truncate, robot.wheel_units, real)
    lags = np.ascontiguousarray(np.stack(lag_factors(taus, consts.h), axis=-1))  # per distinct wheel lag
    track, leader_cs = _leader_tracks(lead0, inputs.path_cmd, slips, lags, consts)
    refs = np.ascontiguousarray(np.broadcast_to(inputs.references, (n_steps, F, 2)))
    steps = Steps(inputs.path_cmd, refs, slips, track, leader_cs)
    limits = controller.params.limits
    control = Control(par, controller.params.d, limits.v_max, limits.w_max)
    runs = Runs(fol0, lags[leader_of_run], leader_of_run.astype(np.int64), _neuron_table(controller.neuron_x, B, F),
                _neuron_table(controller.neuron_y, B, F))
    cam = Camera(camera.keys, np.ascontiguousarray(camera.sigmas(F + 1)), camera.latency, camera.jitter, camera.drop_probability)
    out = Metrics(np.zeros((B, n_steps), dtype=bool), np.zeros((B, n_steps, F), dtype=bool), np.empty((B, n_steps, F)),
                  np.empty((B, n_steps)), np.empty((2, B, F, 2)), np.empty((2, B, F, 2)))
    # threads take runs in pieces as they free up (a shared machine); a batch smaller than a piece
    # per thread is split evenly (277 runs: 139 and 138, not 256 and 21)
    piece = max(1, min(KERNEL_PIECE, -(-B // numba.get_num_threads())))
    with numba.parallel_chunksize(piece):
        if links is None:
            _kernel(steps, consts, control, runs, cam, out)
        elif net is None:
            _consensus_kernel(steps, consts, control, runs, cam, links, out)
        else:
            _linked_kernel(steps, consts, control, runs, cam, links, net, out)
    return {"t": inputs.t, "valid": out.valid.T, "saturated": out.saturated.transpose(1, 0, 2),
            "error_norm": out.error_norm.transpose(1, 0, 2), "min_distance": out.min_distance.T,
            "weights_final": out.weights_final, "weights_max": out.weights_max}


@_cached_jit()
def _metrics_kernel(err, sat, valid, in_last, converged_error, failure_error, win, share, out_f, out_i):
    """:func:`snpd.experiments.metrics.follower_metrics_many`'s numbers of every run (rows of ``err``,
    ``sat``, ``valid``: (run, time); ``valid`` with no columns: none given), on one thread: a
    chunk's metrics take milliseconds, and a parallel loop took five times as long (measured on the
    shared machine). Each reduction takes the elements in the order numpy's does there: the sums of
    squares sequentially (a cumulative sum), the rest are counts, extremes and comparisons (exact in
    any order). ``out_f``: rms all, rms last, max last, final, saturated share all and last;
    ``out_i``: finite frames all and last, the failure's frame and its reason (-1 none)."""
    n = err.shape[1]
    n_in_last = 0
    for k in range(n):
        n_in_last += in_last[k]
    for b in range(err.shape[0]):
        n_all = n_last = sat_all = sat_last = 0
        sum_all = sum_last = 0.0
        max_last, final = -np.inf, 0.0
        k0 = -1  # the first frame under converged_error
        first = -1  # the first bad frame after it
        lost_at = -1  # the first frame more than a window after the last valid one
        any_valid = False
        last_valid = -1
        windowed = 0  # saturated frames in the trailing window (its frames so far at the start)
        for k in range(n):
            x = err[b, k]
            s = sat[b, k]
            ok = np.isfinite(x)
            e = x if ok else 0.0
            sum_all += e * e
            n_all += ok
            sat_all += s
            if ok:
                final = e
            if in_last[k]:
                sum_last += e * e
                n_last += ok
                sat_last += s
                if ok and e > max_last:
                    max_last = e
            windowed += s
            if k >= win:
                windowed -= sat[b, k - win]
            if k0 < 0 and x < converged_error:
                k0 = k
            if k0 >= 0 and first < 0 and (x > failure_error or (k - win + 1 >= k0 and windowed / win > share)):
                first = k
            if valid.shape[1]:
                if valid[b, k]:
                    any_valid = True
                    last_valid = k
                elif lost_at < 0 and k - last_valid > win:
                    lost_at = k
        out_f[b, 0] = np.sqrt(sum_all / max(n_all, 1))
        out_f[b, 1] = np.sqrt(sum_last / max(n_last, 1))
        out_f[b, 2] = max_last
        out_f[b, 3] = final
        out_f[b, 4] = sat_all / n
        out_f[b, 5] = sat_last / n_in_last
        out_i[b, 0] = n_all
        out_i[b, 1] = n_last
        # the earliest event (snpd.experiments.metrics.failures): error, loss of measurements, or never converged
        lost = lost_at >= 0
        by_error = first >= 0 and not (lost and lost_at < first)
        if by_error:
            out_i[b, 2], out_i[b, 3] = first, 0 if err[b, first] > failure_error else 1
        elif lost or (valid.shape[1] and not any_valid):
            out_i[b, 2], out_i[b, 3] = lost_at if lost else n - 1, 3
        elif k0 < 0:
            out_i[b, 2], out_i[b, 3] = n - 1, 2
        else:
            out_i[b, 2], out_i[b, 3] = n - 1, -1


def follower_metric_arrays(err: np.ndarray, sat: np.ndarray, valid: np.ndarray | None, in_last: np.ndarray,
                           converged_error: float, failure_error: float, win: int,
                           share: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_metrics_kernel` of rows (run, time) of any layout (the batch's views stay views)."""
    B = err.shape[0]
    out_f, out_i = np.empty((B, 6)), np.empty((B, 4), dtype=np.int64)
    v = np.zeros((B, 0), dtype=bool) if valid is None else valid
    _metrics_kernel(err, sat, v, np.ascontiguousarray(in_last, dtype=bool), float(converged_error),
                    float(failure_error), int(win), float(share), out_f, out_i)
    return out_f, out_i
