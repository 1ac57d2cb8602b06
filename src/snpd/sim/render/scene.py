"""Rendered overhead camera: the camera-in-the-loop digital twin (issue 3).

Every frame is drawn from the true poses -- a textured floor with a reference tag, each robot as a
TurtleBot3 Waffle Pi-sized box with its official tag36h11 image on top -- through a pinhole camera
with lens distortion, optical blur, exposure changes, motion blur and sensor noise; the tags are
then found by the same :class:`snpd.vision.TagDetector` and :class:`snpd.vision.Localizer` a real
camera uses.

Defaults and their sources:

* intrinsics: the paper's (f = 623.71, Cu = 317.97864, Cv = 257.93234), 640 x 480 (chosen).
* ``distortion`` (k1, k2) = (-0.05, 0.01): chosen, mild barrel distortion typical of a calibrated USB
  webcam; the localizer is given the same coefficients, as it would be from a calibration.
* camera 2.0 m above ``center`` with its optical axis tilted 5 deg: the issue's "about 2 m above
  the floor, slightly tilted" (chosen). At this height the field of view at the robots' tag height
  is about 1.9 m x 1.4 m.
* robot box 0.281 x 0.306 x 0.141 m: TurtleBot3 Waffle Pi dimensions (ROBOTIS spec, L x W x H);
  the tag lies on top (``TagMount`` default height 0.141 m), tag size 0.10 m (the issue's).
* reference tag: id 20 (not a robot id), 0.30 m (an A3 print), lying on the floor at
  ``center + (-0.7, -0.45)`` with yaw 0 (chosen: inside the field of view, out of the default paths'
  way). Its size matters: a single tag's tilt is nearly unobservable from 2 m, and calibration
  errors shrink with the square of its size (docs/vision.md: 0.16 m gave 14 mm / 0.37 deg of camera
  pose error, 0.30 m gives about 2.5 mm / 0.07 deg).
* ``blur_sigma`` 0.6 px, ``read_noise`` 1.5 DN, ``shot_noise`` 0.05 DN/DN, ``exposure_jitter`` 0.05,
  ``exposure_time`` 10 ms, ``vignetting`` 0.15: chosen, the order of magnitude of an indoor USB
  camera (a slightly soft lens, a few DN of noise, auto-exposure wobbling by a few per cent,
  10 ms shutter, darker corners).
* ``noise_bank`` 4: chosen; the read + shot noise's standard normals are drawn once (4 frames'
  worth, plus one) and each frame takes a contiguous window at a random offset: every pixel's noise
  is N(0, 1) and independent of its neighbours, successive frames are uncorrelated, and the cost of
  drawing 307,200 normals per frame (about 3.5 ms, more than everything else in the twin) is paid
  once. ``noise_bank=0`` draws fresh normals for every frame.

Speed (issue 5; measured in ``benchmarks/twin.py``, ``docs/benchmarks_twin.md``): the static scene is
rendered through the lens once, and each frame redraws, remaps and blurs only the robots' regions
(:meth:`OverheadRenderer.render`; ``reference=True`` is the whole-frame renderer, equal to 3e-7,
tested). :func:`make_rendered_camera` detects with a :class:`~snpd.vision.track.TagTracker`; it can
pipeline the sensor model, detection and localization on a worker thread (``pipeline=True``).
"""

from __future__ import annotations

import math
import os
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any, Sequence

import cv2
import numpy as np

from snpd.checks import wrap_angle
from snpd.errors import ParameterError
from snpd.vision import (
    CameraModel, Checks, Localizer, RobotTag, TagDetector, TagMount, calibrate_world_from_camera,
    look_at, planar_to_matrix, rot_x, tag_image,
)
from snpd.vision.localize import FACE_UP, robot_to_tag_matrix
from snpd.vision.track import TagTracker

__all__ = [
    "RenderOptions", "OverheadRenderer", "RenderedCamera", "make_rendered_camera", "render_frame",
    "default_world_from_camera", "RENDER_DISTORTION",
]

RENDER_DISTORTION = (-0.05, 0.01, 0.0, 0.0, 0.0)
ROBOT_SIZE = (0.281, 0.306, 0.141)  # Waffle Pi L x W x H (ROBOTIS spec)


def default_world_from_camera(center: Sequence[float] = (0.0, 0.0), height: float = 2.0,
                              tilt: float = math.radians(5.0)) -> np.ndarray:
    """A camera ``height`` m above the floor point ``center``, image up = world +y, optical axis
    tilted by ``tilt`` about the image x axis (it looks slightly towards +y)."""
    cx, cy = float(center[0]), float(center[1])
    T = look_at((cx, cy, height), (cx, cy, 0.0), up=(0.0, 1.0, 0.0))
    T[:3, :3] = T[:3, :3] @ rot_x(-tilt)
    return T


