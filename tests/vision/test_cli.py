"""``snpd locate`` / ``snpd calibrate`` through ``cli_vision.register``: output, bad input, exit codes."""

from __future__ import annotations

import argparse
import json
import math

import numpy as np
import pytest
import yaml

from vision_helpers import needs

needs("cv2", "apriltag")

import cv2  # noqa: E402

from snpd.cli import vision as cli_vision  # noqa: E402
from snpd.sim.render.options import RenderOptions  # noqa: E402
from snpd.sim.render.scene import OverheadRenderer  # noqa: E402
from snpd.checks import wrap_angle  # noqa: E402
from snpd.vision import RobotTag, TagMount  # noqa: E402


def run(argv, capsys):
    parser = argparse.ArgumentParser(prog="snpd")
    cli_vision.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    code = args.func(args)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    robots = (RobotTag("leader", 0, 0.10, TagMount()), RobotTag("follower", 1, 0.10, TagMount(x=-0.05, yaw=0.0)))
    r = OverheadRenderer(2, RenderOptions(robots=robots), np.random.default_rng(0))
    poses = np.array([[0.2, 0.1, 0.5], [-0.4, 0.0, -0.2]])
    rng = np.random.default_rng(1)
    paths = []
    for k in range(3):
        p = d / f"frame{k}.png"
        cv2.imwrite(str(p), r.render(poses, None, rng))
        paths.append(str(p))
    colour = d / "colour.png"
    cv2.imwrite(str(colour), cv2.cvtColor(r.render(poses, None, rng), cv2.COLOR_GRAY2BGR))
    cam = r.camera
    cfg = {
        "camera": {"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy, "width": 640, "height": 480,
                   "distortion": list(cam.distortion), "world_from_camera": r.world_from_camera.tolist()},
        "tag_family": "tag36h11",
        "robots": {"leader": {"tag_id": 0, "tag_size": 0.10, "mount": {"x": 0, "y": 0, "yaw": 0, "height": 0.141}},
                   "follower": {"tag_id": 1, "tag_size": 0.10, "mount": {"x": -0.05, "y": 0, "yaw": 0, "height": 0.141}}},
        "controller": {"ignored": "other sections belong to other parts of the project"},
    }
    ref = r.options.reference_tag
    cfg_ref = {**cfg, "camera": {k: v for k, v in cfg["camera"].items() if k != "world_from_camera"},
               "reference_tag": {"id": ref[0], "size": ref[1], "pose": list(ref[2])}}
    return {"dir": d, "images": paths, "colour": str(colour), "cfg": cfg, "cfg_ref": cfg_ref, "poses": poses,
            "wTc": r.world_from_camera}


def write(d, name, cfg):
    p = d / name
    p.write_text(yaml.safe_dump(cfg))
    return str(p)


def check_poses(obj, poses, tol):
    for i, name in enumerate(("leader", "follower")):
        r = obj["robots"][name]
        assert r["tag_id"] == i
        assert math.hypot(r["x"] - poses[i, 0], r["y"] - poses[i, 1]) < tol
        assert abs(float(wrap_angle(r["theta"] - poses[i, 2]))) < math.radians(0.5)


def test_locate_prints_one_json_object_per_image(scene, capsys):
    cfg = write(scene["dir"], "cfg.yaml", scene["cfg"])
    code, out, _ = run(["locate", *scene["images"], scene["colour"], "--config", cfg], capsys)
    assert code == 0
    lines = out.strip().splitlines()
    assert len(lines) == 4
    for line in lines:
        obj = json.loads(line)
        check_poses(obj, scene["poses"], 2e-3)
        assert {d["tag_id"] for d in obj["detections"]} >= {0, 1}


def test_locate_with_reference_tag_instead_of_world_from_camera(scene, capsys):
    cfg = write(scene["dir"], "cfg_ref.yaml", scene["cfg_ref"])
    code, out, _ = run(["locate", scene["images"][0], "--config", cfg], capsys)
    assert code == 0
    check_poses(json.loads(out), scene["poses"], 6e-3)


def test_calibrate(scene, capsys, tmp_path):
    cfg = write(scene["dir"], "cfg_ref.yaml", scene["cfg_ref"])
    outfile = tmp_path / "wtc.yaml"
    code, out, _ = run(["calibrate", *scene["images"], "--config", cfg, "--output", str(outfile)], capsys)
    assert code == 0
    obj = json.loads(out)
    T = np.array(obj["world_from_camera"])
    assert obj["frames_used"] == 3
    assert np.linalg.norm(T[:3, 3] - scene["wTc"][:3, 3]) < 5e-3
    assert yaml.safe_load(outfile.read_text())["camera"]["world_from_camera"] == obj["world_from_camera"]


