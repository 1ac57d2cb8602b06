"""Tag detections -> robot world poses (eqs 13-14), with the floor-plane constraint and sanity checks.

The paper computes ``wT_i = wT_c cT_i`` from a 6-DoF tag pose ``cT_i``. Seen from about 2 m above,
a 0.10 m tag's depth and tilt are the weakest parts of that estimate (worst cases of centimetres and
degrees), yet the tag lies flat on the robot at a known height. :func:`floor_plane_tag_pose`
therefore intersects the rays through the four detected (undistorted) corners with the horizontal
plane ``z = height`` of the world frame and fits the tag's planar pose ``(x, y, phi)`` to the four
points (2-D Procrustes, closed form). The full ``wT_i`` of eq (13) is rebuilt from that planar pose;
the generic 6-DoF pose (``cv2.solvePnP``, IPPE for squares) is still computed, for the tag-facing-up
check and for the raw output.

Frames: tag frame as the AprilTag library returns it (x right in the printed image, y down, z into
the tag). A tag lying face up has z pointing down. A mount yaw of 0 puts the tag's x axis along the
robot's forward axis; the robot's yaw is the heading of its x axis on the floor.

Defaults of :class:`Checks` and their sources (all "chosen"):

* ``min_decision_margin`` 20: well below the margins of sharp rendered tags (about 60-130 in
  docs/vision.md) and above those of blurred, half-decoded quads.
* ``max_hamming`` 0: only a few ids are in use, so a corrected bit buys little while a wrong id
  costs a wrong pose; a rejected frame only makes the controller hold its command.
* ``max_tilt`` 30 deg: the 6-DoF tilt estimate is poor from above (several degrees, and IPPE's two
  ambiguous solutions can differ by tens of degrees), so the check passes if either solution is
  within it: only a tag clearly not lying flat (robot tipped over, tag in a hand) is rejected.
* ``scale_tolerance`` 0.05: the corner rays meet the assumed plane in a square of the right size
  only if the tag is at its configured height; 5 % is about 9 cm of height at 1.9 m.
* ``border_margin`` 3 px: a tag cut by the image border is detected with corners pulled inwards
  (errors of 1-2 px measured on rendered frames); its corners must lie this far inside.
* ``max_speed`` 1.0 m/s and ``jump_margin`` 0.05 m: about four times the TurtleBot3 Waffle Pi's
  0.26 m/s, plus a margin; a pose that moved further since the last accepted one is rejected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from snpd.checks import integer, nonnegative, number, positive, wrap
from snpd.errors import ParameterError
from snpd.vision.camera import PinholeCamera, check_transform, rot_z
from snpd.vision.detect import Detection
from snpd.vision.tags import tag_corners

__all__ = [
    "TagMount", "RobotTag", "Checks", "Localizer", "LocateResult", "floor_plane_tag_pose",
    "tag_pose_pnp", "tag_planar_to_robot", "robot_to_tag_matrix", "FACE_UP",
]

# rotation of a tag lying face up, relative to the frame it lies in: x kept, y and z flipped
FACE_UP = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class TagMount:
    """Where the tag sits on the robot: centre ``(x, y)`` in the robot base frame (m), ``yaw`` of the
    tag's x axis from the robot's forward axis (rad), and its ``height`` above the floor (m).

    Default height 0.141 m: the TurtleBot3 Waffle Pi's overall height (ROBOTIS spec, 281 x 306 x
    141 mm), i.e. a tag lying on the top plate; the centre and yaw defaults (0) are chosen.
    """

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    height: float = 0.141
    prefix: str = field(default="mount", compare=False, repr=False)

    def __post_init__(self) -> None:
        for k in ("x", "y", "yaw"):
            object.__setattr__(self, k, number(f"{self.prefix}.{k}", getattr(self, k)))
        object.__setattr__(self, "height", nonnegative(f"{self.prefix}.height", self.height))


@dataclass(frozen=True)
class RobotTag:
    """One robot: its name, tag id, tag size (edge of the black square, m) and mount.

    Default ``tag_size`` 0.10 m: the size the localization accuracy targets of docs/vision.md are stated
    for (chosen).
    """

    name: str
    tag_id: int
    tag_size: float = 0.10
    mount: TagMount = field(default_factory=TagMount)

    def __post_init__(self) -> None:
        p = f"robots.{self.name}"
        integer(f"{p}.tag_id", self.tag_id, 0)
        object.__setattr__(self, "tag_size", positive(f"{p}.tag_size", self.tag_size))


@dataclass(frozen=True)
class Checks:
    min_decision_margin: float = 20.0
    max_hamming: int = 0
    max_tilt: float = math.radians(30.0)
    scale_tolerance: float = 0.05
    max_speed: float = 1.0
    jump_margin: float = 0.05
    border_margin: float = 3.0

    def __post_init__(self) -> None:
        for k in ("border_margin", "min_decision_margin", "max_tilt", "scale_tolerance", "max_speed", "jump_margin"):
            object.__setattr__(self, k, nonnegative(f"checks.{k}", getattr(self, k)))
        integer("checks.max_hamming", self.max_hamming, 0, maximum=3)


def floor_plane_tag_pose(corners_px: np.ndarray, camera: PinholeCamera, world_from_camera: np.ndarray,
                         tag_size: float, height: float) -> tuple[np.ndarray, float, float]:
    """Planar world pose ``(x, y, phi)`` of a face-up tag at ``height`` from its four detected corners.

    ``phi`` is the heading of the tag's x axis on the floor. Returns ``(pose, scale, rms)``: ``scale``
    is the size of the back-projected square relative to ``tag_size`` (1 when the tag really is at
    ``height``), ``rms`` the fit residual in metres. Raises ``ValueError`` if a corner ray does not
    reach the plane in front of the camera.
    """
    T = world_from_camera
    xn = camera.undistort_pixels(np.asarray(corners_px, dtype=float).reshape(4, 2))
    # the four corner rays in the world frame (plain floats: four points, no array overhead)
    R = T[:3, :3].tolist()
    ox, oy, oz = float(T[0, 3]), float(T[1, 3]), float(T[2, 3])
    dz = height - oz
    P = []
    for u, v in xn.tolist():
        rx = R[0][0] * u + R[0][1] * v + R[0][2]
        ry = R[1][0] * u + R[1][1] * v + R[1][2]
        rz = R[2][0] * u + R[2][1] * v + R[2][2]
        if rz * dz <= 0:
            raise ValueError("corner rays do not meet the tag plane in front of the camera")
        s = dz / rz
        P.append((ox + s * rx, oy + s * ry))
    # model corners in the floor frame of a face-up tag: tag (a, b) -> planar (a, -b)
    h = 0.5 * float(tag_size)
    m = [(-h, -h), (h, -h), (h, h), (-h, h)]  # tag_corners(tag_size)[:, :2] * (1, -1)
    pmx, pmy = sum(p[0] for p in P) / 4.0, sum(p[1] for p in P) / 4.0
    mmx, mmy = sum(q[0] for q in m) / 4.0, sum(q[1] for q in m) / 4.0
    dot = cross = mm = 0.0
    for (px, py), (qx, qy) in zip(P, m):
        ax, ay, bx, by = qx - mmx, qy - mmy, px - pmx, py - pmy
        dot += ax * bx + ay * by
        cross += ax * by - ay * bx
        mm += ax * ax + ay * ay
    phi = math.atan2(cross, dot)
    scale = math.hypot(dot, cross) / mm
    c, sn = math.cos(phi), math.sin(phi)
    tx, ty = pmx - (c * mmx - sn * mmy), pmy - (sn * mmx + c * mmy)
    sq = 0.0
    for (px, py), (qx, qy) in zip(P, m):
        sq += (px - (c * qx - sn * qy + tx)) ** 2 + (py - (sn * qx + c * qy + ty)) ** 2
    rms = math.sqrt(sq / 4.0)
    return np.array([tx, ty, float(wrap(phi))]), scale, rms


def tag_pose_pnp(corners_px: np.ndarray, camera: PinholeCamera, tag_size: float) -> list[np.ndarray]:
    """Generic 6-DoF ``cT_tag`` (4x4) candidates from the four corners, best first.

    OpenCV's IPPE for squares returns the two poses a planar square cannot tell apart from afar
    (the tilt ambiguity); both are returned.
    """
    import cv2

    n, rvecs, tvecs, _ = cv2.solvePnPGeneric(tag_corners(tag_size), np.asarray(corners_px, dtype=float).reshape(4, 1, 2),
                                             camera.K, camera.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not n:
        raise ValueError("solvePnP failed")
    out = []
    for rvec, tvec in zip(rvecs, tvecs):
        T = np.zeros((4, 4))
        T[:3, :3] = cv2.Rodrigues(rvec)[0]
        T[:3, 3] = tvec.ravel()
        T[3, 3] = 1.0
        out.append(T)
    return out


def robot_to_tag_matrix(mount: TagMount) -> np.ndarray:
    """``robotT_tag`` (4x4) of a face-up tag on its mount."""
    T = np.eye(4)
    T[:3, :3] = rot_z(mount.yaw) @ FACE_UP
    T[:3, 3] = (mount.x, mount.y, mount.height)
    return T


def tag_planar_to_robot(tag_pose: np.ndarray, mount: TagMount) -> np.ndarray:
    """Robot planar pose from the tag's planar pose (heading of the tag's x axis) and the mount."""
    x, y, phi = tag_pose
    th = float(wrap(float(phi) - mount.yaw))
    c, s = math.cos(th), math.sin(th)
    return np.array([x - (c * mount.x - s * mount.y), y - (s * mount.x + c * mount.y), th])


@dataclass
class LocateResult:
    """Poses ``(n, 3)`` (NaN where not found), ``found`` ``(n,)``, ``status`` per robot, and raw rows."""

    poses: np.ndarray
    found: np.ndarray
    status: list[str]
    raw: list[dict[str, Any]]

    @property
    def all_found(self) -> bool:
        return bool(np.all(self.found))


class Localizer:
    """Robot world poses from detections, given intrinsics, ``wT_c`` and each robot's tag and mount.

    ``locate(detections, t=None)``: with a time ``t`` (s) the jump check compares against the last
    accepted pose of each robot; without one it is skipped (independent still images).
    """

    def __init__(self, camera: PinholeCamera, world_from_camera: Any, robots: Sequence[RobotTag],
                 checks: Checks | None = None) -> None:
        self.camera = camera
        self.world_from_camera = check_transform("camera.world_from_camera", world_from_camera)
        self.robots = list(robots)
        if not self.robots:
            raise ParameterError("robots", robots, "must name at least one robot")
        ids = [r.tag_id for r in self.robots]
        if len(set(ids)) != len(ids):
            raise ParameterError("robots.*.tag_id", ids, "each robot needs its own tag id")
        self.checks = checks or Checks()
        self._by_id = {r.tag_id: i for i, r in enumerate(self.robots)}
        self._last: list[tuple[float, np.ndarray] | None] = [None] * len(self.robots)

    def reset(self) -> None:
        self._last = [None] * len(self.robots)

    def _evaluate(self, det: Detection) -> dict[str, Any]:
        row: dict[str, Any] = det.to_json()
        i = self._by_id.get(det.tag_id)
        if i is None:
            row["status"] = "unknown id"
            return row
        rob = self.robots[i]
        row["robot"] = rob.name
        c = self.checks
        if det.hamming > c.max_hamming:
            row["status"] = f"rejected: hamming {det.hamming} > {c.max_hamming}"
            return row
        if det.decision_margin < c.min_decision_margin:
            row["status"] = f"rejected: decision margin {det.decision_margin:.1f} < {c.min_decision_margin}"
            return row
        try:
            margin = c.border_margin
            cu, cv = zip(*det.corners.tolist())
            if (min(cu) < margin or min(cv) < margin or max(cu) > self.camera.width - 1 - margin
                    or max(cv) > self.camera.height - 1 - margin):
                row["status"] = "rejected: tag touches the image border"
                return row
            cands = [self.world_from_camera @ cT for cT in tag_pose_pnp(det.corners, self.camera, rob.tag_size)]  # eq (13)
            # angle between tag z and world -z; either IPPE solution may be the true one
            tilts = [math.acos(max(-1.0, min(1.0, -float(wT[2, 2])))) for wT in cands]
            wT, tilt = cands[0], min(tilts)
            row["pose_6dof"] = {"world_from_tag": np.round(wT, 5).tolist(), "tilt_deg": round(math.degrees(tilts[0]), 2)}
            if tilt > c.max_tilt:
                row["status"] = f"rejected: tag not facing up (tilt {math.degrees(tilt):.1f} deg)"
                return row
            tag_pose, scale, rms = floor_plane_tag_pose(det.corners, self.camera, self.world_from_camera,
                                                        rob.tag_size, rob.mount.height)
        except ValueError as exc:
            row["status"] = f"rejected: {exc}"
            return row
        row["scale"] = round(scale, 5)
        if abs(scale - 1.0) > c.scale_tolerance:
            row["status"] = f"rejected: tag off its plane (size ratio {scale:.3f}, expected height {rob.mount.height} m)"
            return row
        row["robot_pose"] = tag_planar_to_robot(tag_pose, rob.mount)
        row["status"] = "ok"
        return row

    def locate(self, detections: Sequence[Detection], t: float | None = None) -> LocateResult:
        n = len(self.robots)
        poses = np.full((n, 3), np.nan)
        found = np.zeros(n, dtype=bool)
        status = ["missing"] * n
        raw = [self._evaluate(d) for d in detections]
        counts: dict[int, int] = {}
        for d in detections:
            counts[d.tag_id] = counts.get(d.tag_id, 0) + 1
        for row in raw:
            if "robot" not in row:
                continue
            i = self._by_id[row["tag_id"]]
            if counts[row["tag_id"]] > 1:
                row["status"] = "rejected: duplicate id"
                status[i] = "rejected: duplicate id"
                continue
            if row["status"] != "ok":
                status[i] = row["status"]
                continue
            pose = row["robot_pose"]
            last = self._last[i]
            if t is not None and last is not None:
                dt = max(0.0, t - last[0])
                jump = math.hypot(pose[0] - last[1][0], pose[1] - last[1][1])
                if jump > self.checks.max_speed * dt + self.checks.jump_margin:
                    row["status"] = status[i] = f"rejected: jump of {jump:.3f} m in {dt:.3f} s"
                    continue
            poses[i], found[i], status[i] = pose, True, "ok"
            if t is not None:
                self._last[i] = (t, pose.copy())
        for row in raw:
            if "robot_pose" in row:
                row["robot_pose"] = np.round(row["robot_pose"], 6).tolist()
        return LocateResult(poses, found, status, raw)