@dataclass(frozen=True)
class RenderOptions:
    camera: CameraModel = field(default_factory=lambda: CameraModel(distortion=RENDER_DISTORTION))
    world_from_camera: Any = None           # 4x4; None -> default_world_from_camera(center)
    center: tuple[float, float] = (0.0, 0.0)
    camera_height: float = 2.0
    camera_tilt: float = math.radians(5.0)
    robots: tuple[RobotTag, ...] | None = None   # None -> robot i carries tag i, default mount
    robot_size: tuple[float, float, float] = ROBOT_SIZE
    reference_tag: tuple[int, float, tuple[float, float, float]] | None = (20, 0.30, (-0.7, -0.45, 0.0))
    blur_sigma: float = 0.6
    read_noise: float = 1.5
    shot_noise: float = 0.05
    exposure_jitter: float = 0.05
    exposure_time: float = 0.010
    vignetting: float = 0.15
    texels_per_cell: int = 8
    noise_bank: int = 4

    def __post_init__(self) -> None:
        for k in ("camera_height", "blur_sigma", "read_noise", "shot_noise", "exposure_jitter", "exposure_time", "vignetting"):
            v = getattr(self, k)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ParameterError(f"render.{k}", v, "must be a finite number >= 0")
        if self.camera_height <= 0:
            raise ParameterError("render.camera_height", self.camera_height, "must be > 0")
        if isinstance(self.noise_bank, bool) or not isinstance(self.noise_bank, int) or self.noise_bank < 0:
            raise ParameterError("render.noise_bank", self.noise_bank, "must be an integer >= 0 (0: fresh noise every frame)")


def _patch_homography(Kc: np.ndarray, camera_from_patch: np.ndarray, size_m: tuple[float, float],
                      size_px: tuple[int, int]) -> np.ndarray:
    """Homography from texture pixels (centre at integers) of a planar patch to canvas pixels.

    The patch frame is a tag-like frame: x along texture columns, y along rows, z into the patch,
    origin at the patch centre; the texture spans ``size_m`` = (width, height) metres.
    """
    W, H = size_m
    w, h = size_px
    A = np.array([[W / w, 0.0, 0.5 * W / w - 0.5 * W], [0.0, H / h, 0.5 * H / h - 0.5 * H], [0.0, 0.0, 1.0]])
    M = camera_from_patch[:3, [0, 1, 3]]
    return Kc @ M @ A


