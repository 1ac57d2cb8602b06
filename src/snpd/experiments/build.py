"""Building a run from a :class:`~snpd.experiments.scenario.Scenario`, once for every caller: the
leader path, the robots' start poses, who follows whom, the references and wheel slip over time, the
camera and its random stream, and the controller (:func:`build_run`; :func:`wire` without the camera
and controller). Single runs, lockstep batches, ``snpd compare`` and the ROS twin all build here.

The Scenario's path, render, formation, formation_switches, disturbances and consensus fields are
read only by the helpers at the top (:func:`slip_schedule` to :func:`render_options`, and
:func:`links_of`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Sequence

import numpy as np

from snpd.control.consensus import ConsensusController
from snpd.control.formation import FormationController, NeuronParams, world_pose
from snpd.control.graphs import ConsensusSpec, Graph
from snpd.control.links import LinkBuffer
from snpd.control.neuron import SNPD
from snpd.control.shapes import Formation, ReferenceSchedule, formation_from_spec
from snpd.errors import ParameterError
from snpd.sim.link_draws import link_uniforms
from snpd.sim.loop import ControlInputs, Progress, control_inputs, run_formation, simulate
from snpd.sim.measurement import BatchNoisyPoses, NodeOdometryPoses, NoisyPoses, OdometryPoses
from snpd.sim.noise import seed_key
from snpd.sim.paths import LeaderPath, make_path

if TYPE_CHECKING:
    from snpd.experiments.scenario import Disturbance, Scenario
    from snpd.sim.render import RenderOptions

__all__ = [
    "Run", "Wiring", "build_run", "wire", "run_scenario", "per_run_neurons",
    "formation_of", "places_of", "graph_of", "links_of", "schedule_of", "follower_starts", "slip_schedule", "path_of", "render_options", "rendered_camera",
    "part_of",
]


def slip_schedule(disturbances: Sequence[Disturbance], n_robots: int):
    """``slip(t) -> (n_robots, 2)`` from the scenario's :class:`~snpd.experiments.scenario.Disturbance`
    s (the slip of each robot's left and right wheel; overlapping slips of a wheel: the largest).
    None without any."""
    events = [(d.robot, {"left": [0], "right": [1], "both": [0, 1]}[d.wheel], d.start, d.start + d.duration, d.slip)
              for d in disturbances]
    if not events:
        return None

    def slip(t: float) -> np.ndarray:
        out = np.zeros((n_robots, 2))
        for robot, cols, t0, t1, amount in events:
            if t0 <= t < t1:
                out[robot, cols] = np.maximum(out[robot, cols], amount)
        return out

    return slip


def formation_of(s: Scenario) -> Formation:
    """Who follows whom and at which reference (the paper's single follower by default). Under
    ``controller.kind: consensus``: every follower at its place in the lead robot's frame, all
    "following" the lead robot (:func:`places_of`)."""
    form = _formation_as_given(s)
    return places_of(form) if s.controller.kind == "consensus" else form


def places_of(form: Formation) -> Formation:
    """The formation's places ``delta_i`` in the lead robot's frame as a formation whose followers
    all follow the lead robot: what the consensus controller takes (a chain gives its places only)."""
    return Formation((0,) * form.n, tuple((float(x), float(y)) for x, y in form.positions()))


def graph_of(s: Scenario, form: Formation | None = None) -> Graph | None:
    """The consensus controller's communication graph of the scenario (None: the leader-follower controller)."""
    if s.controller.kind != "consensus":
        return None
    form = form or formation_of(s)
    return (s.consensus or ConsensusSpec()).build(form.n, "formation.followers" if s.formation is not None else "controller.reference")


def links_of(scenarios: Sequence[Scenario], graph: Graph | None) -> LinkBuffer | None:
    """The consensus links' delays and losses of a group's runs (one ``(N, N)`` matrix each, stacked
    ``(B, N, N)``) over the group's ``graph``; None without a graph or when every delay and loss is
    zero (no buffer, nothing drawn: the results of the controller without links, bit for bit).
    Each run's loss draws are keyed by the first number of ``numpy.random.default_rng(seed)``: the
    model camera's key, drawn from a generator of its own so that no camera's stream moves."""
    if graph is None or not any(s.consensus.lossy_links() for s in scenarios):
        return None
    delay = np.stack([s.consensus.link_matrix("link_delay", graph) for s in scenarios])
    loss = np.stack([s.consensus.link_matrix("link_loss", graph) for s in scenarios])
    keys = np.array([seed_key(s.seed) for s in scenarios], dtype=np.uint64)
    return LinkBuffer(delay, loss, lambda m: link_uniforms(keys, m))


def _formation_as_given(s: Scenario) -> Formation:
    if s.formation is not None:
        return formation_from_spec(s.formation)
    # without a formation: every follower follows the lead robot; the follower count is the number
    # of references or of start poses, a single one of either being shared by all
    refs = np.atleast_2d(np.asarray(s.controller.reference, dtype=float))
    n = max(len(refs), len(np.atleast_2d(np.asarray(s.follower_initial, dtype=float))))
    refs = np.broadcast_to(refs, (n, 2))
    return Formation((0,) * n, tuple(tuple(float(v) for v in r) for r in refs))


def schedule_of(s: Scenario, form: Formation | None = None) -> ReferenceSchedule:
    form = form or formation_of(s)
    to = places_of if s.controller.kind == "consensus" else (lambda f: f)
    switches = [(sw.time, to(formation_from_spec(sw.formation, form.n)), sw.blend) for sw in s.formation_switches]
    return ReferenceSchedule(form, switches)


def follower_starts(s: Scenario, form: Formation | None = None) -> np.ndarray:
    """Start poses ``(n_followers, 3)`` in the lead robot's start frame."""
    form = form or formation_of(s)
    fi = np.atleast_2d(np.asarray(s.follower_initial, dtype=float))
    if s.formation is None or fi.shape[0] > 1:
        return np.broadcast_to(fi, (form.n, 3)).copy()
    place = form.positions() - [s.controller.d, 0.0] + np.asarray(s.initial_offset, dtype=float)
    return np.column_stack([place, np.zeros(form.n)])


def path_of(s: Scenario, base_dir: str | Path | None = None) -> LeaderPath:
    """The lead robot's path (a file path in ``s.path`` is relative to ``base_dir``)."""
    return make_path(s.path, base_dir)


def render_options(s: Scenario) -> tuple[dict[str, Any], float]:
    """``(keywords of snpd.sim.render.make_rendered_camera, frame loss)`` of the rendered camera."""
    r = s.render
    return dict(center=r.center, camera_height=r.camera_height, detector=r.detector.kwargs(), checks=r.checks,
                world_from_camera=r.world_from_camera, calibration_frames=r.calibration_frames), r.frame_loss


def _make_camera(s: Scenario, n_robots: int, rng: np.random.Generator):
    """The camera of one run: the noise model, wheel odometry, or rendered frames through the
    AprilTag pipeline."""
    if s.camera_kind == "model":
        return NoisyPoses(s.camera, rng)
    if s.camera_kind == "odometry":
        if s.odometry.model == "turtlebot3_node":
            return NodeOdometryPoses(s.odometry, s.robot)
        return OdometryPoses(latency_frames=s.odometry.latency_frames)
    return rendered_camera(s, n_robots, rng)


def rendered_camera(s: Scenario, n_robots: int, rng: np.random.Generator, render: RenderOptions | None = None):
    """The rendered camera of scenario ``s`` (frames through the AprilTag pipeline), hung and checked
    as ``s.render`` says, with the renderer's options ``render`` (default ``RenderOptions()``: the
    scenario has no key for the sensor's)."""
    try:
        from snpd.sim.render import make_rendered_camera
    except ImportError as exc:  # the optional vision dependencies
        raise ParameterError("camera_kind", "render", f"needs the vision extra (pip install 'snpd[vision]'): {exc}") from exc
    from snpd.experiments.camera_frames import observed  # frames kept for a recording (--rerun), else as made

    opts, loss = render_options(s)
    return observed(make_rendered_camera(
        n_robots, rng, rate=s.camera.rate, latency_frames=s.camera.latency_frames, drop_probability=loss,
        render=render, **opts,
    ))


def per_run_neurons(scenarios: Sequence[Scenario]) -> tuple[SNPD, SNPD]:
    """The x and y SNPD of a batch: every parameter an array ``(B, 1)``, one value per run,
    broadcast over its followers."""
    def one(params: Sequence[NeuronParams]) -> SNPD:
        # each distinct parameter object once (a sweep point's seeds share theirs), then one row per run
        distinct = {id(p): p for p in params}
        place = {key: i for i, key in enumerate(distinct)}
        rows = np.array([place[id(p)] for p in params])

        def col(name: str) -> np.ndarray:
            return np.array([getattr(p, name) for p in distinct.values()], dtype=float)[rows][:, None]

        return SNPD(R=col("R"), eta=col("eta"), lam=col("lam"), P0=col("P0"), Q=col("Q"), w0=col("w0"))

    return one([s.controller.neuron_x for s in scenarios]), one([s.controller.neuron_y for s in scenarios])


@dataclass(frozen=True, eq=False)
class Wiring:
    """What scenarios decide before a run starts, without any randomness: the lead robot's path and
    start, each follower's world start pose, who follows whom, the references and the wheel slip
    over time, and the wheel lags. For ``B`` runs of one group (a single run: ``B = 1``)."""

    path: LeaderPath
    formation: Formation
    schedule: ReferenceSchedule
    slip: Callable[[float], np.ndarray] | None  # (n_robots, 2) per time; None: no slip
    leader_start: np.ndarray  # (3,) world pose, shared by the group (its path's start)
    follower_starts: np.ndarray  # (B, n_followers, 3) world poses
    wheel_time_constant: np.ndarray | None  # (B,) per run; None: the robot parameters' (a single run)

    @property
    def initial_poses(self) -> np.ndarray:
        """World start poses ``(B, 1 + n_followers, 3)``, the lead robot first."""
        lead = np.broadcast_to(self.leader_start, (self.follower_starts.shape[0], 1, 3))
        return np.concatenate([lead, self.follower_starts], axis=1)


def wire(scenarios: Scenario | Sequence[Scenario], base_dir: str | Path | None = None) -> Wiring:
    """The :class:`Wiring` of one scenario, or of scenarios of one group
    (:func:`snpd.experiments.batch.group_key`: the first one's path, formation, switches and
    disturbances stand for all; start poses and wheel lags are each run's own)."""
    group, single = _group(scenarios)
    s0 = group[0]
    path = path_of(s0, base_dir)
    form = formation_of(s0)
    lead = np.asarray(path.initial_pose, dtype=float)
    # (B, n_followers, 3), leader's start frame: once per distinct start (a sweep point's seeds share
    # theirs as objects; the formation and offset distance are the group's)
    starts: dict[tuple[int, int], np.ndarray] = {}
    for s in group:
        key = (id(s.follower_initial), id(s.initial_offset))
        if key not in starts:
            starts[key] = follower_starts(s, form)
    rel = np.stack([starts[(id(s.follower_initial), id(s.initial_offset))] for s in group])
    tau = None if single else np.array([s.robot.wheel_time_constant for s in group])
    return Wiring(path, form, schedule_of(s0, form), slip_schedule(s0.disturbances, form.n + 1),
                  lead, world_pose(lead, rel), tau)


def _group(scenarios: Scenario | Sequence[Scenario]) -> tuple[list[Scenario], bool]:
    """``(the scenarios as a list, whether a single Scenario was given)``."""
    from snpd.experiments.scenario import Scenario  # scenario imports this module

    single = isinstance(scenarios, Scenario)
    group = [scenarios] if single else list(scenarios)
    if not group:
        raise ParameterError("scenarios", len(group), "need at least one scenario")
    return group, single


Neurons = Callable[[], tuple[Any, Any]] | tuple[Any, Any]


@dataclass(frozen=True, eq=False)
class Run:
    """A run, or a lockstep batch of runs, ready to simulate: its :class:`Wiring`, camera and
    controller. The camera and the controller hold the run's state (random streams, weights): a
    ``Run`` simulates once."""

    wiring: Wiring
    camera: Any  # one run's camera, or a BatchNoisyPoses
    controller: FormationController | ConsensusController
    scenario: Scenario  # the (first) scenario: duration, rates, robot
    single: bool  # built from one Scenario: series without a run axis

    def simulate(self, record: str = "full", engine: str = "numpy", progress: Progress | None = None,
                 inputs: ControlInputs | None = None) -> dict[str, np.ndarray]:
        """The time series of :func:`snpd.sim.loop.run_formation` (a single run) or, for a batch,
        of :func:`snpd.sim.loop.simulate` with ``record`` (axes time, run, ...) or of
        :func:`snpd.sim.compiled.simulate_compiled` (``engine="compiled"``: metrics only, no
        ``progress``: the kernel does not call back; ``inputs``: this run's :meth:`inputs`, made
        before, else made there)."""
        w, s = self.wiring, self.scenario
        args = (w.path, w.follower_starts[0] if self.single else w.follower_starts, self.controller, self.camera,
                s.duration, s.camera.rate, s.robot)
        shared = dict(leader_initial=w.leader_start, parents=w.formation.parents, references=w.schedule.at, slip=w.slip)
        if self.single:
            if record != "full":
                raise ParameterError("record", record, "a single run records every series ('full')")
            if engine != "numpy":
                raise ParameterError("engine", engine, "a single run runs on numpy")
            return run_formation(*args, **shared, progress=progress)
        if engine == "compiled":
            from snpd.sim.compiled import simulate_compiled  # numba is an optional extra

            return simulate_compiled(*args, wheel_time_constant=w.wheel_time_constant, **shared, inputs=inputs)
        if engine != "numpy":
            raise ParameterError("engine", engine, "must be 'numpy' or 'compiled'")
        return simulate(*args, wheel_time_constant=w.wheel_time_constant, record=record, **shared, progress=progress)

    def inputs(self) -> ControlInputs:
        """What every run is given at each control step (:func:`snpd.sim.loop.control_inputs`)."""
        w, s = self.wiring, self.scenario
        return control_inputs(w.path, s.duration, s.camera.rate, w.follower_starts.shape[-2], self.controller.reference,
                              w.schedule.at, w.slip)


def build_run(scenarios: Scenario | Sequence[Scenario], base_dir: str | Path | None = None,
              neurons: Neurons | None = None) -> Run:
    """The :class:`Run` of one scenario, or the lockstep batch of scenarios of one group (see
    :func:`wire`; a batch needs the model camera).

    Each run's camera draws from ``numpy.random.default_rng(seed)`` of its scenario. ``neurons`` is
    the x and y neuron pair (an SNPD or a baseline with its interface, shared by a batch's runs and
    used as given, state and all), or a callable returning a fresh one; by default each scenario's
    SNPD (a batch's with per-run parameter arrays, :func:`per_run_neurons`)."""
    group, single = _group(scenarios)
    s0 = group[0]
    wiring = wire(scenarios, base_dir)
    if single:
        camera = _make_camera(s0, 1 + wiring.formation.n, np.random.default_rng(s0.seed))
    elif s0.camera_kind != "model":
        raise ParameterError("camera_kind", s0.camera_kind, "lockstep batches need the model camera")
    else:
        camera = BatchNoisyPoses([s.camera for s in group], seeds=[s.seed for s in group])
    if callable(neurons):
        neurons = neurons()
    if neurons is None and not single:
        neurons = per_run_neurons(group)
    nx, ny = neurons if neurons is not None else (None, None)
    graph = graph_of(s0, wiring.formation)
    if graph is None:
        controller = FormationController(s0.controller, nx, ny)
    else:
        controller = ConsensusController(graph, s0.controller, nx, ny, links_of(group, graph))
    return Run(wiring, camera, controller, s0, single)


def run_scenario(s: Scenario, base_dir: str | Path | None = None, neurons: Neurons | None = None,
                 progress: Progress | None = None) -> dict[str, np.ndarray]:
    """Simulate the scenario; return the time series of :func:`snpd.sim.loop.run_formation`.

    ``neurons`` replace the scenario's SNPD (see :func:`build_run`); ``progress(done, total)`` is
    called with the control steps done."""
    return build_run(s, base_dir, neurons).simulate(progress=progress)


def part_of(progress: Progress | None, i: int, parts: int) -> Progress | None:
    """The ``progress`` of part ``i`` (from 0) of ``parts`` equal parts of some work (runs of one
    duration and rate, one after another), reported as the whole's; None without a ``progress``."""
    if progress is None:
        return None
    return lambda done, total: progress(i * total + done, parts * total)
