"""The rendered camera in the loop: render -> detect -> localize, with latency and dropped frames.

:class:`RenderedCamera` has the interface of :class:`snpd.sim.measurement.NoisyPoses`: each
control step renders the frame exposed now (:class:`~snpd.sim.render.scene.OverheadRenderer`),
finds the tags with the same :class:`snpd.vision.TagDetector` (or
:class:`~snpd.vision.track.TagTracker`) and :class:`snpd.vision.Localizer` a real camera uses, and
returns the measurement of the frame exposed ``latency_frames`` earlier.

Build one with :func:`rendered_camera` and a :class:`RenderedCameraOptions`, or with
:func:`make_rendered_camera`, which takes the same settings as keywords (the scenario's ``render:``
keys among them).
"""

from __future__ import annotations

import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from snpd.checks import boolean, choice, fraction, integer, positive, wrap_angle
from snpd.errors import ParameterError
from snpd.sim.render.options import RenderOptions
from snpd.sim.render.scene import OverheadRenderer
from snpd.vision import Checks, Localizer, TagDetector, calibrate_world_from_camera, check_transform
from snpd.vision.track import TagTracker

__all__ = ["RenderedCamera", "RenderedCameraOptions", "rendered_camera", "make_rendered_camera"]


class RenderedCamera:
    """Camera-in-the-loop measurement with the :class:`snpd.sim.measurement.NoisyPoses` interface.

    ``detector`` is a :class:`TagDetector` (full-frame search on every frame) or a
    :class:`~snpd.vision.track.TagTracker` (regions of interest).
    ``frame(true_poses)`` renders the frame exposed now, detects and localizes it, and returns the
    measurement of the frame exposed ``latency_frames`` earlier as ``(poses (n, 3), valid)``; valid is
    False for frames not yet delivered, dropped frames (probability ``drop_probability``), and frames
    where any robot was not found. ``rng`` draws the drops and each frame's sensor noise.

    ``pipeline`` (with ``latency_frames >= 1``): the sensor model (its random draws are taken here, in
    order), detection and localization of a frame run on one worker thread while the caller goes on
    (the AprilTag library and OpenCV release the GIL), as a real camera pipeline does; the frame's
    measurement is waited for only when it is due, so the results are exactly those of the sequential
    camera (every frame is still rendered, detected and localized, in order, by the same objects).
    ``last_image`` and ``last_result`` wait for pending frames.
    """

    measures = "truth"  # renders the true poses

    def __init__(self, renderer: OverheadRenderer, localizer: Localizer, detector: TagDetector | TagTracker,
                 rng: np.random.Generator, rate: float = 30.0, latency_frames: int = 2,
                 drop_probability: float = 0.0, pipeline: bool = False) -> None:
        self.rate = positive("camera.rate", rate, "must be a finite number > 0 (Hz)")
        self.latency_frames = integer("camera.latency_frames", latency_frames, 0)
        self.drop_probability = fraction("camera.drop_probability", drop_probability)
        self.pipeline = boolean("render.pipeline", pipeline)
        self.renderer, self.localizer, self.detector, self.rng = renderer, localizer, detector, rng
        self._executor: ThreadPoolExecutor | None = None
        self._executor_pid = 0
        self.camera_info = renderer.camera.camera_info()
        self._queue: deque[Any] = deque()
        self.reset()

    def _drain(self) -> None:
        """Wait for every frame still being detected (in order)."""
        for item in self._queue:
            if isinstance(item, Future):
                item.result()

    @property
    def last_image(self) -> np.ndarray | None:
        """The newest rendered frame, uint8 (None before the first)."""
        self._drain()
        return self._last_image

    @property
    def last_result(self):
        """The :class:`~snpd.vision.LocateResult` of the newest rendered frame (None before the first)."""
        self._drain()
        return self._last_result

    def reset(self) -> None:
        self._drain()
        if hasattr(self.detector, "reset"):  # a TagTracker forgets its tracks
            self.detector.reset()
        self._queue = deque()
        self._prev: np.ndarray | None = None
        self._k = 0
        self.localizer.reset()
        self._last_image: np.ndarray | None = None
        self._last_result = None
        self.stats = {"frames": 0, "dropped": 0, "incomplete": 0}

    def _measure(self, clean: np.ndarray, draws: tuple[float, np.ndarray | None], t: float) -> tuple[np.ndarray, np.bool_]:
        img = self.renderer.sensor.apply(clean, draws)
        self._last_image = img
        res = self.localizer.locate(self.detector.detect(img), t=t)
        self._last_result = res
        ok = res.all_found
        if not ok:
            self.stats["incomplete"] += 1
        return res.poses, np.bool_(ok)

    def frame(self, true_poses: Any) -> tuple[np.ndarray, np.ndarray]:
        true_poses = np.asarray(true_poses, dtype=float)
        n = len(self.renderer.robots)
        if true_poses.shape != (n, 3):
            raise ParameterError("true_poses", true_poses.shape, f"must have shape ({n}, 3)")
        vel = None
        if self._prev is not None:
            d = true_poses - self._prev
            d[:, 2] = wrap_angle(d[:, 2])
            vel = d * self.rate
        self._prev = true_poses.copy()
        t = self._k / self.rate
        self._k += 1
        self.stats["frames"] += 1
        if self.rng.random() < self.drop_probability:
            self.stats["dropped"] += 1
            self._queue.append((np.full((n, 3), np.nan), np.bool_(False)))
        else:
            piped = self.pipeline and self.latency_frames > 0
            clean = self.renderer.render_clean(true_poses, vel, copy=piped)
            draws = self.renderer.sensor.draws(self.rng)  # on this thread: the same random stream as sequentially
            if piped:
                if self._executor is None or self._executor_pid != os.getpid():  # none yet, or a forked copy
                    self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="snpd-camera")
                    self._executor_pid = os.getpid()
                self._queue.append(self._executor.submit(self._measure, clean, draws, t))
            else:
                self._queue.append(self._measure(clean, draws, t))
        if len(self._queue) <= self.latency_frames:
            return np.full((n, 3), np.nan), np.bool_(False)
        item = self._queue.popleft()
        return item.result() if isinstance(item, Future) else item


