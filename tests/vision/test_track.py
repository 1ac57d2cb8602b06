"""Tracking detection (snpd.vision.track): the same detections as a full-frame search on recorded
rendered sequences, no tag lost for more than one frame (the tracker's requirement), and the
full-frame fallbacks (start, a missing tag, an ROI miss in the same frame)."""

from __future__ import annotations

import numpy as np
import pytest

from vision_helpers import needs

needs("cv2", "apriltag")

from snpd.errors import ParameterError  # noqa: E402
from snpd.sim.render.camera import make_rendered_camera  # noqa: E402
from snpd.sim.render.scene import OverheadRenderer  # noqa: E402
from snpd.vision import Localizer, TagDetector  # noqa: E402
from snpd.vision.track import TagTracker, crop_alignment  # noqa: E402


def moving_sequence(n: int, frames: int, seed: int, spread: float = 0.45) -> tuple[OverheadRenderer, list, list]:
    """Rendered frames of ``n`` robots on ellipses at up to the Waffle Pi's speed (motion blur, noise)."""
    rng = np.random.default_rng(seed)
    r = OverheadRenderer(n, None, rng)
    imgs, truth = [], []
    phase = rng.uniform(0, 2 * np.pi)
    for k in range(frames):
        t = k / 30.0
        a = phase + 0.35 * t + np.arange(n) * 2 * np.pi / n
        p = np.column_stack([spread * 1.3 * np.cos(a), spread * np.sin(a), a + np.pi / 2 + 0.3 * np.sin(2 * t)])
        v = np.column_stack([-spread * 1.3 * 0.35 * np.sin(a), spread * 0.35 * np.cos(a), 0.35 + 0.6 * np.cos(2 * t) + 0 * a])
        imgs.append(r.render(p, v, rng))
        truth.append(p)
    return r, imgs, truth


def compare(imgs: list, n: int, detector: TagDetector, tracker: TagTracker) -> tuple[float, int, int]:
    """(largest corner difference px, tag-frames full-frame found but tracking missed, longest such run)."""
    worst, missed, run, longest = 0.0, 0, np.zeros(n, int), 0
    for img in imgs:
        full = {d.tag_id: d for d in detector.detect(img)}
        trk = {d.tag_id: d for d in tracker.detect(img)}
        for i in range(n):
            if i in full and i not in trk:
                missed += 1
                run[i] += 1
                longest = max(longest, int(run[i]))
            else:
                run[i] = 0
            if i in full and i in trk:
                worst = max(worst, float(np.abs(full[i].corners - trk[i].corners).max()))
    return worst, missed, longest


@pytest.mark.parametrize("n, decimate", [(2, 2.0), (5, 2.0), (2, 1.5)])
def test_tracking_equals_full_frame_on_a_recorded_sequence(n, decimate):
    r, imgs, _ = moving_sequence(n, 60, seed=n)
    det = TagDetector(quad_decimate=decimate)
    trk = TagTracker(TagDetector(quad_decimate=decimate), tag_ids=range(n))
    worst, missed, longest = compare(imgs, n, det, trk)
    assert missed == 0 and longest <= 1
    assert worst < 1e-3, worst  # aligned crops: the same decimated pixels and tiles (float32 round-off)
    assert trk.stats["full_searches"] == 1  # only the first frame
    assert trk.stats["roi_found"] == n * (len(imgs) - 1)


def test_tracking_gives_equal_poses():
    r, imgs, truth = moving_sequence(3, 40, seed=11)
    loc_a = Localizer(r.camera, r.world_from_camera, r.robots)
    loc_b = Localizer(r.camera, r.world_from_camera, r.robots)
    det, trk = TagDetector(), TagTracker(TagDetector(), tag_ids=range(3))
    for k, img in enumerate(imgs):
        a = loc_a.locate(det.detect(img), t=k / 30)
        b = loc_b.locate(trk.detect(img), t=k / 30)
        assert a.all_found and b.all_found
        np.testing.assert_allclose(b.poses, a.poses, atol=1e-6)
        assert np.abs(a.poses[:, :2] - truth[k][:, :2]).max() < 3e-3


