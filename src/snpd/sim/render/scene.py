"""The rendered camera's scene: :class:`OverheadRenderer` draws greyscale frames for robot poses.

Every frame is drawn from the true poses -- a textured floor with a reference tag, each robot as a
TurtleBot3 Waffle Pi-sized box with its official tag36h11 image on top -- through the camera's lens
(:mod:`~snpd.sim.render.lens`: distortion, optical blur, vignetting), with motion blur over the
exposure, and through its sensor (:mod:`~snpd.sim.render.sensor`: exposure jitter, read and shot
noise, 8 bits). What it draws, and the defaults' sources: :mod:`~snpd.sim.render.options`.

The static scene is drawn and passed through the lens once, at construction; each frame redraws,
remaps and blurs only the robots' regions on it, which equals rendering the whole frame up to
float32 round-off (tested against a whole-frame renderer, tests/vision/reference_renderer.py;
speed in ``benchmarks/twin.py``, ``docs/benchmarks_twin.md``).
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from snpd.checks import integer
from snpd.errors import ParameterError
from snpd.sim.render.lens import Lens
from snpd.sim.render.options import RenderOptions, default_world_from_camera
from snpd.sim.render.sensor import Sensor
from snpd.vision import RobotTag, check_transform, planar_to_matrix, tag_image
from snpd.vision.localize import FACE_UP, robot_to_tag_matrix

__all__ = ["OverheadRenderer", "render_frame"]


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
    """Draws greyscale uint8 frames of the scene for given robot poses.

    ``rng`` draws the floor's texture and the sensor's noise bank at construction (default: a
    generator seeded 0); each frame's noise comes from the generator given to :meth:`render`.
    """

    def __init__(self, n_robots: int, options: RenderOptions | None = None, rng: np.random.Generator | None = None) -> None:
        n_robots = integer("n_robots", n_robots, 1)
        o = options if options is not None else RenderOptions()
        if not isinstance(o, RenderOptions):
            raise ParameterError("render", o, "must be a RenderOptions")
        self.options = o
        self.camera = o.camera
        if o.world_from_camera is None:
            T = default_world_from_camera(o.center, o.camera_height, o.camera_tilt)
        else:
            T = check_transform("render.world_from_camera", o.world_from_camera)
        self.world_from_camera = T
        self.camera_from_world = np.linalg.inv(T)
        robots = o.robots or tuple(RobotTag(f"robot{i}", i) for i in range(n_robots))
        if len(robots) != n_robots:
            raise ParameterError("render.robots", len(robots), f"must list {n_robots} robots")
        self.robots = tuple(robots)
        rng = rng if rng is not None else np.random.default_rng(0)
        self.lens = Lens(self.camera, o.blur_sigma, o.vignetting)
        self._tag_tex = {r.tag_id: tag_image(r.tag_id, o.texels_per_cell).astype(np.float32) / 255.0 * 0.82 + 0.06
                         for r in self.robots}
        self._top_tex = self._make_top_texture()
        self.background = self._render_background(rng)   # the static scene on the canvas
        self._work = self.background.copy()
        self._KcCw = self.lens.Kc @ self.camera_from_world[:3]
        self._cam_pos = self.world_from_camera[:3, 3].copy()
        self._setup_robots()
        self._clean = self.lens.image(self.background)   # the static scene through the lens
        self._frame, self._pasted = self._clean.copy(), []      # the region renderer's output buffer
        self.sensor = Sensor((self.camera.height, self.camera.width), read_noise=o.read_noise, shot_noise=o.shot_noise,
                             exposure_jitter=o.exposure_jitter, noise_bank=o.noise_bank, rng=rng)

    # ---- the static scene ------------------------------------------------------------------------
    def _make_top_texture(self) -> np.ndarray:
        L, Wd, _ = self.options.robot_size
        tex = np.full((int(Wd * 400), int(L * 400)), 0.17, np.float32)  # 2.5 mm texels, dark plate
        cv2.rectangle(tex, (0, 0), (tex.shape[1] - 1, tex.shape[0] - 1), 0.28, 6)
        return tex

    def _warp(self, canvas: np.ndarray, tex: np.ndarray, camera_from_patch: np.ndarray, size_m: tuple[float, float]) -> None:
        """Warp a planar texture of ``size_m`` metres at ``camera_from_patch`` into the whole ``canvas``."""
        Hm = _patch_homography(self.lens.Kc, camera_from_patch, size_m, (tex.shape[1], tex.shape[0]))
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
        cw, ch = self.lens.canvas_size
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

    # ---- the robots, per frame ---------------------------------------------------------------------
    def _setup_robots(self) -> None:
        """Per-robot constants of :meth:`_draw_robot`: the box's side faces (corners, outward normals,
        shades) and its top plate and tag as textures with their corners, in the robot frame."""
        o = self.options
        L, Wd, _ = o.robot_size
        xs, ys = 0.5 * L, 0.5 * Wd
        base = np.array([[xs, ys], [-xs, ys], [-xs, -ys], [xs, -ys]])
        self._robot_geometry = []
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
            self._robot_geometry.append((X, np.concatenate(Gs, axis=1), tuple(texs), tuple(faces)))

    def _projection(self, pose: np.ndarray) -> np.ndarray:
        """``Kc cT_w wT_robot`` (3x4) of a planar robot pose."""
        c, s = math.cos(pose[2]), math.sin(pose[2])
        T = np.array([[c, -s, 0.0, pose[0]], [s, c, 0.0, pose[1]], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
        return self._KcCw @ T

    def _draw_robot(self, canvas: np.ndarray, i: int, pose: np.ndarray, P: np.ndarray, Q: np.ndarray, px: np.ndarray,
                    ox: int = 0, oy: int = 0) -> None:
        """Robot ``i`` at ``pose`` (its visible side faces flat-shaded, its top plate and tag warped)
        into ``canvas``, whose pixel (0, 0) is canvas pixel ``(ox, oy)``; ``P`` is :meth:`_projection`,
        ``Q = P X`` of the robot's corners ``X`` and ``px`` their pixels (2, 24)."""
        _, G, texs, faces = self._robot_geometry[i]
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

    def _prepare(self, poses: Any, velocities: Any) -> tuple[list[list[np.ndarray]], np.ndarray]:
        """Each robot's poses over the exposure (:meth:`_sub_poses`) and the order to draw them in:
        the farthest from the camera first, so that nearer robots hide farther ones."""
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
        return subs, order

    def _render_regions(self, subs: list[list[np.ndarray]], order: np.ndarray) -> np.ndarray:
        """The frame through the lens, rendered by regions: each robot is drawn only inside its canvas
        rectangle (the bounding box of its box and tag over the exposure), and only the output pixels
        that depend on those rectangles are remapped, blurred and vignetted; every other pixel is the
        pre-rendered static scene through the same lens. This equals drawing every robot on the whole
        canvas and passing it through the lens, up to float32 round-off (tested). Returns the
        renderer's own buffer, valid until the next call."""
        out = self._frame  # the static scene except where the previous frame pasted its regions
        for u0, v0, u1, v1 in self._pasted:
            out[v0:v1, u0:u1] = self._clean[v0:v1, u0:u1]
        self._pasted = []
        work = self._work
        cw, ch = self.lens.canvas_size
        rects = []
        for i in order:
            X = self._robot_geometry[i][0]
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
                self._draw_robot(work, i, *proj[0])
            else:  # motion blur: the mean of the sub-exposures, over this robot's rectangle
                view = work[y0:y1, x0:x1]
                acc = np.zeros_like(view)
                for p, P, Q, px in proj:
                    layer = view.copy()
                    self._draw_robot(layer, i, p, P, Q, px, x0, y0)
                    acc += layer
                view[...] = acc / len(proj)
            rects.append((x0, y0, x1, y1))
        for rect in rects:
            keep = self.lens.affected(rect)
            if keep is None:
                continue
            u0, v0, u1, v1 = keep
            out[v0:v1, u0:u1] = self.lens.image_part(work, keep)
            self._pasted.append(keep)
        for x0, y0, x1, y1 in rects:
            work[y0:y1, x0:x1] = self.background[y0:y1, x0:x1]
        return out

    def render_clean(self, poses: Any, velocities: Any = None, *, copy: bool = True) -> np.ndarray:
        """The frame before the sensor: float32 intensities (H, W) through lens, blur and vignetting.
        With ``copy=False`` the renderer's own buffer is returned (valid until the next call)."""
        subs, order = self._prepare(poses, velocities)
        img = self._render_regions(subs, order)
        return img.copy() if copy else img

    def render(self, poses: Any, velocities: Any = None, rng: np.random.Generator | None = None) -> np.ndarray:
        """A greyscale uint8 frame for robot poses ``(n, 3)`` (None: no robots); ``velocities`` ``(n, 3)``
        (world-frame d/dt of the poses) adds motion blur over the exposure; ``rng`` adds noise and
        exposure jitter (without it the frame is noise-free)."""
        return self.sensor.expose(self.render_clean(poses, velocities, copy=False), rng)

    def project_points(self, world_points: np.ndarray) -> np.ndarray:
        """Distorted pixel coordinates of world points ``(..., 3)`` in the output image."""
        P = np.asarray(world_points, dtype=float) @ self.camera_from_world[:3, :3].T + self.camera_from_world[:3, 3]
        return self.camera.project(P)


def render_frame(poses: Any, options: RenderOptions | None = None, rng: np.random.Generator | None = None,
                 velocities: Any = None) -> tuple[np.ndarray, dict[str, Any]]:
    """Render one frame for robot poses ``(n, 3)``; returns ``(image uint8 (H, W), camera_info)``.

    For repeated frames build an :class:`OverheadRenderer` once (the floor is drawn at construction).
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    r = OverheadRenderer(poses.shape[0], options, np.random.default_rng(0))
    return r.render(poses, velocities, rng), r.camera.camera_info()
