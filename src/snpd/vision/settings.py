"""The vision part of the project config (YAML), validated with messages that name key and value.

Keys (issue 3)::

    camera: {fx, fy, cx, cy, width, height, distortion, world_from_camera}   # or camera_info: FILE
    reference_tag: {id, size, pose: [x, y, theta]}     # needed when world_from_camera is absent
    tag_family: tag36h11
    robots: {NAME: {tag_id, tag_size, mount: {x, y, yaw, height}}}
    detector: {backend, quad_decimate, quad_sigma, refine_edges, decode_sharpening, max_hamming, threads}
    checks: {min_decision_margin, max_hamming, max_tilt, scale_tolerance, max_speed, jump_margin, border_margin}

Top-level keys other than these belong to other parts of the project and are ignored here; unknown
keys inside these sections are errors. Angles (``theta``, ``yaw``, ``max_tilt``) are radians.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from snpd.errors import ParameterError
from snpd.vision.camera import CameraModel, check_transform
from snpd.vision.calibrate import reference_tag_matrix
from snpd.vision.localize import Checks, RobotTag, TagMount

__all__ = ["VisionConfig", "ReferenceTag", "load_vision_config"]

_DETECTOR_KEYS = ("backend", "quad_decimate", "quad_sigma", "refine_edges", "decode_sharpening", "max_hamming", "threads")


def _mapping(name: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ParameterError(name, value, "must be a mapping")
    return value


def _only(name: str, value: Mapping[str, Any], allowed: tuple[str, ...]) -> None:
    for k in value:
        if k not in allowed:
            raise ParameterError(f"{name}.{k}", value[k], f"unknown key (expected one of {list(allowed)})")


@dataclass(frozen=True)
class ReferenceTag:
    tag_id: int
    size: float
    pose: tuple[float, float, float]


@dataclass(frozen=True)
class VisionConfig:
    camera: CameraModel
    robots: tuple[RobotTag, ...]
    world_from_camera: np.ndarray | None = None
    reference_tag: ReferenceTag | None = None
    tag_family: str = "tag36h11"
    detector: dict[str, Any] = field(default_factory=dict)
    checks: Checks = field(default_factory=Checks)

    @classmethod
    def from_mapping(cls, cfg: Any, base_dir: Path | None = None) -> "VisionConfig":
        cfg = _mapping("config", cfg)
        cam_cfg = dict(_mapping("camera", cfg.get("camera", {})))
        if "camera_info" in cam_cfg and isinstance(cam_cfg["camera_info"], str) and base_dir is not None:
            p = Path(cam_cfg["camera_info"])
            cam_cfg["camera_info"] = str(p if p.is_absolute() else base_dir / p)
        camera = CameraModel.from_config(cam_cfg)
        wTc = None
        if cam_cfg.get("world_from_camera") is not None:
            wTc = check_transform("camera.world_from_camera", cam_cfg["world_from_camera"])
        ref = None
        if cfg.get("reference_tag") is not None:
            r = _mapping("reference_tag", cfg["reference_tag"])
            _only("reference_tag", r, ("id", "size", "pose"))
            for k in ("id", "size", "pose"):
                if k not in r:
                    raise ParameterError(f"reference_tag.{k}", None, "is required")
            rid = r["id"]
            if isinstance(rid, bool) or not isinstance(rid, int) or rid < 0:
                raise ParameterError("reference_tag.id", rid, "must be an integer >= 0")
            size = r["size"]
            if isinstance(size, bool) or not isinstance(size, (int, float)) or not np.isfinite(size) or size <= 0:
                raise ParameterError("reference_tag.size", size, "must be a number > 0 (edge of the black square, m)")
            try:
                arr = np.asarray(r["pose"], dtype=float)
            except (TypeError, ValueError) as exc:
                raise ParameterError("reference_tag.pose", r["pose"], "must be three finite numbers [x, y, theta]") from exc
            reference_tag_matrix(arr)  # validates shape and finiteness
            pose = (float(arr[0]), float(arr[1]), float(arr[2]))
            ref = ReferenceTag(rid, float(size), pose)  # type: ignore[arg-type]
        if wTc is None and ref is None:
            raise ParameterError("camera.world_from_camera", None, "is required unless reference_tag is given")
        family = cfg.get("tag_family", "tag36h11")
        if family != "tag36h11" and not isinstance(family, str):
            raise ParameterError("tag_family", family, "must be a tag family name such as 'tag36h11'")
        robots_cfg = _mapping("robots", cfg.get("robots"))
        if not robots_cfg:
            raise ParameterError("robots", robots_cfg, "must name at least one robot")
        robots = []
        for name, rc in robots_cfg.items():
            p = f"robots.{name}"
            rc = _mapping(p, rc)
            _only(p, rc, ("tag_id", "tag_size", "mount"))
            if "tag_id" not in rc:
                raise ParameterError(f"{p}.tag_id", None, "is required")
            m = _mapping(f"{p}.mount", rc.get("mount", {}))
            _only(f"{p}.mount", m, ("x", "y", "yaw", "height"))
            mount = TagMount(**m, prefix=f"{p}.mount")
            robots.append(RobotTag(str(name), rc["tag_id"], rc.get("tag_size", 0.10), mount))
        ids = [r.tag_id for r in robots]
        for r in robots:
            if ids.count(r.tag_id) > 1:
                raise ParameterError(f"robots.{r.name}.tag_id", r.tag_id, "is used by more than one robot")
            if ref is not None and r.tag_id == ref.tag_id:
                raise ParameterError(f"robots.{r.name}.tag_id", r.tag_id, "is the reference tag's id")
        det = dict(_mapping("detector", cfg.get("detector", {})))
        _only("detector", det, _DETECTOR_KEYS)
        ch = _mapping("checks", cfg.get("checks", {}))
        _only("checks", ch, tuple(Checks.__dataclass_fields__))
        return cls(camera, tuple(robots), wTc, ref, family, det, Checks(**ch))

    def make_detector(self):
        from snpd.vision.detect import TagDetector

        return TagDetector(family=self.tag_family, **self.detector)


def load_vision_config(path: str | Path) -> VisionConfig:
    import yaml

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ParameterError("--config", str(path), f"cannot read file: {exc.strerror}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError("--config", str(path), f"not valid YAML: {exc}") from exc
    return VisionConfig.from_mapping(data, base_dir=p.parent)
