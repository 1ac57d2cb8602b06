"""The camera's sensor: exposure, read + shot noise and rounding to 8 bits.

A frame's digital numbers are ``DN = 255 g I + sqrt(read^2 + shot * 255 g I) z``, rounded and
saturated to uint8, for the intensities ``I`` >= 0 that the lens delivers, an exposure gain
``g = exp(exposure_jitter * n)`` (auto-exposure wobbling, ``n ~ N(0, 1)`` per frame) and a standard
normal field ``z`` (independent per pixel).

Drawing 307,200 normals per 640 x 480 frame costs more than everything else the twin does, so by
default they are drawn once: a bank of ``noise_bank`` frames' worth plus one, of which each frame
takes a contiguous window at a random offset. Every pixel's noise is still N(0, 1) and independent
of its neighbours, and successive frames are uncorrelated (tested). ``noise_bank=0`` draws fresh
normals for every frame.
"""

from __future__ import annotations

import cv2
import numpy as np

from snpd.checks import integer, nonnegative

__all__ = ["Sensor"]


class Sensor:
    """The sensor model of ``(height, width)`` frames; its parameters are those of
    :class:`~snpd.sim.render.options.RenderOptions` (where their defaults and sources are).

    ``rng`` draws the noise bank (not needed with ``noise_bank=0``)."""

    def __init__(self, shape: tuple[int, int], *, read_noise: float, shot_noise: float, exposure_jitter: float,
                 noise_bank: int, rng: np.random.Generator | None = None) -> None:
        h = integer("sensor.shape[0]", shape[0], 1)
        w = integer("sensor.shape[1]", shape[1], 1)
        self.shape = (h, w)
        self.read_noise = nonnegative("render.read_noise", read_noise)
        self.shot_noise = nonnegative("render.shot_noise", shot_noise)
        self.exposure_jitter = nonnegative("render.exposure_jitter", exposure_jitter)
        bank = integer("render.noise_bank", noise_bank, 0, "must be an integer >= 0 (0: fresh noise every frame)")
        self.bank: np.ndarray | None = None
        if bank > 0:
            rng = rng if rng is not None else np.random.default_rng(0)
            self.bank = rng.standard_normal((bank + 1) * h * w, dtype=np.float32)

    def noise_field(self, rng: np.random.Generator) -> np.ndarray:
        """Standard normal noise ``(H, W)`` float32: fresh, or a window of the bank."""
        H, W = self.shape
        if self.bank is None:
            return rng.standard_normal((H, W), dtype=np.float32)
        k = int(rng.integers(self.bank.size - H * W + 1))
        return self.bank[k:k + H * W].reshape(H, W)

    def draws(self, rng: np.random.Generator | None) -> tuple[float, np.ndarray | None]:
        """The random parts of one frame, drawn from ``rng`` in a fixed order: the exposure gain
        ``g`` and the standard normal field ``z`` (None: noise-free; without ``rng``: ``g = 1``)."""
        if rng is None:
            return 1.0, None
        gain = float(np.exp(self.exposure_jitter * rng.standard_normal()))
        if self.read_noise == 0 and self.shot_noise == 0:
            return gain, None
        return gain, self.noise_field(rng)

    def apply(self, img: np.ndarray, draws: tuple[float, np.ndarray | None]) -> np.ndarray:
        """The uint8 frame of float32 intensities ``img`` (H, W) (read only) with these draws."""
        gain, z = draws
        scale = 255.0 * gain
        if z is None:
            return cv2.convertScaleAbs(img, alpha=scale)  # round, saturate (img >= 0)
        if self.shot_noise == 0:
            return cv2.addWeighted(img, scale, z, self.read_noise, 0.0, dtype=cv2.CV_8U)
        # four OpenCV passes, no temporaries of numpy's: sigma = sqrt(read^2 + shot * DN)
        # = sqrt(b) * sqrt(I + read^2 / b) with b = shot * 255 g (I >= 0)
        b = self.shot_noise * scale
        sigma = cv2.add(img, self.read_noise ** 2 / b)
        cv2.sqrt(sigma, dst=sigma)
        cv2.multiply(sigma, z, dst=sigma, scale=b ** 0.5)
        return cv2.addWeighted(img, scale, sigma, 1.0, 0.0, dtype=cv2.CV_8U)  # DN + noise, rounded and saturated

    def expose(self, img: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """:meth:`apply` with this frame's :meth:`draws` from ``rng`` (None: noise-free, ``g = 1``)."""
        return self.apply(img, self.draws(rng))
