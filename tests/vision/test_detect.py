"""Detection wrapper: image conversion, the +0.5 pixel-centre convention, pupil's sharpening quirk."""

from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

from snpd.errors import ParameterError
from snpd.vision import as_gray_uint8

from vision_helpers import random_scene, tag_pixels


def test_conversions():
    rng = np.random.default_rng(0)
    g = rng.integers(0, 256, (48, 64), dtype=np.uint8)
    bgr = np.repeat(g[:, :, None], 3, axis=2)
    np.testing.assert_array_equal(as_gray_uint8(bgr), g)
    np.testing.assert_array_equal(as_gray_uint8(np.dstack([bgr, np.full_like(g, 255)])), g)
    np.testing.assert_array_equal(as_gray_uint8(g.astype(np.uint16) * 257), g)
    np.testing.assert_array_equal(as_gray_uint8(g[:, :, None]), g)
    strided = g[:, ::2]  # non-contiguous view
    out = as_gray_uint8(strided)
    assert out.flags.c_contiguous
    np.testing.assert_array_equal(out, strided)
    assert as_gray_uint8(np.asfortranarray(g)).flags.c_contiguous
    np.testing.assert_array_equal(as_gray_uint8(g.astype(float) / 255.0), g)


@pytest.mark.parametrize("bad", [np.zeros((48, 64), bool), np.zeros((48, 64), np.int64), np.zeros((48, 64, 2), np.uint8),
                                 np.full((48, 64), 2.0), np.zeros((4, 4), np.uint8), [[1, 2], [3, 4]]])
def test_bad_images_rejected(bad):
    with pytest.raises(ParameterError, match="image"):
        as_gray_uint8(bad)


def test_corners_follow_opencv_pixel_centres(renderer3, detector):
    # the renderer puts pixel centres at integers (OpenCV); the C library at +0.5. Without the
    # correction every corner would be off by (0.5, 0.5) px.
    rng = np.random.default_rng(3)
    errs = []
    for _ in range(5):
        poses = random_scene(renderer3, rng)
        dets = {d.tag_id: d for d in detector.detect(renderer3.render(poses, None, None))}
        for i in range(3):
            errs.append(dets[i].corners - tag_pixels(renderer3, i, poses[i]))
    bias = np.mean(np.concatenate(errs), axis=0)
    assert np.all(np.abs(bias) < 0.05), bias


@pytest.mark.usefixtures("needs_apriltag")
def test_bad_detector_parameters():
    from snpd.vision import TagDetector

    with pytest.raises(ParameterError, match="detector.backend"):
        TagDetector(backend="opencv")
    with pytest.raises(ParameterError, match="quad_decimate"):
        TagDetector(quad_decimate=0.5)
    with pytest.raises(ParameterError, match="tag_family"):
        TagDetector(family="tag99h99")
    with pytest.raises(ParameterError, match="detector.refine_edges=1"):
        TagDetector(refine_edges=1)
    with pytest.raises(ParameterError, match=r"detector.max_hamming=4: must be an integer in \[0, 3\]"):
        TagDetector(max_hamming=4)


def test_pupil_backend_keeps_decode_sharpening():
    # pupil-apriltags stores int(0.25) == 0; the wrapper restores it. Separate process: the two C
    # wrappers cannot be loaded together.
    import importlib.util

    if importlib.util.find_spec("pupil_apriltags") is None:
        pytest.skip("pupil-apriltags is not installed (the dev extra installs it)")
    code = textwrap.dedent("""
        import numpy as np
        from snpd.vision import TagDetector, tag_image
        d = TagDetector(backend="pupil")
        print(d._det.tag_detector_ptr.contents.decode_sharpening)
        img = np.pad(np.kron(tag_image(5), np.ones((12, 12), np.uint8)), 30, constant_values=255)
        (det,) = d.detect(img)
        print(det.tag_id)
    """)
    import os

    env = dict(os.environ)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.returncode == 0, out.stderr
    sharpening, tag_id = out.stdout.split()
    assert float(sharpening) == 0.25 and int(tag_id) == 5