def test_a_jump_is_caught_in_the_same_frame():
    # a robot "teleports" (e.g. picked up): its region misses it, the full-frame search runs at once
    rng = np.random.default_rng(2)
    r = OverheadRenderer(2, None, rng)
    trk = TagTracker(TagDetector(), tag_ids=[0, 1])
    p = np.array([[-0.4, 0.0, 0.0], [0.4, 0.0, 1.0]])
    for k in range(3):
        assert {d.tag_id for d in trk.detect(r.render(p + [0.005 * k, 0, 0], None, rng))} >= {0, 1}
    jumped = p + [[0.0, 0.0, 0.0], [-0.2, 0.45, 0.0]]
    dets = trk.detect(r.render(jumped, None, rng))
    assert {d.tag_id for d in dets} == {0, 1, 20}  # a full-frame search returns every tag (20: the reference)
    assert trk.stats["roi_missed"] == 1 and trk.stats["full_searches"] == 2


@pytest.mark.parametrize("every", [1, 2, 3])
def test_a_tag_leaving_and_returning_is_found_when_full_frame_finds_it(every):
    rng = np.random.default_rng(3)
    r = OverheadRenderer(2, None, rng)
    det, trk = TagDetector(), TagTracker(TagDetector(), tag_ids=[0, 1], lost_search_every=every)
    # robot 1 leaves the view to the right and comes back; it jumps back in at frame 40
    xs = np.concatenate([np.linspace(0.3, 1.6, 25), np.linspace(1.6, 1.0, 15), np.linspace(0.2, 0.5, 10)])
    seen_full, seen_trk = [], []
    for x in xs:
        img = r.render(np.array([[-0.5, 0.0, 0.3], [x, 0.1, 0.0]]), None, rng)
        seen_full.append(1 in {d.tag_id for d in det.detect(img)})
        seen_trk.append(1 in {d.tag_id for d in trk.detect(img)})
    assert not all(seen_full) and any(seen_full)  # it really left
    late = [f and not t for f, t in zip(seen_full, seen_trk)]
    assert not any(t and not f for f, t in zip(seen_full, seen_trk))
    longest = max((len(run) for run in "".join("x" if v else "." for v in late).split(".")), default=0)
    assert longest <= every - 1, late
    if every == 1:
        assert seen_trk == seen_full


def test_periodic_full_search_and_untracked_ids():
    rng = np.random.default_rng(4)
    r = OverheadRenderer(2, None, rng)
    img = r.render(np.array([[-0.4, 0.0, 0.0], [0.4, 0.0, 1.0]]), None, rng)
    trk = TagTracker(TagDetector(), tag_ids=None, full_every=5)  # tracks whatever it finds
    ids = [sorted(d.tag_id for d in trk.detect(img)) for _ in range(10)]
    assert ids[0] == [0, 1, 20] and all(i == [0, 1, 20] for i in ids)  # the reference tag 20 too
    assert trk.stats["full_searches"] == 2  # frames 0 and 5
    trk.reset()
    assert trk.stats["frames"] == 0 and trk.predict(0) is None


def test_crop_alignment_and_parameters():
    assert crop_alignment(1.0) == 4 and crop_alignment(1.5) == 6 and crop_alignment(2.0) == 8 and crop_alignment(3.0) == 12
    with pytest.raises(ParameterError, match="tracker.margin"):
        TagTracker(TagDetector(), margin=-1)
    with pytest.raises(ParameterError, match="tracker.full_every"):
        TagTracker(TagDetector(), full_every=1.5)
    with pytest.raises(ParameterError, match="tracker.detector"):
        TagTracker("apriltag")


def test_rendered_camera_tracks_by_default():
    cam = make_rendered_camera(2, np.random.default_rng(0), world_from_camera="true")
    assert isinstance(cam.detector, TagTracker)
    assert isinstance(make_rendered_camera(2, np.random.default_rng(0), world_from_camera="true", tracking=False).detector, TagDetector)
    with pytest.raises(ParameterError, match="render.tracking"):
        make_rendered_camera(2, np.random.default_rng(0), world_from_camera="true", tracking="yes")
