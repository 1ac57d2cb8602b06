"""The region renderer against the whole-frame reference renderer, the sensor noise, the options."""

from __future__ import annotations

import numpy as np
import pytest

from vision_helpers import needs

needs("cv2")

from reference_renderer import render_reference  # noqa: E402

from snpd.errors import ParameterError  # noqa: E402
from snpd.sim.render.options import RenderOptions  # noqa: E402
from snpd.sim.render.scene import OverheadRenderer  # noqa: E402
from snpd.sim.render.sensor import Sensor  # noqa: E402
from snpd.vision import PinholeCamera, RobotTag  # noqa: E402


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
    (2, RenderOptions(blur_sigma=0.0, camera=PinholeCamera())),           # no blur, no distortion
    (2, RenderOptions(blur_sigma=1.3, camera=PinholeCamera(distortion=(-0.2, 0.05, 0.001, 0.0, 0.0)))),
])
def test_region_renderer_equals_whole_frame_renderer(n, options):
    r = OverheadRenderer(n, options, np.random.default_rng(1))
    rng = np.random.default_rng(n)
    worst = 0.0
    for p, v in scenes(n, rng, 24):
        ref = render_reference(r, p, v)
        fast = r.render_clean(p, v)
        worst = max(worst, float(np.abs(fast - ref).max()))
        a, b = r.sensor.expose(ref, None), r.render(p, v, None)
        assert np.abs(a.astype(int) - b.astype(int)).max() <= 1  # rounding of values that differ by 1e-7
    assert worst < 1e-5, worst  # float32 round-off of the same operations (intensities in [0, 1])
    # the work canvas and output buffer were restored: an empty scene is the static background
    np.testing.assert_array_equal(r.render(None, None, None), r.sensor.expose(render_reference(r, None), None))


def test_the_oracle_sees_the_robots():
    # the comparison above means something only if the robots are drawn: a robot in view darkens
    # its tag's black square well below the floor's grey
    r = OverheadRenderer(1, None, np.random.default_rng(1))
    empty = render_reference(r, None)
    frame = render_reference(r, np.array([[0.0, 0.0, 0.3]]))
    assert np.abs(frame - empty).max() > 0.3


def noise_std(sensor: Sensor, level_img: np.ndarray, frames: int, seed: int) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    clean = sensor.expose(level_img, None).astype(float)
    d = np.stack([sensor.expose(level_img, rng).astype(float) - clean for _ in range(frames)])
    return float(d.std()), float(np.corrcoef(d[0].ravel(), d[1].ravel())[0, 1])


@pytest.mark.parametrize("bank, shot", [(0, 0.05), (4, 0.05), (4, 0.0)])
def test_sensor_noise_model(bank, shot):
    # DN = 255 g I + sqrt(read^2 + shot * DN) z: at DN = 140 sigma = sqrt(2.25 + 7) = 3.04 DN
    r = OverheadRenderer(1, RenderOptions(noise_bank=bank, exposure_jitter=0.0, shot_noise=shot), np.random.default_rng(0))
    img = np.full((480, 640), 140.0 / 255.0, np.float32)
    std, corr = noise_std(r.sensor, img, 4, seed=5)
    assert abs(std - np.sqrt(1.5**2 + shot * 140)) < 0.05, std
    assert abs(corr) < 0.01  # successive frames' noise is not the same field


def test_exposure_jitter_scales_the_frame():
    # g = exp(jitter * n), n ~ N(0, 1): log g has standard deviation ``exposure_jitter``
    s = Sensor((4, 4), read_noise=0.0, shot_noise=0.0, exposure_jitter=0.05, noise_bank=0)
    rng = np.random.default_rng(3)
    gains = np.array([s.draws(rng)[0] for _ in range(4000)])
    assert abs(np.log(gains).std() - 0.05) < 0.003
    assert s.draws(None) == (1.0, None)
    img = np.full((4, 4), 100.0 / 255.0, np.float32)
    assert np.all(s.apply(img, (1.1, None)) == 110)  # 255 g I, rounded


def test_frames_are_reproducible_from_the_seed():
    p = np.array([[0.1, 0.2, 0.3], [-0.4, 0.0, 1.0]])
    a = OverheadRenderer(2, None, np.random.default_rng(9)).render(p, p * 0.1, np.random.default_rng(1))
    b = OverheadRenderer(2, None, np.random.default_rng(9)).render(p, p * 0.1, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)


def test_over_moves_the_camera_and_the_reference_tag():
    # the scenario's camera, over (0, 0.75) at 3 m: the reference tag (-0.7, -0.45) from the centre
    o = RenderOptions().over((0.0, 0.75), 3.0)
    assert o.center == (0.0, 0.75) and o.camera_height == 3.0
    assert o.reference_tag[:2] == (20, 0.30) and o.reference_tag[2] == pytest.approx((-0.7, 0.30, 0.0), abs=1e-15)
    assert RenderOptions(center=(1.0, 1.0)).over((1.5, 1.0)).reference_tag[2] == pytest.approx((-0.2, -0.45, 0.0), abs=1e-15)
    assert RenderOptions(reference_tag=None).over((1.0, 0.0)).reference_tag is None
    np.testing.assert_allclose(OverheadRenderer(1, o).world_from_camera[:3, 3], (0.0, 0.75, 3.0))
    with pytest.raises(ParameterError, match="render.world_from_camera"):
        RenderOptions(world_from_camera=np.eye(4)).over(camera_height=3.0)


@pytest.mark.parametrize("kw, name", [
    (dict(noise_bank=-1), "render.noise_bank"), (dict(noise_bank=1.5), "render.noise_bank"),
    (dict(camera_height=0.0), "render.camera_height"), (dict(camera_height=True), "render.camera_height"),
    (dict(blur_sigma=-0.1), "render.blur_sigma"), (dict(read_noise=float("nan")), "render.read_noise"),
    (dict(vignetting=1.5), "render.vignetting"), (dict(texels_per_cell=0), "render.texels_per_cell"),
    (dict(center=(0.0,)), "render.center"), (dict(robot_size=(0.3, 0.3)), "render.robot_size"),
    (dict(reference_tag=(20, 0.0, (0.0, 0.0, 0.0))), "render.reference_tag.size"),
    (dict(reference_tag=(20, 0.3)), "render.reference_tag"), (dict(robots=("robot0",)), "render.robots[0]"),
    (dict(camera="paper"), "render.camera"),
])
def test_bad_options_name_the_key(kw, name):
    with pytest.raises(ParameterError, match=name.replace("[", r"\[").replace(".", r"\.")):
        RenderOptions(**kw)


def test_renderer_checks_its_arguments():
    with pytest.raises(ParameterError, match="n_robots"):
        OverheadRenderer(0)
    with pytest.raises(ParameterError, match="render.robots"):
        OverheadRenderer(2, RenderOptions(robots=(RobotTag("a", 0),)))
    with pytest.raises(ParameterError, match="render.world_from_camera"):
        OverheadRenderer(1, RenderOptions(world_from_camera=np.eye(3)))
    with pytest.raises(ParameterError, match="render.noise_bank"):
        Sensor((4, 4), read_noise=1.0, shot_noise=0.0, exposure_jitter=0.0, noise_bank=-1)