class OverheadRenderer:
    """Draws greyscale uint8 frames of the scene for given robot poses."""

    def __init__(self, n_robots: int, options: RenderOptions | None = None, rng: np.random.Generator | None = None) -> None:
        if isinstance(n_robots, bool) or not isinstance(n_robots, (int, np.integer)) or n_robots < 1:
            raise ParameterError("n_robots", n_robots, "must be an integer >= 1")
        o = options or RenderOptions()
        self.options = o
        self.camera = o.camera
        if o.world_from_camera is None:
            T = default_world_from_camera(o.center, o.camera_height, o.camera_tilt)
        else:
            from snpd.vision import check_transform
            T = check_transform("render.world_from_camera", o.world_from_camera)
        self.world_from_camera = T
        self.camera_from_world = np.linalg.inv(T)
        robots = o.robots or tuple(RobotTag(f"robot{i}", i) for i in range(n_robots))
        if len(robots) != n_robots:
            raise ParameterError("render.robots", len(robots), f"must list {n_robots} robots")
        self.robots = tuple(robots)
        rng = rng if rng is not None else np.random.default_rng(0)
        self._setup_canvas()
        self._tag_tex = {r.tag_id: tag_image(r.tag_id, o.texels_per_cell).astype(np.float32) / 255.0 * 0.82 + 0.06
                         for r in self.robots}
        self._top_tex = self._make_top_texture()
        self.background = self._render_background(rng)
        L, Wd, _ = o.robot_size
        h = max(r.mount.height for r in self.robots)
        self._box_corners = np.array([[sx * 0.5 * L, sy * 0.5 * Wd, z] for z in (0.0, h) for sx, sy in
                                      ((1, 1), (-1, 1), (-1, -1), (1, -1))])
        # OpenCV's own kernel size for a float image (GaussianBlur with ksize (0, 0)), made explicit so
        # the whole-frame and region renderers blur alike
        self._ksize = (int(round(o.blur_sigma * 8 + 1)) | 1) if o.blur_sigma > 0 else 1
        self._work = self.background.copy()
        self._KcCw = self.Kc @ self.camera_from_world[:3]
        self._cam_pos = self.world_from_camera[:3, 3].copy()
        self._setup_fast()
        self._clean = self._optics(self.background.copy())   # the static scene through the lens
        self._frame, self._pasted = self._clean.copy(), []    # the region renderer's output buffer
        self._bank = None
        if o.noise_bank > 0:
            H, W = self.camera.height, self.camera.width
            self._bank = rng.standard_normal((o.noise_bank + 1) * H * W, dtype=np.float32)

    # ---- static parts ----------------------------------------------------------------------
    def _setup_canvas(self) -> None:
        cam = self.camera
        W, H = cam.width, cam.height
        u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
        xn = cam.undistort_pixels(np.stack([u, v], axis=-1))
        pu = cam.fx * xn[..., 0] + cam.cx
        pv = cam.fy * xn[..., 1] + cam.cy
        ox = int(math.ceil(max(0.0, -pu.min()))) + 2
        oy = int(math.ceil(max(0.0, -pv.min()))) + 2
        self.canvas_size = (int(math.ceil(pu.max())) + ox + 3, int(math.ceil(pv.max())) + oy + 3)
        self.offset = (ox, oy)
        self.Kc = cam.K.copy()
        self.Kc[0, 2] += ox
        self.Kc[1, 2] += oy
        self.map_x = (pu + ox).astype(np.float32)
        self.map_y = (pv + oy).astype(np.float32)
        r2 = ((u - cam.cx) / cam.fx) ** 2 + ((v - cam.cy) / cam.fy) ** 2
        self.vignette = (1.0 - self.options.vignetting * r2 / r2.max()).astype(np.float32)

    def _make_top_texture(self) -> np.ndarray:
        L, Wd, _ = self.options.robot_size
        tex = np.full((int(Wd * 400), int(L * 400)), 0.17, np.float32)  # 2.5 mm texels, dark plate
        cv2.rectangle(tex, (0, 0), (tex.shape[1] - 1, tex.shape[0] - 1), 0.28, 6)
        return tex

    def _warp(self, canvas: np.ndarray, tex: np.ndarray, camera_from_patch: np.ndarray, size_m: tuple[float, float],
              Kc: np.ndarray | None = None) -> None:
        """Warp a planar texture into ``canvas``; ``Kc`` (default: the full canvas's) may be shifted
        so that ``canvas`` is a sub-rectangle of the canvas."""
        Hm = _patch_homography(self.Kc if Kc is None else Kc, camera_from_patch, size_m, (tex.shape[1], tex.shape[0]))
        h, w = tex.shape
        corners = np.array([[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, h - 0.5, 1], [-0.5, h - 0.5, 1]]) @ Hm.T
        if np.any(corners[:, 2] <= 0):
            return
        pts = corners[:, :2] / corners[:, 2:]
        x0, y0 = np.floor(pts.min(axis=0)).astype(int) - 1
        x1, y1 = np.ceil(pts.max(axis=0)).astype(int) + 2
        x0, y0 = max(x0, 0), max(y0, 0)
        x1, y1 = min(x1, canvas.shape[1]), min(y1, canvas.shape[0])
        if x1 <= x0 or y1 <= y0:
            return
        Ht = np.array([[1.0, 0, -x0], [0, 1.0, -y0], [0, 0, 1.0]]) @ Hm
        roi = np.ascontiguousarray(canvas[y0:y1, x0:x1])
        roi = cv2.warpPerspective(tex, Ht, (x1 - x0, y1 - y0), dst=roi, flags=cv2.INTER_LINEAR,
                                  borderMode=cv2.BORDER_TRANSPARENT)
        canvas[y0:y1, x0:x1] = roi

    def _render_background(self, rng: np.random.Generator) -> np.ndarray:
        o = self.options
        cw, ch = self.canvas_size
        # floor: 0.5 m light-grey tiles with grout and a low-contrast mottled texture (4 mm texels)
        span = 2.0 * o.camera_height * max(self.camera.width, self.camera.height) / self.camera.fx + 1.0
        n = int(span / 0.004)
        noise = rng.standard_normal((n // 16 + 1, n // 16 + 1)).astype(np.float32)
        floor = cv2.resize(noise, (n, n), interpolation=cv2.INTER_CUBIC) * 0.04 + 0.55
        floor += rng.standard_normal((n, n)).astype(np.float32) * 0.015
        step = int(0.5 / 0.004)
        floor[::step, :] = 0.35
        floor[:, ::step] = 0.35
        floor = cv2.GaussianBlur(floor, (0, 0), 0.7)
        canvas = np.zeros((ch, cw), np.float32)
        cx, cy = o.center
        floor_T = planar_to_matrix((cx, cy, 0.0))
        floor_T[:3, :3] = floor_T[:3, :3] @ FACE_UP
        self._warp(canvas, floor, self.camera_from_world @ floor_T, (n * 0.004, n * 0.004))
        if o.reference_tag is not None:
            rid, rsize, rpose = o.reference_tag
            T = planar_to_matrix(rpose, z=0.0)
            T[:3, :3] = T[:3, :3] @ FACE_UP
            tex = tag_image(int(rid), o.texels_per_cell).astype(np.float32) / 255.0 * 0.82 + 0.06
            self._warp(canvas, tex, self.camera_from_world @ T, (rsize * 1.25, rsize * 1.25))
        return canvas

    # ---- per frame -----------------------------------------------------------------------------
    def _draw_robot(self, canvas: np.ndarray, robot: RobotTag, pose: np.ndarray, Kc: np.ndarray | None = None) -> None:
        Kc = self.Kc if Kc is None else Kc
        L, Wd, Hb = self.options.robot_size
        h = robot.mount.height
        T = planar_to_matrix(pose)
        cw = self.camera_from_world
        # visible side faces as flat-shaded polygons
        xs, ys = 0.5 * L, 0.5 * Wd
        base = np.array([[xs, ys], [-xs, ys], [-xs, -ys], [xs, -ys]])
        cam_pos = self.world_from_camera[:3, 3]
        for k in range(4):
            a, b = base[k], base[(k + 1) % 4]
            quad = np.array([[a[0], a[1], 0], [b[0], b[1], 0], [b[0], b[1], h], [a[0], a[1], h]])
            wq = quad @ T[:3, :3].T + T[:3, 3]
            normal = T[:3, :3] @ np.array([*(0.5 * (a + b)), 0.0])
            if normal @ (cam_pos - wq.mean(axis=0)) <= 0:
                continue
            cq = wq @ cw[:3, :3].T + cw[:3, 3]
            px = cq @ Kc.T
            px = px[:, :2] / px[:, 2:]
            shade = 0.10 + 0.06 * (k % 2)
            cv2.fillConvexPoly(canvas, np.round(px * 16).astype(np.int32), shade, lineType=cv2.LINE_8, shift=4)
        top = T.copy()
        top[:3, :3] = T[:3, :3] @ FACE_UP
        top[:3, 3] = T[:3, :3] @ np.array([0.0, 0.0, h]) + T[:3, 3]
        self._warp(canvas, self._top_tex, cw @ top, (L, Wd), Kc)
        tagT = T @ robot_to_tag_matrix(robot.mount)
        self._warp(canvas, self._tag_tex[robot.tag_id], cw @ tagT, (robot.tag_size * 1.25, robot.tag_size * 1.25), Kc)

    # ---- per frame, fast path ------------------------------------------------------------------
    def _setup_fast(self) -> None:
        """Per-robot constants of :meth:`_draw_fast` (the same geometry as :meth:`_draw_robot`)."""
        o = self.options
        L, Wd, _ = o.robot_size
        xs, ys = 0.5 * L, 0.5 * Wd
        base = np.array([[xs, ys], [-xs, ys], [-xs, -ys], [xs, -ys]])
        self._fast = []
        for rob in self.robots:
            h = rob.mount.height
            quads, faces = [], []
            for k in range(4):
                a, b = base[k], base[(k + 1) % 4]
                quads += [[a[0], a[1], 0, 1], [b[0], b[1], 0, 1], [b[0], b[1], h, 1], [a[0], a[1], h, 1]]
                n = 0.5 * (a + b)                      # outward normal (robot frame, horizontal) ...
                faces.append((float(n[0]), float(n[1]), float(n @ n), 0.10 + 0.06 * (k % 2)))  # ... and n . centre
            top = np.eye(4)
            top[:3, :3] = FACE_UP
            top[:3, 3] = (0.0, 0.0, h)
            Gs, texs, corners = [], [], []
            for T, tex, size in ((top, self._top_tex, (L, Wd)),
                                 (robot_to_tag_matrix(rob.mount), self._tag_tex[rob.tag_id], (rob.tag_size * 1.25,) * 2)):
                W, H = size
                w, hh = tex.shape[1], tex.shape[0]
                A = np.array([[W / w, 0.0, 0.5 * W / w - 0.5 * W], [0.0, H / hh, 0.5 * H / hh - 0.5 * H], [0.0, 0.0, 1.0]])
                tc = np.array([[-0.5, -0.5, 1], [w - 0.5, -0.5, 1], [w - 0.5, hh - 0.5, 1], [-0.5, hh - 0.5, 1]], dtype=float).T
                G = T[:, [0, 1, 3]] @ A               # texture pixel -> robot frame (homogeneous)
                Gs.append(G)
                texs.append(tex)
                corners.append(G @ tc)                # the texture's corners in the robot frame
            X = np.concatenate([np.array(quads, dtype=float).T, *corners], axis=1)   # (4, 24)
            self._fast.append((X, np.concatenate(Gs, axis=1), tuple(texs), tuple(faces)))
        # canvas pixel -> output pixel, for the output rectangle a canvas rectangle maps to
        cw, ch = self.canvas_size
        gu, gv = np.meshgrid(np.arange(cw, dtype=float), np.arange(ch, dtype=float))
        xn = np.stack([(gu - self.Kc[0, 2]) / self.Kc[0, 0], (gv - self.Kc[1, 2]) / self.Kc[1, 1]], axis=-1)
        px = self.camera.normalized_to_pixels(xn)
        self._inv_map = np.ascontiguousarray(np.moveaxis(px, -1, 0))   # (2, ch, cw)

    def _projection(self, pose: np.ndarray) -> np.ndarray:
        """``Kc cT_w wT_robot`` (3x4) of a planar robot pose."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        T = np.array([[c, -s, 0.0, pose[0]], [s, c, 0.0, pose[1]], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        return self._KcCw @ T

    def _draw_fast(self, canvas: np.ndarray, i: int, pose: np.ndarray, P: np.ndarray, Q: np.ndarray, px: np.ndarray,
                   ox: int = 0, oy: int = 0) -> None:
        """:meth:`_draw_robot` of robot ``i`` at ``pose`` into ``canvas`` whose pixel (0, 0) is canvas
        pixel ``(ox, oy)``; ``P`` is :meth:`_projection`, ``Q = P X`` and ``px`` its pixels (2, 24)."""
        X, G, texs, faces = self._fast[i]
        # visible side faces: normal . (camera - face centre) > 0, in the robot frame
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = self._cam_pos[0] - pose[0], self._cam_pos[1] - pose[1]
        cx, cy = c * dx + s * dy, -s * dx + c * dy
        pts = None
        for k, (nx, ny, nc, shade) in enumerate(faces):
            if nx * cx + ny * cy - nc > 0:
                if pts is None:
                    q = px[:, :16].T - (ox, oy)
                    pts = np.round(q * 16).astype(np.int32)
                cv2.fillConvexPoly(canvas, pts[4 * k:4 * k + 4], shade, lineType=cv2.LINE_8, shift=4)
        Hs = P @ G
        ch, cw = canvas.shape
        us, vs, zs = px[0, 16:].tolist(), px[1, 16:].tolist(), Q[2, 16:].tolist()  # the two patches' corners
        for j in range(2):
            if min(zs[4 * j:4 * j + 4]) <= 0:
                continue
            pu, pv = us[4 * j:4 * j + 4], vs[4 * j:4 * j + 4]
            a0, b0 = max(int(math.floor(min(pu))) - ox - 1, 0), max(int(math.floor(min(pv))) - oy - 1, 0)
            a1, b1 = min(int(math.ceil(max(pu))) - ox + 2, cw), min(int(math.ceil(max(pv))) - oy + 2, ch)
            if a1 <= a0 or b1 <= b0:
                continue
            Hm = Hs[:, 3 * j:3 * j + 3].copy()
            Hm[0] -= (a0 + ox) * Hm[2]
            Hm[1] -= (b0 + oy) * Hm[2]
            roi = np.ascontiguousarray(canvas[b0:b1, a0:a1])
            roi = cv2.warpPerspective(texs[j], Hm, (a1 - a0, b1 - b0), dst=roi, flags=cv2.INTER_LINEAR,
                                      borderMode=cv2.BORDER_TRANSPARENT)
            canvas[b0:b1, a0:a1] = roi

    def _sub_poses(self, i: int, pose: np.ndarray, vel: np.ndarray | None) -> list[np.ndarray]:
        """Poses over the exposure: one, or up to 8 sub-exposures when the robot moves (motion blur)."""
        o = self.options
        if vel is None or o.exposure_time <= 0:
            return [pose]
        # image-plane blur length in pixels (approximate: at the tag's depth)
        depth = self.world_from_camera[2, 3] - self.robots[i].mount.height
        blur_px = (math.hypot(vel[0], vel[1]) + abs(vel[2]) * 0.2) * o.exposure_time * self.camera.fx / depth
        n_sub = int(min(8, max(1, math.ceil(blur_px * 2))))
        if n_sub == 1:
            return [pose]
        return [pose + vel * s * o.exposure_time for s in np.linspace(-0.5, 0.5, n_sub)]

    def _prepare(self, poses: Any, velocities: Any) -> tuple[np.ndarray, list[list[np.ndarray]], np.ndarray]:
        if poses is None:  # the empty scene (calibration)
            poses = np.zeros((0, 3))
        else:
            poses = np.asarray(poses, dtype=float).reshape(len(self.robots), 3)
        if not np.all(np.isfinite(poses)):
            raise ParameterError("poses", poses, "must be finite")
        vels = None if velocities is None else np.asarray(velocities, dtype=float).reshape(-1, 3)
        cam_pos = self.world_from_camera[:3, 3]
        order = np.argsort(-np.hypot(poses[:, 0] - cam_pos[0], poses[:, 1] - cam_pos[1]))
        subs = [self._sub_poses(i, poses[i], None if vels is None else vels[i]) for i in range(len(poses))]
        return poses, subs, order

    def _optics(self, canvas: np.ndarray) -> np.ndarray:
        """Lens distortion (remap), optical blur and vignetting of a whole canvas: float32 (H, W)."""
        img = cv2.remap(canvas, self.map_x, self.map_y, cv2.INTER_LINEAR)
        if self.options.blur_sigma > 0:
            img = cv2.GaussianBlur(img, (self._ksize, self._ksize), self.options.blur_sigma)
        img *= self.vignette
        return img

    def _render_reference(self, subs: list[list[np.ndarray]], order: np.ndarray) -> np.ndarray:
        """The whole-frame reference renderer: every robot drawn onto a copy of the full canvas, the
        full canvas remapped and blurred."""
        n = len(self.robots)
        canvas = self.background.copy()
        for i in order:
            if len(subs[i]) == 1:
                self._draw_robot(canvas, self.robots[i], subs[i][0])
                continue
            acc = np.zeros_like(canvas)
            for p in subs[i]:
                layer = canvas.copy()
                self._draw_robot(layer, self.robots[i], p)
                acc += layer
            canvas = acc / len(subs[i])
        return self._optics(canvas)

    def _output_rect(self, rect: tuple[int, int, int, int]) -> tuple[int, int, int, int] | None:
        """Output-image rectangle of the pixels whose value depends on canvas pixels in ``rect``
        (bilinear remap: canvas x in (x0 - 1, x1)): the bounding box of the distorted image of that
        region's boundary, plus 2 px, clipped to the image."""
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

    def _render_regions(self, subs: list[list[np.ndarray]], order: np.ndarray) -> np.ndarray:
        """The fast renderer, equal to :meth:`_render_reference` up to float round-off (tested): each
        robot is drawn only inside its canvas rectangle (the bounding box of its box and tag over the
        exposure), and only the output pixels that depend on those rectangles are remapped, blurred
        and vignetted; every other pixel is the pre-rendered static scene through the same lens.
        Returns the renderer's own buffer, valid until the next call."""
        out = self._frame  # the static scene except where the previous frame pasted its regions
        for u0, v0, u1, v1 in self._pasted:
            out[v0:v1, u0:u1] = self._clean[v0:v1, u0:u1]
        self._pasted = []
        work = self._work
        cw, ch = self.canvas_size
        rects = []
        for i in order:
            X = self._fast[i][0]
            proj = []
            for p in subs[i]:
                P = self._projection(p)
                Q = P @ X
                proj.append((p, P, Q, Q[:2] / Q[2]))
            zmin = min(float(q[2][2].min()) for q in proj)
            if zmin <= 1e-6:
                x0, y0, x1, y1 = 0, 0, cw, ch  # a point behind the camera: the whole canvas
            else:
                lo = np.min([q[3].min(axis=1) for q in proj], axis=0).tolist() if len(proj) > 1 else proj[0][3].min(axis=1).tolist()
                hi = np.max([q[3].max(axis=1) for q in proj], axis=0).tolist() if len(proj) > 1 else proj[0][3].max(axis=1).tolist()
                x0, y0 = max(int(math.floor(lo[0])) - 3, 0), max(int(math.floor(lo[1])) - 3, 0)
                x1, y1 = min(int(math.ceil(hi[0])) + 4, cw), min(int(math.ceil(hi[1])) + 4, ch)
                if x1 <= x0 or y1 <= y0:
                    continue
            if len(proj) == 1:
                self._draw_fast(work, i, *proj[0])
            else:  # motion blur: the mean of the sub-exposures, over this robot's rectangle
                view = work[y0:y1, x0:x1]
                acc = np.zeros_like(view)
                for p, P, Q, px in proj:
                    layer = view.copy()
                    self._draw_fast(layer, i, p, P, Q, px, x0, y0)
                    acc += layer
                view[...] = acc / len(proj)
            rects.append((x0, y0, x1, y1))
        sigma, R = self.options.blur_sigma, self._ksize // 2
        W, H = self.camera.width, self.camera.height
        for rect in rects:
            keep = self._output_rect(rect)
            if keep is None:
                continue
            u0, v0, u1, v1 = keep
            e0, f0, e1, f1 = max(u0 - R, 0), max(v0 - R, 0), min(u1 + R, W), min(v1 + R, H)
            patch = cv2.remap(work, self.map_x[f0:f1, e0:e1], self.map_y[f0:f1, e0:e1], cv2.INTER_LINEAR)
            if sigma > 0:
                patch = cv2.GaussianBlur(patch, (self._ksize, self._ksize), sigma)
            out[v0:v1, u0:u1] = patch[v0 - f0:v1 - f0, u0 - e0:u1 - e0] * self.vignette[v0:v1, u0:u1]
            self._pasted.append(keep)
        for x0, y0, x1, y1 in rects:
            work[y0:y1, x0:x1] = self.background[y0:y1, x0:x1]
        return out

    def _noise_field(self, rng: np.random.Generator) -> np.ndarray:
        """Standard normal noise ``(H, W)`` float32: fresh (``noise_bank`` 0), or a contiguous window at
        a random offset into a pre-drawn bank of ``noise_bank`` frames of i.i.d. normals."""
        H, W = self.camera.height, self.camera.width
        if self._bank is None:
            return rng.standard_normal((H, W), dtype=np.float32)
        k = int(rng.integers(self._bank.size - H * W + 1))
        return self._bank[k:k + H * W].reshape(H, W)

    def sensor_draws(self, rng: np.random.Generator | None) -> tuple[float, np.ndarray | None]:
        """The random parts of one frame's sensor model, drawn from ``rng`` in a fixed order: the
        exposure gain ``g`` and the standard normal field ``z`` (None: noise-free)."""
        o = self.options
        if rng is None:
            return 1.0, None
        gain = float(np.exp(o.exposure_jitter * rng.standard_normal()))
        if o.read_noise == 0 and o.shot_noise == 0:
            return gain, None
        return gain, self._noise_field(rng)

    def apply_sensor(self, img: np.ndarray, draws: tuple[float, np.ndarray | None]) -> np.ndarray:
        """Exposure, read + shot noise and rounding to 8 bits of a float image (read only):
        ``DN = 255 g I + sqrt(read^2 + shot * 255 g I) z``, ``z ~ N(0, 1)`` per pixel."""
        o = self.options
        gain, z = draws
        scale = 255.0 * gain
        if z is None:
            return cv2.convertScaleAbs(img, alpha=scale)  # round, saturate (img >= 0)
        if o.shot_noise == 0:
            return cv2.addWeighted(img, scale, z, float(o.read_noise), 0.0, dtype=cv2.CV_8U)
        # sigma = sqrt(read^2 + shot * DN) = sqrt(b) * sqrt(I + read^2 / b), b = shot * 255 g (I >= 0)
        b = float(o.shot_noise) * scale
        sigma = cv2.add(img, float(o.read_noise) ** 2 / b)
        cv2.sqrt(sigma, dst=sigma)
        cv2.multiply(sigma, z, dst=sigma, scale=b ** 0.5)
        return cv2.addWeighted(img, scale, sigma, 1.0, 0.0, dtype=cv2.CV_8U)  # DN + noise, rounded and saturated

    def _sensor(self, img: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        return self.apply_sensor(img, self.sensor_draws(rng))

    def render_clean(self, poses: Any, velocities: Any = None, *, reference: bool = False, copy: bool = True) -> np.ndarray:
        """The frame before the sensor model: float32 intensities (H, W) through lens, blur and
        vignetting. With ``copy=False`` the region renderer's own buffer is returned (valid until the
        next call)."""
        poses, subs, order = self._prepare(poses, velocities)
        if reference:
            return self._render_reference(subs, order)
        img = self._render_regions(subs, order)
        return img.copy() if copy else img

    def render(self, poses: Any, velocities: Any = None, rng: np.random.Generator | None = None, *,
               reference: bool = False) -> np.ndarray:
        """A greyscale uint8 frame for robot poses ``(n, 3)`` (None: no robots); ``velocities`` ``(n, 3)`` (world-frame
        d/dt of the poses) adds motion blur over the exposure; ``rng`` adds noise and exposure
        jitter (without it the frame is noise-free).

        ``reference=True`` draws the whole frame (the original, slower renderer); the default draws
        only the robots' regions onto the pre-rendered static scene, with the same result up to
        float round-off (tested).
        """
        return self._sensor(self.render_clean(poses, velocities, reference=reference, copy=False), rng)

    def project_points(self, world_points: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates of world points ``(..., 3)`` in the output image."""
        P = np.asarray(world_points, dtype=float) @ self.camera_from_world[:3, :3].T + self.camera_from_world[:3, 3]
        return self.camera.project(P)


class RenderedCamera:
    """Camera-in-the-loop measurement with the :class:`snpd.sim.measurement.ModelCamera` interface.

    ``detector`` is a :class:`TagDetector` (full-frame search on every frame) or a
    :class:`~snpd.vision.track.TagTracker` (regions of interest; the default of
    :func:`make_rendered_camera`).
    ``frame(true_poses)`` renders the frame exposed now, detects and localizes it, and returns the
    measurement of the frame exposed ``latency_frames`` earlier as ``(poses (n, 3), valid)``; valid is
    False for frames not yet delivered, dropped frames, and frames where any robot was not found.

    ``pipeline`` (with ``latency_frames >= 1``): the sensor model (its random draws are taken here, in
    order), detection and localization of a frame run on one worker thread while the caller goes on
    (the AprilTag library and OpenCV release the GIL), as a real camera pipeline does; the frame's measurement is waited for only when it is due, so the
    results are exactly those of the sequential camera (every frame is still rendered, detected and
    localized, in order, by the same objects). ``last_image`` and ``last_result`` wait for pending
    frames.
    """

    def __init__(self, renderer: OverheadRenderer, localizer: Localizer, detector: TagDetector | TagTracker,
                 rng: np.random.Generator, rate: float = 30.0, latency_frames: int = 2,
                 drop_probability: float = 0.0, pipeline: bool = False) -> None:
        if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
            raise ParameterError("camera.rate", rate, "must be a finite number > 0 (Hz)")
        if isinstance(latency_frames, bool) or not isinstance(latency_frames, int) or latency_frames < 0:
            raise ParameterError("camera.latency_frames", latency_frames, "must be an integer >= 0")
        if not (isinstance(drop_probability, (int, float)) and 0 <= drop_probability < 1):
            raise ParameterError("camera.drop_probability", drop_probability, "must be in [0, 1)")
        if not isinstance(pipeline, bool):
            raise ParameterError("render.pipeline", pipeline, "must be true or false")
        self.renderer, self.localizer, self.detector = renderer, localizer, detector
        self.rng, self.rate, self.latency_frames, self.drop_probability = rng, float(rate), latency_frames, float(drop_probability)
        self.pipeline = pipeline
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
        img = self.renderer.apply_sensor(clean, draws)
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
            draws = self.renderer.sensor_draws(self.rng)  # on this thread: the same random stream as sequentially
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


def make_rendered_camera(n_robots: int, rng: np.random.Generator, rate: float = 30.0, latency_frames: int = 2,
                         drop_probability: float = 0.0, *, render: RenderOptions | None = None,
                         world_from_camera: str | Any = "calibrate", calibration_frames: int = 30,
                         detector: dict[str, Any] | None = None, checks: Checks | None = None,
                         center: Sequence[float] | None = None, camera_height: float | None = None,
                         tracking: bool = True, pipeline: bool = False) -> RenderedCamera:
    """The rendered overhead camera for ``n_robots`` robots (robot i carries tag i).

    ``world_from_camera``: ``"calibrate"`` (default: estimated from ``calibration_frames`` rendered
    frames of the floor reference tag, as ``snpd calibrate`` does on a real camera), ``"true"`` (the
    renderer's exact pose), or a 4x4 matrix. ``center`` moves the camera over another floor point
    (and the default reference tag with it); ``camera_height`` overrides the 2.0 m default (the
    paper's circle with a follower 0.6 m behind needs about 3 m to stay in view).
    ``detector`` holds :class:`TagDetector` keyword arguments. ``tracking`` (default True) detects the
    robots' tags in regions of interest predicted from the previous frame
    (:class:`~snpd.vision.track.TagTracker`: the same detections as a full-frame search, several
    times faster); False searches every full frame. ``pipeline=True`` runs the sensor model,
    detection and localization of each frame on a worker thread while the loop goes on (identical
    results, see :class:`RenderedCamera`); off by default: on the shared 2-core machine it was not
    faster (docs/benchmarks_twin.md). Unknown keywords raise ``TypeError``.
    """
    if not isinstance(tracking, bool):
        raise ParameterError("render.tracking", tracking, "must be true or false")
    opts = render or RenderOptions()
    if center is not None:
        ref = opts.reference_tag
        if ref is not None and render is None:
            ref = (ref[0], ref[1], (ref[2][0] + center[0], ref[2][1] + center[1], ref[2][2]))
        opts = replace(opts, center=(float(center[0]), float(center[1])), reference_tag=ref)
    if camera_height is not None:
        opts = replace(opts, camera_height=camera_height)
    renderer = OverheadRenderer(n_robots, opts, rng)
    det = TagDetector(**(detector or {}))
    if isinstance(world_from_camera, str):
        if world_from_camera == "true":
            wTc = renderer.world_from_camera
        elif world_from_camera == "calibrate":
            if opts.reference_tag is None:
                raise ParameterError("world_from_camera", world_from_camera, "needs a reference tag in the render options")
            rid, rsize, rpose = opts.reference_tag
            frames = [det.detect(renderer.render(None, None, rng)) for _ in range(calibration_frames)]
            wTc = calibrate_world_from_camera(frames, renderer.camera, rid, rsize, rpose).world_from_camera
        else:
            raise ParameterError("world_from_camera", world_from_camera, "must be 'calibrate', 'true' or a 4x4 matrix")
    else:
        wTc = world_from_camera
    loc = Localizer(renderer.camera, wTc, renderer.robots, checks)
    finder = TagTracker(det, tag_ids=[r.tag_id for r in renderer.robots]) if tracking else det
    return RenderedCamera(renderer, loc, finder, rng, rate, latency_frames, drop_probability, pipeline)


def render_frame(poses: Any, options: RenderOptions | None = None, rng: np.random.Generator | None = None,
                 velocities: Any = None) -> tuple[np.ndarray, dict[str, Any]]:
    """Render one frame for robot poses ``(n, 3)``; returns ``(image uint8 (H, W), camera_info)``.

    For repeated frames build an :class:`OverheadRenderer` once (the floor is drawn at construction).
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    r = OverheadRenderer(poses.shape[0], options, np.random.default_rng(0))
    return r.render(poses, velocities, rng), r.camera.camera_info()
