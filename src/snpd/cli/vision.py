"""``snpd locate`` and ``snpd calibrate``: the camera localization of Sec. 4 on image files.

``register(subparsers)`` adds both subcommands to the ``snpd`` argparse parser; each handler takes
the parsed arguments and returns an exit code: 0 success, 1 some image failed (unreadable, a robot
not found), 2 bad configuration or arguments (nothing is processed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from snpd.errors import ParameterError

__all__ = ["register", "cmd_locate", "cmd_calibrate", "read_image", "load_vision_config"]


def read_image(path: str) -> np.ndarray:
    """Read an image file as a greyscale uint8 array; ``ParameterError`` if empty, missing or corrupt."""
    import cv2

    from snpd.vision.detect import as_gray_uint8

    p = Path(path)
    if not p.is_file():
        raise ParameterError("IMAGE", path, "no such file")
    if p.stat().st_size == 0:
        raise ParameterError("IMAGE", path, "file is empty")
    data = np.fromfile(str(p), dtype=np.uint8)
    img = cv2.imdecode(data, cv2.IMREAD_UNCHANGED)
    if img is None:
        raise ParameterError("IMAGE", path, "not a readable image (corrupt or unsupported format)")
    return as_gray_uint8(img, name=f"IMAGE {path}")


def load_vision_config(path: str | Path):
    """The :class:`~snpd.vision.settings.VisionConfig` of a ``--config`` file: its vision keys at the
    top level (other keys belong to other parts of the project and are ignored here)."""
    from snpd.experiments.config import load, read_config_file
    from snpd.vision.settings import VisionConfig, VisionSettings

    data = read_config_file(path)
    keys = {f.name for f in dataclasses.fields(VisionSettings)}
    settings = load(VisionSettings, {k: v for k, v in data.items() if k in keys}, "")
    return VisionConfig.from_settings(settings, base_dir=Path(path).parent)


def _load(args: argparse.Namespace):
    cfg = load_vision_config(args.config)
    detector = cfg.make_detector()
    return cfg, detector


def _error(msg: str) -> None:
    print(f"snpd: error: {msg}", file=sys.stderr)


def cmd_locate(args: argparse.Namespace) -> int:
    from snpd.vision.calibrate import calibrate_world_from_camera
    from snpd.vision.localize import Localizer

    try:
        cfg, detector = _load(args)
    except ParameterError as exc:
        _error(str(exc))
        return 2
    code = 0
    for path in args.images:
        out: dict[str, Any] = {"image": path}
        try:
            img = read_image(path)
            if (img.shape[1], img.shape[0]) != (cfg.camera.width, cfg.camera.height):
                raise ParameterError("IMAGE", path, f"is {img.shape[1]}x{img.shape[0]}, the camera config says "
                                     f"{cfg.camera.width}x{cfg.camera.height}")
            dets = detector.detect(img)
            wTc = cfg.world_from_camera
            if wTc is None:
                ref = cfg.reference_tag
                wTc = calibrate_world_from_camera([dets], cfg.camera, ref.tag_id, ref.size, ref.pose).world_from_camera
                out["world_from_camera"] = np.round(wTc, 6).tolist()
            res = Localizer(cfg.camera, wTc, cfg.robots, cfg.checks).locate(dets)
        except ParameterError as exc:
            out["error"] = str(exc)
            _error(str(exc))
            print(json.dumps(out))
            code = 1
            continue
        robots: dict[str, Any] = {}
        for i, r in enumerate(cfg.robots):
            if res.found[i]:
                x, y, th = (round(float(v), 6) for v in res.poses[i])
                robots[r.name] = {"x": x, "y": y, "theta": th, "tag_id": r.tag_id}
            else:
                robots[r.name] = None
                out.setdefault("errors", {})[r.name] = f"tag {r.tag_id}: {res.status[i]}"
                code = 1
        out["robots"] = robots
        out["detections"] = res.raw
        print(json.dumps(out))
    return code


def cmd_calibrate(args: argparse.Namespace) -> int:
    from snpd.vision.calibrate import calibrate_world_from_camera

    try:
        cfg, detector = _load(args)
        if cfg.reference_tag is None:
            raise ParameterError("reference_tag", None, "is required for calibrate")
        frames = [detector.detect(read_image(p)) for p in args.images]
        ref = cfg.reference_tag
        cal = calibrate_world_from_camera(frames, cfg.camera, ref.tag_id, ref.size, ref.pose)
    except ParameterError as exc:
        _error(str(exc))
        return 2
    result = {"world_from_camera": np.round(cal.world_from_camera, 6).tolist(), "frames_used": cal.frames_used,
              "frames": len(args.images), "reprojection_rms_px": round(cal.reprojection_rms, 4),
              "corner_std_px": None if np.isnan(cal.corner_std) else round(cal.corner_std, 4)}
    print(json.dumps(result))
    if args.output:
        import yaml

        Path(args.output).write_text(yaml.safe_dump({"camera": {"world_from_camera": result["world_from_camera"]}}))
    return 0


def register(subparsers: Any) -> None:
    """Add ``locate`` and ``calibrate`` to an argparse subparsers object."""
    p = subparsers.add_parser("locate", help="robot world poses from camera images (one JSON object per image)")
    p.add_argument("images", nargs="+", metavar="IMAGE")
    p.add_argument("--config", required=True, metavar="FILE", help="YAML with camera, robots, reference_tag, ...")
    p.set_defaults(func=cmd_locate)
    c = subparsers.add_parser("calibrate", help="camera pose world_from_camera from a floor reference tag, averaged over images")
    c.add_argument("images", nargs="+", metavar="IMAGE")
    c.add_argument("--config", required=True, metavar="FILE")
    c.add_argument("--output", metavar="FILE", help="also write camera.world_from_camera to this YAML file")
    c.set_defaults(func=cmd_calibrate)