@dataclass(frozen=True)
class RenderedCameraOptions:
    """The rendered camera's settings.

    * ``render``: what is rendered and how (:class:`~snpd.sim.render.options.RenderOptions`; its own
      default hangs the camera 2.0 m above (0, 0) -- a scenario's is 3.0 m above (0, 0.75), see
      :mod:`snpd.experiments.scenario`).
    * ``rate`` (Hz), ``latency_frames``, ``drop_probability``: as :class:`RenderedCamera`; defaults 30 Hz
      (a common USB camera rate, as :class:`~snpd.sim.measurement.MeasurementParams`), 2 frames and
      no drops. A scenario passes its own: ``camera.rate``, ``camera.latency_frames`` (3) and
      ``render.frame_loss`` (1 %).
    * ``world_from_camera``: ``"calibrate"`` (default: estimated from ``calibration_frames`` rendered
      frames, default 30 = 1 s at 30 Hz, of the empty floor with its reference tag, as ``snpd
      calibrate`` does on a real camera), ``"true"`` (the renderer's exact pose), or a 4x4 matrix.
    * ``detector``: :class:`~snpd.vision.TagDetector` keyword arguments (default: its own defaults);
      ``checks``: the localizer's :class:`~snpd.vision.Checks` (None: its defaults).
    * ``tracking`` (default True): detect the robots' tags in regions of interest predicted from the
      previous frame (:class:`~snpd.vision.track.TagTracker`: the same detections as a full-frame
      search, several times faster); False searches every full frame.
    * ``pipeline`` (default False): sensor model, detection and localization on a worker thread
      (identical results, see :class:`RenderedCamera`); off because on the shared 2-core machine it
      was not faster (docs/benchmarks_twin.md).
    """

    render: RenderOptions = field(default_factory=RenderOptions)
    rate: float = 30.0
    latency_frames: int = 2
    drop_probability: float = 0.0
    world_from_camera: Any = "calibrate"
    calibration_frames: int = 30
    detector: Mapping[str, Any] = field(default_factory=dict)
    checks: Checks | None = None
    tracking: bool = True
    pipeline: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.render, RenderOptions):
            raise ParameterError("render", self.render, "must be a RenderOptions")
        positive("camera.rate", self.rate, "must be a finite number > 0 (Hz)")
        integer("camera.latency_frames", self.latency_frames, 0)
        fraction("camera.drop_probability", self.drop_probability)
        if isinstance(self.world_from_camera, str):
            choice("render.world_from_camera", self.world_from_camera, ("calibrate", "true"))
            if self.world_from_camera == "calibrate" and self.render.reference_tag is None:
                raise ParameterError("render.world_from_camera", "calibrate", "needs a reference tag in the render options")
        else:  # checked here, kept as given: the localizer takes it as it is
            check_transform("render.world_from_camera", self.world_from_camera)
        integer("render.calibration_frames", self.calibration_frames, 1)
        if not isinstance(self.detector, Mapping):
            raise ParameterError("render.detector", self.detector, "must be a mapping of TagDetector arguments")
        boolean("render.tracking", self.tracking)
        boolean("render.pipeline", self.pipeline)


