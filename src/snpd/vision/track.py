"""Tag detection in regions of interest predicted from the previous frame (tracking).

A full 640x480 AprilTag search costs several milliseconds, almost all of it spent on image regions
with no tag. :class:`TagTracker` keeps each tag's last corners and corner velocity, predicts where
the tag is in the next frame (constant velocity in the image), and runs the same
:class:`~snpd.vision.detect.TagDetector` only on a small crop around each prediction. It falls back
to a full-frame search

* at start and after :meth:`TagTracker.reset`;
* in the same frame, whenever a region of interest does not yield its tag: a tag seen in the
  previous frame is never lost because of the tracking;
* while an expected tag is missing (out of view, occluded, never seen): on every
  ``lost_search_every``-th frame (default 2), and on the frames between, in a crop around where it
  was last seen that grows with the time since (by up to 48 px). A tag that comes back is found in
  the frame where full-frame detection finds it or the next one: it is never lost for more than
  ``lost_search_every - 1`` frames (one by default); ``lost_search_every=1`` searches
  every frame while a tag is missing, at the cost of a full search per frame.

Equal results: the detector decimates the image (``quad_decimate``) and thresholds it in 4x4 tiles
of the decimated image, both anchored at the image origin. Crops start at multiples of the tile
size in full-resolution pixels (:func:`crop_alignment`: ``4 * quad_decimate``, 6 for 1.5), so a
tag well inside its crop sees the same decimated pixels and tile thresholds as in the full frame,
and the detector returns the same corners (tested to 1e-9 px on rendered sequences).

What tracking gives up (documented, and the reason for ``full_every``): a tag with a duplicate id or
an unexpected id appearing elsewhere in the frame is only seen by a full-frame search. With
``tag_ids`` given (the robots' ids, as the rendered camera does) a missing robot triggers a search
on every frame until it is found; with ``tag_ids=None`` new tags are found only by the periodic
search every ``full_every`` frames.

Defaults and their sources (all "chosen"):

* ``margin`` 0.3: the crop extends the predicted tag's bounding box by 0.3 of its size on each
  side (plus one frame of the tag's image motion): a prediction error of a quarter of a tag still
  keeps the tag inside; a larger error is a miss, and the same frame falls back to a full search.
* ``min_margin_px`` 16: but never less than 16 px (nor two threshold tiles), so the white quiet zone (1 of 10 cells) and the
  3x3 neighbourhood of threshold tiles around the tag's edge (tiles of 8 px at quad_decimate 2) lie
  inside the crop, which is what makes the corners equal to the full-frame ones.
* ``lost_search_every`` 2: halves the cost of the frames in which a robot is out of view (the
  paper's experiment has a follower leave the view for about 4 s) within the one-frame criterion.
* ``full_every`` 0 (never): the twin's set of tags is fixed; set it (e.g. 30, once a second) on a
  real camera to catch duplicate ids and new tags.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Iterable

import numpy as np

from snpd.checks import integer, nonnegative
from snpd.errors import ParameterError
from snpd.vision.detect import Detection, TagDetector, as_gray_uint8

__all__ = ["TagTracker", "crop_alignment"]

_LOST_SLACK_MAX = 48.0  # px: how far the search around a missing tag's last position grows


def crop_alignment(quad_decimate: float) -> int:
    """Pixel multiple that crop origins must have for the detector to see the same decimated pixels
    and threshold tiles as in the full image (the C library: 4x4 tiles of the decimated image;
    decimation by 1.5 maps 3x3 blocks to 2x2, other factors subsample by ``int(factor)``)."""
    f = float(quad_decimate)
    if f <= 1.0:
        return 4
    if f == 1.5:
        return 6
    return 4 * int(f)


@dataclass
class _Track:
    corners: np.ndarray        # (4, 2) last detected corners
    velocity: np.ndarray       # (4, 2) corner displacement per frame
    frame: int                 # frame index of the last detection
    speed: float = 0.0         # largest corner displacement per frame (px)


class TagTracker:
    """Drop-in for :class:`TagDetector`: ``detect(image)`` returns a list of :class:`Detection`.

    ``stats`` counts ``frames``, ``full_searches`` (full-frame detections), ``roi_found`` and
    ``roi_missed`` (regions of interest that did / did not yield their tag).
    """

    def __init__(self, detector: TagDetector, tag_ids: Iterable[int] | None = None, margin: float = 0.3,
                 min_margin_px: float = 16.0, full_every: int = 0, lost_search_every: int = 2) -> None:
        if not isinstance(detector, TagDetector):
            raise ParameterError("tracker.detector", type(detector).__name__, "must be a TagDetector")
        self.margin = nonnegative("tracker.margin", margin)
        self.min_margin_px = nonnegative("tracker.min_margin_px", min_margin_px)
        self.full_every = integer("tracker.full_every", full_every, 0, "must be an integer >= 0 (0: never)")
        self.lost_search_every = integer("tracker.lost_search_every", lost_search_every, 1)
        self.detector = detector
        self.tag_ids = None if tag_ids is None else frozenset(int(i) for i in tag_ids)
        self.align = crop_alignment(detector.params["quad_decimate"])
        self.reset()

    def reset(self) -> None:
        self._tracks: dict[int, _Track] = {}
        self._lost: dict[int, _Track] = {}   # last track of tags missing since
        self._last_full: int | None = None
        self._k = 0
        self.stats = {"frames": 0, "full_searches": 0, "roi_found": 0, "roi_missed": 0}
        self.last_rois: list[tuple[int, int, int, int]] = []

    # ---- regions of interest ---------------------------------------------------------------------
    def predict(self, tag_id: int) -> np.ndarray | None:
        """Predicted corners ``(4, 2)`` of a tracked tag in the next frame (None: not tracked)."""
        tr = self._tracks.get(tag_id)
        if tr is None:
            return None
        gap = self._k - tr.frame
        return tr.corners + tr.velocity * gap

    def roi(self, corners: np.ndarray, width: int, height: int, slack: float = 0.0) -> tuple[int, int, int, int] | None:
        """Aligned crop ``(x0, y0, x1, y1)`` around predicted corners, clipped to the image (None if empty)."""
        us, vs = zip(*corners.tolist())
        lo_u, hi_u, lo_v, hi_v = min(us), max(us), min(vs), max(vs)
        pad = max(self.min_margin_px, 2.0 * self.align, self.margin * max(hi_u - lo_u, hi_v - lo_v)) + slack
        a = self.align
        x0 = max(0, int(math.floor((lo_u - pad) / a)) * a)
        y0 = max(0, int(math.floor((lo_v - pad) / a)) * a)
        x1 = min(width, int(math.ceil(hi_u + pad)) + 1)
        y1 = min(height, int(math.ceil(hi_v + pad)) + 1)
        if x1 - x0 < 16 or y1 - y0 < 16:
            return None
        return x0, y0, x1, y1

    def _detect_rois(self, img: np.ndarray, reqs: list) -> list[Detection | None]:
        """Detect each request's tag in its own crop (only the crop's own tag id counts; the one
        nearest the prediction if repeated). One crop per call: laying the crops side by side in one
        mosaic for a single call was measured slower (the seams make work for the quad finder)."""
        out: list[Detection | None] = []
        for tid, (x0, y0, x1, y1), pred, _ in reqs:
            crop = np.ascontiguousarray(img[y0:y1, x0:x1])
            hits = [d for d in self.detector.detect_u8(crop) if d.tag_id == tid]
            if not hits:
                out.append(None)
                continue
            best = hits[0]
            if len(hits) > 1:
                target = pred.mean(axis=0) - (x0, y0)
                best = min(hits, key=lambda d: float(np.abs(d.center - target).max()))
            off = np.array([x0, y0], dtype=float)
            out.append(Detection(best.tag_id, best.hamming, best.decision_margin, best.corners + off, best.center + off))
        return out

    # ---- per frame ----------------------------------------------------------------------------------
    def detect(self, image: Any) -> list[Detection]:
        img = as_gray_uint8(image)
        H, W = img.shape
        self.stats["frames"] += 1
        self.last_rois = []
        expected = self.tag_ids if self.tag_ids is not None else frozenset(self._tracks)
        missing = [i for i in sorted(expected) if i not in self._tracks]
        periodic = self.full_every > 0 and self._k % self.full_every == 0
        full = (periodic or not expected or self._last_full is None
                or (bool(missing) and self._k - self._last_full >= self.lost_search_every))
        out: list[Detection] = []
        if not full:
            # every tracked tag's predicted crop, and for tags missing since earlier frames (between full
            # searches) a crop around where they were last seen, growing with the time since
            reqs: list[tuple[int, tuple[int, int, int, int], np.ndarray, bool]] = []
            for tid in sorted(expected):
                tr = self._tracks.get(tid)
                if tr is not None:
                    pred = tr.corners + tr.velocity * (self._k - tr.frame)
                    box = self.roi(pred, W, H, tr.speed)  # slack: one frame of motion more
                    if box is None:  # predicted out of the image: lost just now
                        full = True
                        self.stats["roi_missed"] += 1
                        break
                    reqs.append((tid, box, pred, True))
                else:
                    tr = self._lost.get(tid)
                    if tr is None:
                        continue
                    gap = self._k - tr.frame
                    box = self.roi(tr.corners, W, H, min(_LOST_SLACK_MAX, (tr.speed + 1.0) * gap))
                    if box is not None:
                        reqs.append((tid, box, tr.corners, False))
            if not full and reqs:
                found = self._detect_rois(img, reqs)
                self.last_rois = [r[1] for r in reqs]
                for (tid, _, _, tracked), det in zip(reqs, found):
                    if det is not None:
                        self.stats["roi_found"] += 1
                        out.append(det)
                    elif tracked:  # lost just now: search the whole frame at once
                        self.stats["roi_missed"] += 1
                        full = True
        if full:
            self.stats["full_searches"] += 1
            self._last_full = self._k
            out = self.detector.detect_u8(img)
        self._update(out)
        self._k += 1
        return out

    def _update(self, dets: list[Detection]) -> None:
        seen: dict[int, Detection | None] = {}
        for d in dets:
            if self.tag_ids is not None and d.tag_id not in self.tag_ids:
                continue
            if d.tag_id in seen:  # duplicate id: do not track either (the localizer rejects both)
                seen[d.tag_id] = None
                continue
            seen[d.tag_id] = d
        tracks: dict[int, _Track] = {}
        for tid, d in seen.items():
            if d is None:
                continue
            old = self._tracks.get(tid) or self._lost.pop(tid, None)
            vel = np.zeros((4, 2))
            if old is not None:
                gap = max(1, self._k - old.frame)
                vel = (d.corners - old.corners) / gap
            tracks[tid] = _Track(d.corners, vel, self._k, float(np.abs(vel).max()))
        for tid, tr in self._tracks.items():
            if tid not in tracks:
                self._lost[tid] = tr
        self._tracks = tracks
