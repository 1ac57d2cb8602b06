"""The whole-frame renderer: the oracle of :class:`snpd.sim.render.OverheadRenderer`'s region renderer.

It draws every robot onto a copy of the whole canvas, each with its own world-frame geometry
(face by face, the textures warped over the whole canvas), and passes the whole canvas through the
lens: the straightforward way, slow. The region renderer must give the same image up to float32
round-off (tests/vision/test_render_fast.py). ``benchmarks/twin.py`` times it as its ``before`` row.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from snpd.sim.render import OverheadRenderer
from snpd.vision import RobotTag, planar_to_matrix
from snpd.vision.localize import FACE_UP, robot_to_tag_matrix

__all__ = ["render_reference", "draw_robot"]


def draw_robot(r: OverheadRenderer, canvas: np.ndarray, robot: RobotTag, pose: np.ndarray) -> None:
    """``robot`` at the planar ``pose`` on the whole ``canvas`` of renderer ``r``."""
    L, Wd, _ = r.options.robot_size
    h = robot.mount.height
    T = planar_to_matrix(pose)
    cw = r.camera_from_world
    Kc = r.lens.Kc
    # the side faces that face the camera, flat-shaded
    xs, ys = 0.5 * L, 0.5 * Wd
    base = np.array([[xs, ys], [-xs, ys], [-xs, -ys], [xs, -ys]])
    cam_pos = r.world_from_camera[:3, 3]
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
    r._warp(canvas, r._top_tex, cw @ top, (L, Wd))
    tagT = T @ robot_to_tag_matrix(robot.mount)
    r._warp(canvas, r._tag_tex[robot.tag_id], cw @ tagT, (robot.tag_size * 1.25, robot.tag_size * 1.25))


def render_reference(r: OverheadRenderer, poses: Any, velocities: Any = None) -> np.ndarray:
    """:meth:`OverheadRenderer.render_clean` the whole-frame way: float32 intensities (H, W)."""
    subs, order = r._prepare(poses, velocities)
    canvas = r.background.copy()
    for i in order:
        if len(subs[i]) == 1:
            draw_robot(r, canvas, r.robots[i], subs[i][0])
            continue
        acc = np.zeros_like(canvas)  # motion blur: the mean of the sub-exposures' frames
        for p in subs[i]:
            layer = canvas.copy()
            draw_robot(r, layer, r.robots[i], p)
            acc += layer
        canvas = acc / len(subs[i])
    return r.lens.image(canvas)
