"""Measurement model of the overhead camera: pose noise, whole-frame latency, frame drops.

Defaults and their sources (all "chosen"; the paper gives none of them):

* ``rate`` 30 Hz: a common USB camera rate at 640x480, and the control rate (the controller runs
  on every camera frame).
* ``latency_frames`` 3 (100 ms at 30 Hz), the whole loop from exposure to the wheels: chosen from
  a latency budget. Glass-to-host latency of USB (UVC) cameras at 30 Hz is typically 50-100 ms
  (exposure, readout, transfer, decoding), about 2 frames; detection (about 7 ms), the Wi-Fi hop
  to the robot (5-20 ms) and the OpenCR firmware's 30 Hz motor update (17 ms on average) add about
  one frame more.
* ``noise_xy`` 1 mm and ``noise_theta`` 0.003 rad (0.17 deg) per robot, one standard deviation:
  chosen from the geometry of the paper's camera. At f = 623.7 px a 0.10 m tag seen from about
  2.5 m spans about 25 px; AprilTag corner noise of about 0.1 px on a real sensor gives about
  0.4 mm in position and, over the 25 px edge, about 0.004 rad in yaw. The rendered-camera pipeline
  of ``snpd.vision`` measures its own figures.
* ``drop_probability`` 0.01: chosen; an occasional missed detection or lost frame.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np

from snpd.errors import ParameterError

__all__ = ["CameraModelParams", "ModelCamera"]


@dataclass(frozen=True)
class CameraModelParams:
    rate: float = 30.0
    latency_frames: int = 3
    noise_xy: float | tuple[float, ...] = 0.001
    noise_theta: float | tuple[float, ...] = 0.003
    drop_probability: float = 0.01

    def __post_init__(self) -> None:
        if not (isinstance(self.rate, (int, float)) and np.isfinite(self.rate) and self.rate > 0):
            raise ParameterError("camera.rate", self.rate, "must be a finite number > 0 (Hz)")
        if not (isinstance(self.latency_frames, int) and not isinstance(self.latency_frames, bool) and self.latency_frames >= 0):
            raise ParameterError("camera.latency_frames", self.latency_frames, "must be an integer >= 0")
        for name in ("noise_xy", "noise_theta"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if not np.all(np.isfinite(arr)) or np.any(arr < 0):
                raise ParameterError(f"camera.{name}", getattr(self, name), "must be finite and >= 0 (standard deviation)")
        p = self.drop_probability
        if not (isinstance(p, (int, float)) and 0 <= p < 1):
            raise ParameterError("camera.drop_probability", p, "must be in [0, 1)")

    @property
    def period(self) -> float:
        return 1.0 / self.rate


class ModelCamera:
    """Turns true poses ``(..., n_robots, 3)`` into the measurement the controller gets this frame.

    ``frame(true_poses)`` is called once per camera frame with the poses at exposure time. It returns
    ``(poses, valid)``: the measurement exposed ``latency_frames`` frames ago with Gaussian noise, and
    whether that frame exists and was not dropped (``valid`` has the batch shape). Noise standard
    deviations may be given per robot.
    """

    def __init__(self, params: CameraModelParams, rng: np.random.Generator) -> None:
        self.params = params
        self.rng = rng
        self._queue: deque[tuple[np.ndarray, np.ndarray]] = deque()

    def reset(self) -> None:
        self._queue.clear()

    def frame(self, true_poses: Any) -> tuple[np.ndarray, np.ndarray]:
        p = self.params
        true_poses = np.asarray(true_poses, dtype=float)
        n_robots = true_poses.shape[-2]
        sigma = np.empty((n_robots, 3))
        sigma[:, 0] = sigma[:, 1] = np.broadcast_to(np.asarray(p.noise_xy, dtype=float), (n_robots,))
        sigma[:, 2] = np.broadcast_to(np.asarray(p.noise_theta, dtype=float), (n_robots,))
        noisy = true_poses + sigma * self.rng.standard_normal(true_poses.shape)
        noisy[..., 2] = np.mod(noisy[..., 2] + np.pi, 2.0 * np.pi) - np.pi
        batch = true_poses.shape[:-2]
        kept = self.rng.random(batch) >= p.drop_probability
        self._queue.append((noisy, kept))
        if len(self._queue) <= p.latency_frames:
            return np.full_like(noisy, np.nan), np.zeros(batch, dtype=bool)
        return self._queue.popleft()
