"""AprilTag 3 detection behind one small interface, for either PyPI wrapper of the C library.

Backends (they load two copies of the C library and cannot be imported in one process):

* ``"apriltag"`` -- ``apriltag-python`` (AprilRobotics' own binding, BSD-2). The default: it was the
  more accurate of the two on rendered frames (docs/vision.md) and needs no workaround.
* ``"pupil"`` -- ``pupil-apriltags`` (MIT). Its constructor truncates ``decode_sharpening`` with
  ``int()`` (0.25 becomes 0); we set the field on the C struct after construction.

Both report corners with pixel centres at ``+0.5`` (the C library's convention: the top-left pixel
covers [0, 1) and its centre is 0.5). :class:`TagDetector` subtracts 0.5 so corners follow the
OpenCV / ROS convention of :mod:`snpd.vision.camera` (pixel centre at integer coordinates).

Defaults and their sources:

* ``quad_decimate`` 2.0: chosen; the library's recommended speed setting. Decoding and edge
  refinement still use the full-resolution image; measured accuracy in docs/vision.md.
* ``quad_sigma`` 0.0, ``refine_edges`` True, ``decode_sharpening`` 0.25: the C library's defaults.
* ``max_hamming`` 1: the C wrapper's default number of corrected bits at detection time (the
  localizer applies its own, stricter acceptance threshold).
* ``threads`` 1: chosen; the frames are small and the simulator runs other work in the same process.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from snpd.checks import boolean, choice, integer, nonnegative, number
from snpd.errors import ParameterError

__all__ = ["Detection", "TagDetector", "as_gray_uint8", "BACKENDS", "PIXEL_CENTRE_OFFSET"]

BACKENDS = ("apriltag", "pupil")
PIXEL_CENTRE_OFFSET = 0.5


@dataclass(frozen=True)
class Detection:
    """One decoded tag. ``corners`` (4, 2) in OpenCV pixel convention, order left-bottom,
    right-bottom, right-top, left-top of the printed tag image."""

    tag_id: int
    hamming: int
    decision_margin: float
    corners: np.ndarray
    center: np.ndarray

    def to_json(self) -> dict[str, Any]:
        return {
            "tag_id": int(self.tag_id), "hamming": int(self.hamming),
            "decision_margin": round(float(self.decision_margin), 3),
            "corners": np.round(self.corners, 3).tolist(), "center": np.round(self.center, 3).tolist(),
        }


def as_gray_uint8(image: Any, name: str = "image") -> np.ndarray:
    """Convert an image to the contiguous 8-bit greyscale array the detector needs.

    Accepts uint8 / uint16 / float (0..1) arrays, greyscale ``(H, W)``, ``(H, W, 1)``, BGR ``(H, W, 3)``
    or BGRA ``(H, W, 4)`` (OpenCV channel order). 16-bit images are scaled by 1/257; float images
    must lie in [0, 1]. Anything else raises :class:`ParameterError`.
    """
    if not isinstance(image, np.ndarray):
        raise ParameterError(name, type(image).__name__, "must be a numpy array")
    img = image
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3 and img.shape[2] in (3, 4):
        f = img[:, :, :3].astype(np.float32)
        img = f[:, :, 0] * 0.114 + f[:, :, 1] * 0.587 + f[:, :, 2] * 0.299  # BGR -> luma (BT.601)
        if image.dtype == np.uint8:
            img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        else:
            img = img.astype(image.dtype if image.dtype.kind == "f" else np.float64)
            if image.dtype == np.uint16:
                img = np.clip(np.rint(img), 0, 65535).astype(np.uint16)
    if img.ndim != 2:
        raise ParameterError(name, f"shape {image.shape}", "must be greyscale (H, W) or colour (H, W, 3|4)")
    if img.shape[0] < 8 or img.shape[1] < 8:
        raise ParameterError(name, f"shape {image.shape}", "is too small to hold a tag")
    if img.dtype == np.uint8:
        pass
    elif img.dtype == np.uint16:
        img = ((img.astype(np.uint32) + 128) // 257).astype(np.uint8)
    elif img.dtype.kind == "f":
        if not np.all(np.isfinite(img)) or img.min() < 0.0 or img.max() > 1.0:
            raise ParameterError(name, f"dtype {image.dtype}", "float images must be finite and in [0, 1]")
        img = np.clip(np.rint(img * 255.0), 0, 255).astype(np.uint8)
    else:
        raise ParameterError(name, f"dtype {image.dtype}", "must be uint8, uint16 or float in [0, 1]")
    return np.ascontiguousarray(img)


class TagDetector:
    """Detect AprilTags in greyscale images. ``detect(image)`` returns a list of :class:`Detection`."""

    def __init__(
        self,
        family: str = "tag36h11",
        backend: str = "apriltag",
        quad_decimate: float = 2.0,
        quad_sigma: float = 0.0,
        refine_edges: bool = True,
        decode_sharpening: float = 0.25,
        max_hamming: int = 1,
        threads: int = 1,
    ) -> None:
        choice("detector.backend", backend, BACKENDS)
        if not isinstance(family, str) or not family:
            raise ParameterError("tag_family", family, "must be a tag family name such as 'tag36h11'")
        if number("detector.quad_decimate", quad_decimate, "must be a finite number >= 1.0") < 1.0:
            raise ParameterError("detector.quad_decimate", quad_decimate, "must be a finite number >= 1.0")
        nonnegative("detector.quad_sigma", quad_sigma)
        nonnegative("detector.decode_sharpening", decode_sharpening)
        boolean("detector.refine_edges", refine_edges)
        integer("detector.max_hamming", max_hamming, 0, maximum=3)
        integer("detector.threads", threads, 1)
        self.family, self.backend = family, backend
        self.params = dict(quad_decimate=float(quad_decimate), quad_sigma=float(quad_sigma),
                           refine_edges=bool(refine_edges), decode_sharpening=float(decode_sharpening),
                           max_hamming=max_hamming, threads=threads)
        if backend == "apriltag":
            try:
                import apriltag
            except ImportError as exc:  # pragma: no cover - depends on the environment
                raise ParameterError("detector.backend", backend, "needs the 'apriltag-python' package (pip install apriltag-python)") from exc
            if decode_sharpening != 0.25:
                # apriltag-python exposes no decode_sharpening; the C default 0.25 applies
                raise ParameterError("detector.decode_sharpening", decode_sharpening, "backend 'apriltag' supports only the library default 0.25")
            try:
                self._det = apriltag.apriltag(family, threads=threads, maxhamming=max_hamming, decimate=float(quad_decimate),
                                              blur=float(quad_sigma), refine_edges=bool(refine_edges))
            except (RuntimeError, ValueError) as exc:
                raise ParameterError("tag_family", family, f"rejected by the AprilTag library: {exc}") from exc
        else:
            try:
                import pupil_apriltags
            except ImportError as exc:  # pragma: no cover
                raise ParameterError("detector.backend", backend, "needs the 'pupil-apriltags' package") from exc
            try:
                self._det = pupil_apriltags.Detector(families=family, nthreads=threads, quad_decimate=float(quad_decimate),
                                                     quad_sigma=float(quad_sigma), refine_edges=int(bool(refine_edges)),
                                                     decode_sharpening=float(decode_sharpening))
            except Exception as exc:
                raise ParameterError("tag_family", family, f"rejected by pupil-apriltags: {exc}") from exc
            # pupil-apriltags stores int(decode_sharpening): restore the real value on the C struct
            self._det.tag_detector_ptr.contents.decode_sharpening = float(decode_sharpening)
            self._max_hamming = max_hamming

    def detect(self, image: Any) -> list[Detection]:
        return self.detect_u8(as_gray_uint8(image))

    def detect_u8(self, img: np.ndarray) -> list[Detection]:
        """:meth:`detect` of an image already converted by :func:`as_gray_uint8` (no checks)."""
        out: list[Detection] = []
        off = PIXEL_CENTRE_OFFSET
        if self.backend == "apriltag":
            for d in self._det.detect(img):
                out.append(Detection(int(d["id"]), int(d["hamming"]), float(d["margin"]),
                                     np.asarray(d["lb-rb-rt-lt"], dtype=float) - off,
                                     np.asarray(d["center"], dtype=float) - off))
        else:
            for d in self._det.detect(img):
                if d.hamming > self._max_hamming:
                    continue
                out.append(Detection(int(d.tag_id), int(d.hamming), float(d.decision_margin),
                                     np.asarray(d.corners, dtype=float) - off, np.asarray(d.center, dtype=float) - off))
        return out