@pytest.mark.parametrize("edit,key", [
    (lambda c: c["camera"].update(fx=0), "camera.fx"),
    (lambda c: c["camera"].update(world_from_camera=(2 * np.eye(4)).tolist()), "camera.world_from_camera"),
    (lambda c: c["robots"]["leader"].update(tag_id=1), "tag_id"),
    (lambda c: c["robots"]["leader"]["mount"].update(height="high"), "robots.leader.mount.height"),
    (lambda c: c["robots"]["leader"].update(tagsize=0.1), "robots.leader.tagsize"),
    (lambda c: c.update(tag_family="tag99h99"), "tag_family"),
    (lambda c: c["camera"].pop("world_from_camera"), "camera.world_from_camera"),
    (lambda c: c["robots"]["follower"].update(tag_size=-1), "robots.follower.tag_size=-1"),
    (lambda c: c.update(reference_tag={"id": 20, "size": 0.3}), "reference_tag.pose=None: is required"),
    (lambda c: c.update(detector={"quad_decimate": 0.5}), "detector.quad_decimate=0.5"),
    (lambda c: c.update(checks={"max_hamming": 7}), "checks.max_hamming=7"),
])
def test_bad_config_exit_2_and_names_the_key(scene, capsys, edit, key):
    import copy

    cfg = copy.deepcopy(scene["cfg"])
    edit(cfg)
    path = write(scene["dir"], "bad.yaml", cfg)
    code, out, err = run(["locate", scene["images"][0], "--config", path], capsys)
    assert code == 2 and out == ""
    assert key in err and "Traceback" not in err


def test_unreadable_config(scene, capsys):
    code, out, err = run(["locate", scene["images"][0], "--config", str(scene["dir"] / "nope.yaml")], capsys)
    assert code == 2 and "--config" in err


def test_bad_images_give_messages_not_tracebacks(scene, capsys):
    d = scene["dir"]
    (d / "empty.png").write_bytes(b"")
    (d / "corrupt.png").write_bytes(b"\x89PNG\r\n\x1a\n garbage")
    small = d / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 100), np.uint8))
    cfg = write(d, "cfg.yaml", scene["cfg"])
    code, out, err = run(["locate", str(d / "empty.png"), str(d / "corrupt.png"), str(small), scene["images"][0],
                          "--config", cfg], capsys)
    assert code == 1
    objs = [json.loads(line) for line in out.strip().splitlines()]
    assert "empty" in objs[0]["error"] and "corrupt" in objs[1]["error"] and "640x480" in objs[2]["error"]
    check_poses(objs[3], scene["poses"], 2e-3)  # the good image is still processed


def test_missing_robot_tag(scene, capsys):
    cfg = dict(scene["cfg"])
    cfg["robots"] = {**cfg["robots"], "third": {"tag_id": 5}}
    path = write(scene["dir"], "cfg3.yaml", cfg)
    code, out, _ = run(["locate", scene["images"][0], "--config", path], capsys)
    obj = json.loads(out)
    assert code == 1 and obj["robots"]["third"] is None and "tag 5" in obj["errors"]["third"]
    check_poses(obj, scene["poses"], 2e-3)


def test_16bit_image(scene, capsys):
    img = cv2.imread(scene["images"][0], cv2.IMREAD_GRAYSCALE).astype(np.uint16) * 257
    p = scene["dir"] / "deep.png"
    cv2.imwrite(str(p), img)
    code, out, _ = run(["locate", str(p), "--config", write(scene["dir"], "cfg.yaml", scene["cfg"])], capsys)
    assert code == 0
    check_poses(json.loads(out), scene["poses"], 2e-3)


# --- calibrate --output never loses a file the user made (issue 11) ---

def test_calibrate_output_refuses_an_existing_file(scene, capsys):
    cfg = write(scene["dir"], "cfg_keep.yaml", scene["cfg_ref"])
    before = open(cfg, "rb").read()
    code, out, err = run(["calibrate", *scene["images"], "--config", cfg, "--output", cfg], capsys)
    assert code == 2
    assert "--output" in err and cfg in err and "--merge" in err
    assert open(cfg, "rb").read() == before
    assert out == ""  # refused before any work


