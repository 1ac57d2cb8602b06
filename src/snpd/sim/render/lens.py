"""The lens between the scene and the sensor: distortion, optical blur and vignetting.

The scene is drawn on an ideal pinhole *canvas* (the camera's intrinsics, shifted so that every
output pixel's undistorted ray lands inside it); the lens maps it to the output image by a remap
through the distortion model, a Gaussian blur and a radial fall-off of brightness. The region
renderer needs the inverse too: which output pixels a canvas rectangle can change.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from snpd.checks import fraction, nonnegative
from snpd.vision import PinholeCamera

__all__ = ["Lens"]


class Lens:
    """The lens of ``camera`` with an optical blur of ``blur_sigma`` px and corners ``vignetting``
    (a fraction) darker than the centre.

    ``Kc`` is the canvas's pinhole matrix, ``canvas_size`` its ``(width, height)``."""

    def __init__(self, camera: PinholeCamera, blur_sigma: float, vignetting: float) -> None:
        self.camera = camera
        self.blur_sigma = nonnegative("render.blur_sigma", blur_sigma)
        vignetting = fraction("render.vignetting", vignetting, closed_top=True)
        W, H = camera.width, camera.height
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        xn = camera.undistort_pixels(np.stack([u, v], axis=-1))
        pu = camera.fx * xn[..., 0] + camera.cx
        pv = camera.fy * xn[..., 1] + camera.cy
        ox = int(math.ceil(max(0.0, -pu.min()))) + 2
        oy = int(math.ceil(max(0.0, -pv.min()))) + 2
        self.canvas_size = (int(math.ceil(pu.max())) + ox + 3, int(math.ceil(pv.max())) + oy + 3)
        self.Kc = camera.K.copy()
        self.Kc[0, 2] += ox
        self.Kc[1, 2] += oy
        self.map_x = (pu + ox).astype(np.float32)
        self.map_y = (pv + oy).astype(np.float32)
        r2 = ((u - camera.cx) / camera.fx) ** 2 + ((v - camera.cy) / camera.fy) ** 2
        self.vignette = (1.0 - vignetting * r2 / r2.max()).astype(np.float32)
        # OpenCV's own kernel size for a float image (GaussianBlur with ksize (0, 0)), made explicit so
        # that a whole image and a region of it are blurred alike
        self.ksize = (int(round(self.blur_sigma * 8 + 1)) | 1) if self.blur_sigma > 0 else 1
        # canvas pixel -> output pixel
        cw, ch = self.canvas_size
        gu, gv = np.meshgrid(np.arange(cw, dtype=float), np.arange(ch, dtype=float))
        xc = np.stack([(gu - self.Kc[0, 2]) / self.Kc[0, 0], (gv - self.Kc[1, 2]) / self.Kc[1, 1]], axis=-1)
        self._inv_map = np.ascontiguousarray(np.moveaxis(camera.normalized_to_pixels(xc), -1, 0))   # (2, ch, cw)

    def image(self, canvas: np.ndarray) -> np.ndarray:
        """The output image (float32 (H, W)) of a whole canvas."""
        img = cv2.remap(canvas, self.map_x, self.map_y, cv2.INTER_LINEAR)
        if self.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (self.ksize, self.ksize), self.blur_sigma)
        img *= self.vignette
        return img

    def affected(self, rect: tuple[int, int, int, int]) -> tuple[int, int, int, int] | None:
        """Output rectangle ``(u0, v0, u1, v1)`` of the pixels whose value depends on canvas pixels in
        ``rect`` = ``(x0, y0, x1, y1)`` (bilinear remap: canvas x in (x0 - 1, x1)): the bounding box of
        the distorted image of that region's boundary, plus 2 px, clipped to the image; None if empty."""
        x0, y0, x1, y1 = rect
        cw, ch = self.canvas_size
        xa, ya, xb, yb = max(x0 - 1, 0), max(y0 - 1, 0), min(x1, cw - 1), min(y1, ch - 1)
        m = self._inv_map
        seg = np.concatenate([m[:, ya, xa:xb + 1], m[:, yb, xa:xb + 1], m[:, ya:yb + 1, xa], m[:, ya:yb + 1, xb]], axis=1)
        lo, hi = seg.min(axis=1), seg.max(axis=1)
        W, H = self.camera.width, self.camera.height
        u0, v0 = max(int(math.floor(lo[0])) - 2, 0), max(int(math.floor(lo[1])) - 2, 0)
        u1, v1 = min(int(math.ceil(hi[0])) + 3, W), min(int(math.ceil(hi[1])) + 3, H)
        if u1 <= u0 or v1 <= v0:
            return None
        return u0, v0, u1, v1

    def image_part(self, canvas: np.ndarray, keep: tuple[int, int, int, int]) -> np.ndarray:
        """The output pixels ``keep`` = ``(u0, v0, u1, v1)`` of :meth:`image` of ``canvas``, computed from
        ``keep`` grown by the blur's radius only (equal to the whole image's up to float round-off)."""
        u0, v0, u1, v1 = keep
        R = self.ksize // 2
        W, H = self.camera.width, self.camera.height
        e0, f0, e1, f1 = max(u0 - R, 0), max(v0 - R, 0), min(u1 + R, W), min(v1 + R, H)
        patch = cv2.remap(canvas, self.map_x[f0:f1, e0:e1], self.map_y[f0:f1, e0:e1], cv2.INTER_LINEAR)
        if self.blur_sigma > 0:
            patch = cv2.GaussianBlur(patch, (self.ksize, self.ksize), self.blur_sigma)
        return patch[v0 - f0:v1 - f0, u0 - e0:u1 - e0] * self.vignette[v0:v1, u0:u1]
