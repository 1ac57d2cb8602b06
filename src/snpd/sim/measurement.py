"""Measurement model of the overhead camera: pose noise, whole-frame latency and its jitter, frame drops.

Defaults and their sources (the paper gives none of them):

* ``rate`` 30 Hz: a common USB camera rate at 640x480, and the control rate (the controller runs
  on every camera frame).
* ``latency_frames`` 3 (100 ms at 30 Hz), the whole loop from exposure to the wheels: chosen from
  a latency budget. Glass-to-host latency of USB (UVC) cameras at 30 Hz is typically 50-100 ms
  (exposure, readout, transfer, decoding), about 2 frames; detection (about 7 ms), the Wi-Fi hop
  to the robot (5-20 ms) and the OpenCR firmware's 30 Hz motor update (17 ms on average) add about
  one frame more.
* ``noise_xy`` 0.7 mm and ``noise_theta`` 0.003 rad (0.17 deg) per robot, one standard deviation:
  measured on the rendered camera in the loop at the reproduction's placement (3.0 m above the
  circle, 0.10 m tags, robots driving; ``scripts/measure_twin_noise.py``, 50 s, 1482 frames):
  per-axis RMS position error 0.50-0.82 mm (std 0.45-0.74 mm plus a motion-blur bias of up to
  0.7 mm along the motion), yaw RMS 0.16-0.19 deg (std 0.16 deg, bias up to 0.1 deg), with the
  firmware-limited robots of :mod:`snpd.sim.turtlebot3` (the older twin robot gave 0.48-0.87 mm,
  0.16-0.19 deg). A real camera adds what the renderer does not model (rolling shutter, lighting,
  print quality); these are a lower bound: a cheap webcam's sensor in the same pipeline gives up to
  2.2 mm and 0.0057 rad (docs/camera_noise.md).
* ``drop_probability`` 0.01: frames lost in transport (chosen, 1 %); the rendered pipeline missed
  no detection beyond that in the same measurement (98.8 % of frames valid, the rest the 1 % loss
  and the first frames of latency).
* ``latency_jitter_frames`` 0 (chosen: none, so the published runs keep a fixed latency; issue 12's
  sensitivity study sweeps it). Frame ``j`` (exposed at step ``j``) arrives at step
  ``j + latency_frames + J_j``, ``J_j`` uniform in {0, ..., latency_jitter_frames}: the camera,
  detection, Wi-Fi and the firmware's loop each vary from frame to frame. At step ``k`` the
  controller gets the newest kept frame that has arrived (``j + latency_frames + J_j <= k``) and is
  newer than the one it used last; without one the step is invalid, as on a dropped frame (every
  robot keeps its command). The controller thus never goes back in time (snpd's ROS controller keeps
  the newest stamp), and of two frames arriving together it takes the newer. At most 100 frames
  (3.3 s at 30 Hz, 10 s at 10 Hz): real jitter is tens to hundreds of ms, and a larger value is a
  mistaken unit (ms for frames) that would also make every step scan that many frames.

  ``J_j`` is number ``2^63 + j`` of the run's stream (:func:`jitter_draw_index`): the noise and drop
  draws of frame ``k`` are numbers ``k * draws_per_frame + m``, which no run reaches 2^63 of, so the
  jitter draws are disjoint from them without a second key and change none of them; with a jitter
  of 0 none is drawn, and every output is that of a fixed latency, bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from snpd.checks import fraction, integer, number_array, positive, wrap
from snpd.elementwise import select
from snpd.errors import ParameterError
from snpd.sim.noise import key_from, normal, seed_key, uniform
from snpd.sim.odometry import OdometryParams, TurtleBot3NodeOdometry

__all__ = ["MeasurementParams", "NoisyPoses", "BatchNoisyPoses", "OdometryPoses", "NodeOdometryPoses", "draws_per_frame",
           "draw_index", "kept_frame", "jitter_draw_index", "frame_jitter", "deliverable", "MAX_JITTER_FRAMES"]

MAX_JITTER_FRAMES = 100  # why: the module docstring


@dataclass(frozen=True)
class MeasurementParams:
    rate: float = 30.0
    latency_frames: int = 3
    latency_jitter_frames: int = 0
    noise_xy: float | tuple[float, ...] = 0.0007
    noise_theta: float | tuple[float, ...] = 0.003
    drop_probability: float = 0.01

    def __post_init__(self) -> None:
        positive("camera.rate", self.rate, "must be a finite number > 0 (Hz)")
        integer("camera.latency_frames", self.latency_frames, 0)
        integer("camera.latency_jitter_frames", self.latency_jitter_frames, 0, maximum=MAX_JITTER_FRAMES)
        for name in ("noise_xy", "noise_theta"):
            number_array(f"camera.{name}", getattr(self, name), nonneg=True, reason="must be finite and >= 0 (standard deviation)")
        fraction("camera.drop_probability", self.drop_probability)

    @property
    def period(self) -> float:
        return 1.0 / self.rate


def draws_per_frame(n_robots: int) -> int:
    """Random numbers a frame uses: a normal for each robot's x, y and theta, then the drop draw."""
    return 3 * n_robots + 1