def test_calibrate_merge_keeps_every_other_key(scene, capsys):
    cfg = write(scene["dir"], "cfg_merge.yaml", scene["cfg_ref"])
    code, out, _ = run(["calibrate", *scene["images"], "--config", cfg, "--output", cfg, "--merge"], capsys)
    assert code == 0
    merged = yaml.safe_load(open(cfg).read())
    expected = {**scene["cfg_ref"], "camera": {**scene["cfg_ref"]["camera"],
                                               "world_from_camera": json.loads(out)["world_from_camera"]}}
    assert merged == expected
    # the merged file is a valid config that locate reads with the calibrated pose
    code, out, _ = run(["locate", scene["images"][0], "--config", cfg], capsys)
    assert code == 0
    check_poses(json.loads(out), scene["poses"], 6e-3)


def test_calibrate_merge_under_top_level_snpd(scene, capsys):
    cfg = write(scene["dir"], "cfg_snpd.yaml", {"snpd": scene["cfg_ref"]})
    code, out, _ = run(["calibrate", *scene["images"], "--config", cfg, "--output", cfg, "--merge"], capsys)
    assert code == 0
    merged = yaml.safe_load(open(cfg).read())
    assert set(merged) == {"snpd"}
    assert merged["snpd"]["robots"] == scene["cfg_ref"]["robots"]
    assert merged["snpd"]["camera"]["world_from_camera"] == json.loads(out)["world_from_camera"]


def test_calibrate_merge_into_a_file_that_is_not_a_config(scene, capsys, tmp_path):
    cfg = write(scene["dir"], "cfg_ref2.yaml", scene["cfg_ref"])
    bad = tmp_path / "list.yaml"
    bad.write_text("- 1\n- 2\n")
    code, _, err = run(["calibrate", *scene["images"], "--config", cfg, "--output", str(bad), "--merge"], capsys)
    assert code == 2
    assert "--output" in err and str(bad) in err
    assert bad.read_text() == "- 1\n- 2\n"


@pytest.mark.parametrize("where", ["dir", "no_parent", "parent_is_file", "unwritable"])
def test_calibrate_output_unwritable_exit_2_nothing_written(scene, capsys, tmp_path, where):
    import os

    cfg = write(scene["dir"], "cfg_ref3.yaml", scene["cfg_ref"])
    target = {"dir": tmp_path, "no_parent": tmp_path / "missing" / "wtc.yaml",
              "parent_is_file": tmp_path / "afile" / "wtc.yaml", "unwritable": tmp_path / "ro" / "wtc.yaml"}[where]
    (tmp_path / "afile").write_text("x")
    if where == "unwritable":
        target.parent.mkdir()
        target.parent.chmod(0o500)
        if os.access(target.parent, os.W_OK):
            pytest.skip("running as a user who can write anywhere (root)")
    try:
        code, out, err = run(["calibrate", *scene["images"], "--config", cfg, "--output", str(target)], capsys)
    finally:
        if where == "unwritable":
            target.parent.chmod(0o700)
    assert code == 2
    assert "--output" in err and str(target) in err
    assert out == ""
    assert not (where != "dir" and target.exists())


def test_calibrate_write_interrupted_leaves_the_file_and_no_temporary(scene, capsys, tmp_path, monkeypatch):
    cfg = write(scene["dir"], "cfg_ref4.yaml", scene["cfg_ref"])
    target = tmp_path / "merge.yaml"
    target.write_text(yaml.safe_dump(scene["cfg_ref"]))
    before = target.read_bytes()

    def boom(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(yaml, "safe_dump", boom)
    with pytest.raises(KeyboardInterrupt):
        run(["calibrate", *scene["images"], "--config", cfg, "--output", str(target), "--merge"], capsys)
    assert target.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["merge.yaml"]


def test_calibrate_write_failure_is_exit_2(scene, capsys, tmp_path, monkeypatch):
    import tempfile

    cfg = write(scene["dir"], "cfg_ref5.yaml", scene["cfg_ref"])
    target = tmp_path / "wtc.yaml"

    def full(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(tempfile, "mkstemp", full)
    code, _, err = run(["calibrate", *scene["images"], "--config", cfg, "--output", str(target)], capsys)
    assert code == 2
    assert "--output" in err and "No space left" in err
    assert not target.exists()
