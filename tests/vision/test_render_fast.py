"""The fast (region) renderer against the whole-frame reference renderer, and its sensor noise."""

from __future__ import annotations

import numpy as np
import pytest

from snpd.errors import ParameterError
from snpd.sim.render import OverheadRenderer, RenderOptions
from snpd.vision import CameraModel


def scenes(n: int, rng: np.random.Generator, count: int):
    """Random poses, some overlapping, some partly or wholly out of view, half of them moving fast."""
    for k in range(count):
        p = np.column_stack([rng.uniform(-1.4, 1.4, n), rng.uniform(-1.1, 1.1, n), rng.uniform(-np.pi, np.pi, n)])
        if k % 3 == 0:
            p[-1, :2] = p[0, :2] + rng.uniform(-0.15, 0.15, 2)  # overlapping boxes
        v = None
        if k % 2:
            v = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.6, 0.6, n), rng.uniform(-3, 3, n)])  # 2-8 sub-exposures
        yield p, v


@pytest.mark.parametrize("n, options", [
    (2, None), (5, None),
    (3, RenderOptions(camera_height=3.0, center=(0.0, 0.55))),
    (2, RenderOptions(blur_sigma=0.0, camera=CameraModel())),           # no blur, no distortion
    (2, RenderOptions(blur_sigma=1.3, camera=CameraModel(distortion=(-0.2, 0.05, 0.001, 0.0, 0.0)))),
])
def test_region_renderer_equals_whole_frame_renderer(n, options):
    r = OverheadRenderer(n, options, np.random.default_rng(1))
    rng = np.random.default_rng(n)
    worst = 0.0
    for p, v in scenes(n, rng, 24):
        _, subs, order = r._prepare(p, v)
        ref = r._render_reference(subs, order)
        fast = r._render_regions(subs, order)
        worst = max(worst, float(np.abs(fast - ref).max()))
        a, b = r.render(p, v, None, reference=True), r.render(p, v, None)
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 1  # rounding of values that differ by 1e-7
    assert worst < 1e-5, worst  # float32 round-off of the same operations (intensities in [0, 1])
    # the work canvas and output buffer were restored: an empty scene is the static background
    np.testing.assert_array_equal(r.render(None, None, None), r.render(None, None, None, reference=True))


def noise_std(r: OverheadRenderer, level_img: np.ndarray, frames: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    clean = r._sensor(level_img, None).astype(float)
    d = np.stack([r._sensor(level_img, rng).astype(float) - clean for _ in range(frames)])
    return float(d.std()), float(np.corrcoef(d[0].ravel(), d[1].ravel())[0, 1])


@pytest.mark.parametrize("bank, shot", [(0, 0.05), (4, 0.05), (4, 0.0)])
def test_sensor_noise_model(bank, shot):
    # DN = 255 g I + sqrt(read^2 + shot * DN) z: at DN = 140 sigma = sqrt(2.25 + 7) = 3.04 DN
    r = OverheadRenderer(1, RenderOptions(noise_bank=bank, exposure_jitter=0.0, shot_noise=shot), np.random.default_rng(0))
    img = np.full((480, 640), 140.0 / 255.0, np.float32)
    std, corr = noise_std(r, img, 4, seed=5)
    assert abs(std - np.sqrt(1.5**2 + shot * 140)) < 0.05, std
    assert abs(corr) < 0.01  # successive frames' noise is not the same field


def test_frames_are_reproducible_from_the_seed():
    p = np.array([[0.1, 0.2, 0.3], [-0.4, 0.0, 1.0]])
    a = OverheadRenderer(2, None, np.random.default_rng(9)).render(p, p * 0.1, np.random.default_rng(1))
    b = OverheadRenderer(2, None, np.random.default_rng(9)).render(p, p * 0.1, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)


def test_noise_bank_option_is_validated():
    with pytest.raises(ParameterError, match="render.noise_bank"):
        RenderOptions(noise_bank=-1)