def draw_index(k: Any, per_frame: Any, m: Any) -> Any:
    """Stream index (:mod:`snpd.sim.noise`) of draw ``m`` of frame ``k``. All uint64."""
    return k * per_frame + m


def kept_frame(key: Any, k: Any, per_frame: Any, drop_probability: Any) -> Any:
    """Whether frame ``k`` survives transport (its last draw)."""
    return uniform(key, draw_index(k, per_frame, per_frame - np.uint64(1))) >= drop_probability


_JITTER_DRAWS = np.uint64(1 << 63)  # where the jitter draws start: beyond any frame's noise and drops


def jitter_draw_index(k: Any) -> Any:
    """Stream index of frame ``k``'s latency jitter draw (uint64): see the module docstring."""
    return _JITTER_DRAWS + k


def frame_jitter(key: Any, k: Any, jitter: Any) -> Any:
    """Frame ``k``'s extra latency ``J_k``, uniform in {0, ..., ``jitter``} frames (a float)."""
    n = np.floor(uniform(key, jitter_draw_index(k)) * (jitter + 1.0))
    return select(n > jitter, jitter * 1.0, n)  # u * (n + 1) can round up to n + 1


def deliverable(k: Any, j: Any, last: Any, kept: Any, arrival: Any) -> Any:
    """Whether the controller may take frame ``j`` at step ``k``: it was kept, it has arrived, and it
    is newer than frame ``last``, the one it used last (-1: none yet). Of the deliverable frames it
    takes the newest."""
    return (j > last) & kept & (arrival <= k)