def _world_from_camera(options: RenderedCameraOptions, renderer: OverheadRenderer, detector: TagDetector,
                       rng: np.random.Generator) -> np.ndarray:
    if options.world_from_camera == "true":
        return renderer.world_from_camera
    if options.world_from_camera == "calibrate":
        rid, rsize, rpose = options.render.reference_tag
        frames = [detector.detect(renderer.render(None, None, rng)) for _ in range(options.calibration_frames)]
        return calibrate_world_from_camera(frames, renderer.camera, rid, rsize, rpose).world_from_camera
    return options.world_from_camera


def rendered_camera(n_robots: int, rng: np.random.Generator,
                    options: RenderedCameraOptions | None = None) -> RenderedCamera:
    """The rendered overhead camera for ``n_robots`` robots; ``rng`` draws the floor, the noise bank,
    the calibration frames' noise, and then each frame's drop and noise."""
    o = options if options is not None else RenderedCameraOptions()
    if not isinstance(o, RenderedCameraOptions):
        raise ParameterError("options", o, "must be a RenderedCameraOptions")
    renderer = OverheadRenderer(n_robots, o.render, rng)
    det = TagDetector(**o.detector)
    wTc = _world_from_camera(o, renderer, det, rng)
    loc = Localizer(renderer.camera, wTc, renderer.robots, o.checks)
    finder = TagTracker(det, tag_ids=[r.tag_id for r in renderer.robots]) if o.tracking else det
    return RenderedCamera(renderer, loc, finder, rng, o.rate, o.latency_frames, o.drop_probability, o.pipeline)


def make_rendered_camera(n_robots: int, rng: np.random.Generator, rate: float = 30.0, latency_frames: int = 2,
                         drop_probability: float = 0.0, *, center: Sequence[float] | None = None,
                         camera_height: float | None = None, **options: Any) -> RenderedCamera:
    """:func:`rendered_camera` with the settings as keywords: those of :class:`RenderedCameraOptions`
    (unknown keywords raise ``TypeError``), and ``center`` and ``camera_height``, which hang the
    camera of ``render`` (default :class:`RenderOptions`: 2.0 m above (0, 0)) over another floor
    point, its reference tag moved with it, and at another height
    (:meth:`RenderOptions.over`)."""
    render = options.pop("render", None)
    render = render if render is not None else RenderOptions()
    if center is not None or camera_height is not None:
        if not isinstance(render, RenderOptions):
            raise ParameterError("render", render, "must be a RenderOptions")
        render = render.over(center, camera_height)
    o = RenderedCameraOptions(render=render, rate=rate, latency_frames=latency_frames, drop_probability=drop_probability, **options)
    return rendered_camera(n_robots, rng, o)