class BatchNoisyPoses:
    """The measurement model for a batch of independent runs, each with its own parameters and
    random stream.

    ``frame(true_poses)`` is called once per camera frame with the true poses ``(B, n_robots, 3)``
    at exposure time. It returns ``(poses, valid)``: per run, the measurement with Gaussian noise of
    the frame delivered at this step (exposed ``latency_frames`` frames earlier, or as the module
    docstring says with a latency jitter), and whether a frame was delivered (``valid`` has shape
    ``(B,)``; ``delivered`` holds each run's frame number, -1 before the first). A run's noise, drops
    and jitter are counter-based random numbers (:mod:`snpd.sim.noise`) keyed by a number drawn from
    its own generator: frame ``k``'s draws are a function of the key and ``k`` alone, so a run's
    measurements do not depend on the batch it is in.
    """

    measures = "truth"  # the loop hands it the true poses at exposure

    def __init__(self, params: Sequence[MeasurementParams], rngs: Sequence[np.random.Generator] | None = None, *,
                 seeds: Sequence[int] | None = None) -> None:
        # each run's generator, or its seed (the key numpy.random.default_rng(seed) would give, noise.seed_key)
        if (rngs is None) == (seeds is None):
            raise ParameterError("rngs/seeds", None, "give exactly one: a generator per run, or a seed per run")
        name, given = ("rngs", rngs) if rngs is not None else ("seeds", seeds)
        if len(params) != len(given) or not params:
            raise ParameterError(name, len(given), f"need one per run ({len(params)} runs)")
        self.params = list(params)
        self.latency = np.array([p.latency_frames for p in params], dtype=np.int64)
        self.jitter = np.array([p.latency_jitter_frames for p in params], dtype=np.int64)
        self.drop_probability = np.array([p.drop_probability for p in params], dtype=float)
        self.keys = np.array([key_from(g) for g in rngs] if rngs is not None else [seed_key(s) for s in seeds],
                             dtype=np.uint64)
        self._size = int((self.latency + self.jitter).max()) + 1  # the frames that may still arrive
        self.delivered = np.full(len(params), -1, dtype=np.int64)
        self._window = int(self.jitter.max()) + 1  # frames a step looks at
        self._runs = np.arange(len(params))
        self._k = 0
        self._sigma: np.ndarray | None = None

    def sigmas(self, n_robots: int) -> np.ndarray:
        """Per-run noise standard deviations ``(B, n_robots, 3)``."""
        rows: dict[tuple[Any, Any], np.ndarray] = {}  # runs of a sweep share a few noise settings
        sigma = np.empty((len(self.params), n_robots, 3))
        for b, p in enumerate(self.params):
            key = (repr(p.noise_xy), repr(p.noise_theta))
            if key not in rows:
                row = rows[key] = np.empty((n_robots, 3))
                row[:, 0] = row[:, 1] = np.broadcast_to(np.asarray(p.noise_xy, dtype=float), (n_robots,))
                row[:, 2] = np.broadcast_to(np.asarray(p.noise_theta, dtype=float), (n_robots,))
            sigma[b] = rows[key]
        return sigma

    def frame(self, true_poses: Any) -> tuple[np.ndarray, np.ndarray]:
        true_poses = np.asarray(true_poses, dtype=float)
        B, n_robots = true_poses.shape[0], true_poses.shape[-2]
        k = self._k
        if self._sigma is None:
            self._sigma = self.sigmas(n_robots)
            self._noisy = np.full((self._size,) + true_poses.shape, np.nan)
            self._kept = np.zeros((self._size, len(self.params)), dtype=bool)
            self._arrival = np.zeros((self._size, len(self.params)), dtype=np.int64)
            self._per_frame = np.uint64(draws_per_frame(n_robots))
            self._draws = np.arange(3 * n_robots, dtype=np.uint64)  # a frame's normals
        per_frame = self._per_frame
        kk = np.full(1, k, dtype=np.uint64)  # arrays: numpy wraps them silently
        z = normal(self.keys[:, None], draw_index(kk, per_frame, self._draws)).reshape(B, n_robots, 3)
        noisy = true_poses + self._sigma * z
        noisy[..., 2] = wrap(noisy[..., 2])
        self._noisy[k % self._size] = noisy
        self._kept[k % self._size] = kept_frame(self.keys, kk, per_frame, self.drop_probability)
        arrival = k + self.latency
        if self._window > 1:  # no draw without jitter
            arrival = arrival + frame_jitter(self.keys, kk, self.jitter).astype(np.int64)
        self._arrival[k % self._size] = arrival
        slot, valid = self._deliver(k)
        meas = np.where(valid[:, None, None], self._noisy[slot, self._runs], np.nan)
        self._k += 1
        return meas, valid

    def _deliver(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Each run's slot of the newest :func:`deliverable` frame at step ``k``, and whether there is one.
        Older than ``latency_frames + latency_jitter_frames`` a frame has arrived before this step
        (and was delivered or passed over): the scan goes no further back."""
        valid = np.zeros(len(self.params), dtype=bool)
        slot = np.zeros(len(self.params), dtype=np.int64)
        for o in range(self._window):  # newest first
            j = k - self.latency - o
            s = j % self._size
            take = ~valid & (o <= self.jitter) & deliverable(
                k, j, self.delivered, self._kept[s, self._runs], self._arrival[s, self._runs])
            slot = np.where(take, s, slot)
            self.delivered = np.where(take, j, self.delivered)
            valid |= take
        return slot, valid


class NoisyPoses:
    """The measurement model for a single run: ``frame(true_poses (n_robots, 3))`` returns
    ``(poses (n_robots, 3), valid)``. The same code as a batch of one run."""

    measures = "truth"

    def __init__(self, params: MeasurementParams, rng: np.random.Generator) -> None:
        self.params = params
        self.batch = BatchNoisyPoses([params], [rng])

    def frame(self, true_poses: Any) -> tuple[np.ndarray, np.ndarray]:
        meas, valid = self.batch.frame(np.asarray(true_poses, dtype=float)[None])
        return meas[0], valid[0]


class OdometryPoses:
    """Poses from each robot's own wheel odometry (``/odom``), instead of the camera.

    The loop hands it the robots' encoder odometry; it delivers it ``latency_frames`` later
    (default 1: the odometry topic and the Wi-Fi hop), exactly, at the camera rate. Odometry does not
    see what the encoders cannot: a slipping wheel, a push, a stuck tyre.
    """

    measures = "odometry"  # the loop hands it the encoder odometry, not the true poses

    def __init__(self, latency_frames: int = 1) -> None:
        self.latency_frames = integer("odometry.latency_frames", latency_frames, 0)
        self._queue: list[np.ndarray] = []

    def frame(self, odom_poses: Any) -> tuple[np.ndarray, np.ndarray]:
        odom_poses = np.array(odom_poses, dtype=float)
        self._queue.append(odom_poses)
        if len(self._queue) <= self.latency_frames:
            return np.full_like(odom_poses, np.nan), np.zeros(odom_poses.shape[:-2], dtype=bool)
        return self._queue.pop(0), np.ones(odom_poses.shape[:-2], dtype=bool)


class NodeOdometryPoses(OdometryPoses):
    """Poses from each robot's ``/odom`` as turtlebot3_node publishes it (:mod:`snpd.sim.odometry`),
    aligned with the robots' world start poses, the last message before each camera frame delivered
    ``latency_frames`` frames later. The loop lets it :meth:`follow` the robots, whose encoders and
    heading it samples at the odometry rate between frames."""

    def __init__(self, params: OdometryParams, robot_params: Any) -> None:
        super().__init__(params.latency_frames)
        self._odometry = [TurtleBot3NodeOdometry(params, robot_params) for _ in range(2)]  # leader, followers
        self._robots: tuple[Any, Any] | None = None

    def follow(self, leader: Any, followers: Any, dt: float) -> None:
        self._robots, self._dt, self._started = (leader, followers), dt, False

    def follower_odometry(self) -> np.ndarray:
        """The followers' latest ``/odom`` in the world, as of the last frame (what the run records)."""
        return self._odometry[1].world()

    def frame(self, odom_poses: Any) -> tuple[np.ndarray, np.ndarray]:
        if self._robots is None:
            raise ParameterError("camera", "odometry", "turtlebot3_node odometry needs the loop to let it follow the robots")
        for odo, robot in zip(self._odometry, self._robots):
            if self._started:
                odo.advance(robot, self._dt)
            else:
                odo.start(robot)
        self._started = True
        lead, fol = (odo.world() for odo in self._odometry)
        return super().frame(np.concatenate([lead[..., None, :], fol], axis=-2))
