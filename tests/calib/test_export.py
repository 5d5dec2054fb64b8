"""``anyview rig export`` (calib/export.py): each format read back by its own reader.

Every format is written, read back with the reader its users have (``cv2.FileStorage``, YAML,
``pycolmap.Reconstruction.read_text`` and a hand parser of ``images.txt``) and compared with the
rig: K and distortion exactly, COLMAP's principal point +0.5 and its world-to-camera pose with the
quaternion scalar first (checked by mapping points, not by comparing quaternions), Kalibr's
T_cn_cnm1 by mapping a world point from camera n-1 to camera n.
"""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pycolmap
import pytest
import yaml

from calib.export import (T_world_cam_from_colmap_qwxyz_t, colmap_principal_point_from_opencv,
                          colmap_qwxyz_t_from_T_world_cam, export_colmap, export_kalibr, export_opencv, export_ros,
                          export_rig, opencv_principal_point_from_colmap)
from rigtools.camera import Camera
from rigtools.cli import main
from rigtools.errors import InputError
from rigtools.rig import dump_rig, rig_from_dict, rig_to_dict
from rigtools.se3 import make_transform, matrix_from_rotvec
from clitools import run_cli  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
EXAMPLE_RIG = REPO / "examples" / "franka_rig.yaml"


# ---- a rig with every kind of camera -------------------------------------------------------------

def _pose(rotvec, t):
    return make_transform(matrix_from_rotvec(np.array(rotvec, dtype=np.float64)), t).tolist()


def _K(fx, fy, cx, cy):
    return [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]


CAMERAS = {
    # opencv, 5 coefficients with k3 = 0, fixed
    "front": {"width": 640, "height": 480, "model": "opencv", "K": _K(612.3456789012345, 611.1, 319.25, 241.7),
              "dist": [-0.051, 0.081, 0.0004, -0.0003, 0.0],
              "T_world_cam": _pose([2.0, -0.4, 0.3], [1.2, 0.1, 0.6])},
    # fisheye, fixed
    "side": {"width": 800, "height": 600, "model": "fisheye", "K": _K(300.5, 301.25, 401.3, 298.9),
             "dist": [0.01, -0.02, 0.003, -0.0004], "T_world_cam": _pose([-1.9, 0.7, -0.2], [0.3, -0.9, 0.8])},
    # pinhole, fixed
    "top": {"width": 320, "height": 240, "model": "pinhole", "K": _K(250.0, 250.5, 160.1, 119.9),
            "T_world_cam": _pose([3.0, 0.1, 0.0], [0.5, 0.0, 1.5])},
    # opencv, 4 coefficients, mounted
    "wrist": {"width": 640, "height": 480, "model": "opencv", "K": _K(600.0, 600.5, 318.0, 242.0),
              "dist": [0.02, -0.04, 0.001, 0.0005], "mount": "panda_hand",
              "T_link_cam": _pose([0.0, 0.0, 1.5707963267948966], [0.05, 0.0, 0.04])},
    # opencv, 4 coefficients, mounted on the same link as wrist
    "wrist2": {"width": 640, "height": 480, "model": "opencv", "K": _K(601.0, 601.5, 320.0, 240.0),
               "dist": [0.01, -0.03, 0.0, 0.0], "mount": "panda_hand",
               "T_link_cam": _pose([0.1, 0.0, 1.6], [-0.05, 0.0, 0.04])},
    # opencv, 4 coefficients, intrinsics only
    "spare": {"width": 640, "height": 480, "model": "opencv", "K": _K(500.0, 500.0, 320.0, 240.0),
              "dist": [0.1, -0.2, 0.0, 0.0]},
}
RATIONAL = {"width": 640, "height": 480, "model": "opencv", "K": _K(610.0, 610.0, 322.0, 239.0),
            "dist": [0.2, -0.1, 0.001, 0.002, 0.05, 0.3, -0.05, 0.01],
            "T_world_cam": _pose([2.2, 0.1, -0.1], [1.0, 0.5, 0.7])}
K3 = {"width": 640, "height": 480, "model": "opencv", "K": _K(610.0, 610.0, 322.0, 239.0),
      "dist": [-0.05, 0.08, 0.0004, -0.0003, 0.012], "T_world_cam": _pose([2.1, 0.0, 0.2], [1.1, -0.5, 0.7])}
PRISM12 = dict(K3, dist=[0.1, -0.05, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 1e-4, 0.0, -1e-4, 0.0])
TILT14 = dict(K3, dist=PRISM12["dist"] + [1e-3, -2e-3])


def make_rig(tmp_path: Path, cameras: dict, name: str = "rig.yaml"):
    """Write the cameras as a rig file (so that errors name a file) and read it back."""
    data = {"version": 1, "cameras": cameras}
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return rig_from_dict(yaml.safe_load(path.read_text()), source=path, check_mounts=False)


@pytest.fixture
def rig(tmp_path):
    return make_rig(tmp_path, {**CAMERAS, "rational": RATIONAL, "k3": K3})


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# ---- OpenCV --------------------------------------------------------------------------------------

def test_opencv_round_trip(rig, tmp_path):
    out = tmp_path / "opencv"
    paths = export_rig(rig, fmt="opencv", out_dir=out)
    assert [p.name for p in paths] == [f"{n}.yaml" for n in rig.cameras]
    assert listing(out) == sorted(p.name for p in paths)  # no temporaries left
    for name, rc in rig.cameras.items():
        fs = cv2.FileStorage(str(out / f"{name}.yaml"), cv2.FILE_STORAGE_READ)
        assert fs.isOpened()
        cam = rc.camera
        assert fs.getNode("camera_name").string() == name
        assert int(fs.getNode("image_width").real()) == cam.width
        assert int(fs.getNode("image_height").real()) == cam.height
        assert fs.getNode("camera_model").string() == cam.model
        K = fs.getNode("camera_matrix").mat()
        assert K.dtype == np.float64 and np.array_equal(K, cam.K)
        D = fs.getNode("distortion_coefficients").mat().reshape(-1)
        assert np.array_equal(D, np.zeros(5) if cam.model == "pinhole" else cam.dist)
        if rc.is_mounted:
            assert fs.getNode("mount").string() == rc.mount
            assert np.array_equal(fs.getNode("T_link_cam").mat(), rc.T_link_cam)
            assert fs.getNode("T_world_cam").empty()
        elif rc.T_world_cam is not None:
            assert np.array_equal(fs.getNode("T_world_cam").mat(), rc.T_world_cam)
            assert fs.getNode("T_link_cam").empty() and fs.getNode("mount").empty()
        else:
            assert all(fs.getNode(k).empty() for k in ("T_world_cam", "T_link_cam", "mount"))
        fs.release()
    assert "cv2.fisheye" in (out / "side.yaml").read_text()


def test_opencv_fisheye_file_drives_cv2_fisheye(rig, tmp_path):
    """The exported fisheye K, D projected by cv2.fisheye give the rig camera's pixels."""
    export_rig(rig, fmt="opencv", out_dir=tmp_path)
    fs = cv2.FileStorage(str(tmp_path / "side.yaml"), cv2.FILE_STORAGE_READ)
    K, D = fs.getNode("camera_matrix").mat(), fs.getNode("distortion_coefficients").mat()
    p_cam = np.array([[0.3, -0.2, 1.0], [-0.8, 0.5, 0.7], [0.0, 0.01, 2.0]])
    uv, _ = cv2.fisheye.projectPoints(p_cam.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), K, D)
    np.testing.assert_allclose(uv.reshape(-1, 2), rig.cameras["side"].camera.project(p_cam), atol=1e-9)


# ---- ROS -----------------------------------------------------------------------------------------

def _ros_matrix(node, rows, cols):
    assert (node["rows"], node["cols"]) == (rows, cols)
    return np.array(node["data"], dtype=np.float64).reshape(rows, cols)


def test_ros_round_trip(rig, tmp_path):
    cams = {n: c for n, c in rig.cameras.items()}
    export_rig(rig, fmt="ros", out_dir=tmp_path / "ros")
    expect = {"front": ("plumb_bob", list(cams["front"].camera.dist)),
              "side": ("equidistant", list(cams["side"].camera.dist)),
              "top": ("plumb_bob", [0.0] * 5),
              "wrist": ("plumb_bob", list(cams["wrist"].camera.dist) + [0.0]),  # 4 -> 5 with k3 = 0
              "rational": ("rational_polynomial", list(cams["rational"].camera.dist)),
              "k3": ("plumb_bob", list(cams["k3"].camera.dist))}
    for name, rc in cams.items():
        info = yaml.safe_load((tmp_path / "ros" / f"{name}.yaml").read_text())
        cam = rc.camera
        assert (info["image_width"], info["image_height"], info["camera_name"]) == (cam.width, cam.height, name)
        K = _ros_matrix(info["camera_matrix"], 3, 3)
        assert np.array_equal(K, cam.K)
        assert np.array_equal(_ros_matrix(info["rectification_matrix"], 3, 3), np.eye(3))
        P = _ros_matrix(info["projection_matrix"], 3, 4)
        assert np.array_equal(P[:, :3], cam.K) and np.array_equal(P[:, 3], np.zeros(3))
        D = _ros_matrix(info["distortion_coefficients"], 1, len(info["distortion_coefficients"]["data"]))[0]
        if name in expect:
            model, coeffs = expect[name]
            assert info["distortion_model"] == model
            assert np.array_equal(D, coeffs)


def test_ros_tf_comment_is_the_pose(rig, tmp_path):
    """The static TF in the comment (x y z qx qy qz qw) rebuilds T_world_cam / T_link_cam."""
    export_rig(rig, fmt="ros", out_dir=tmp_path)
    for name in ("front", "wrist"):
        rc = rig.cameras[name]
        text = (tmp_path / f"{name}.yaml").read_text()
        vals = {k: float(v) for k, v in re.findall(r"--(x|y|z|qx|qy|qz|qw) (\S+)", text)}
        parent = re.search(r"--frame-id (\S+)", text).group(1)
        assert parent == (rc.mount if rc.is_mounted else "world")
        qx, qy, qz, qw = vals["qx"], vals["qy"], vals["qz"], vals["qw"]
        R = _matrix_from_qwxyz_by_hand(qw, qx, qy, qz)
        np.testing.assert_allclose(R, rc.T_parent_cam[:3, :3], atol=1e-12)
        np.testing.assert_allclose([vals["x"], vals["y"], vals["z"]], rc.T_parent_cam[:3, 3], atol=0)


# ---- COLMAP --------------------------------------------------------------------------------------

def _matrix_from_qwxyz_by_hand(qw, qx, qy, qz):
    """Rotation of a unit quaternion, written out (independent of rigtools.se3 and scipy)."""
    return np.array([[1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - qz * qw), 2 * (qx * qz + qy * qw)],
                     [2 * (qx * qy + qz * qw), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - qx * qw)],
                     [2 * (qx * qz - qy * qw), 2 * (qy * qz + qx * qw), 1 - 2 * (qx * qx + qy * qy)]])


def test_colmap_principal_point_functions():
    assert colmap_principal_point_from_opencv(0.0, 0.0) == (0.5, 0.5)
    assert colmap_principal_point_from_opencv(319.5, 239.5) == (320.0, 240.0)  # centre of a 640x480 image
    for cx, cy in [(321.37, 238.2), (0.0, -3.25), (1e3 / 3, 7.0)]:
        assert opencv_principal_point_from_colmap(*colmap_principal_point_from_opencv(cx, cy)) == \
            pytest.approx((cx, cy), abs=1e-12)


def test_colmap_pose_functions_round_trip(rig):
    for name in ("front", "side", "top"):
        T = rig.cameras[name].T_world_cam
        qwxyz, t = colmap_qwxyz_t_from_T_world_cam(T)
        assert qwxyz[0] >= 0 and abs(np.linalg.norm(qwxyz) - 1) < 1e-12
        np.testing.assert_allclose(T_world_cam_from_colmap_qwxyz_t(qwxyz, t), T, atol=1e-12)


def test_colmap_round_trip(rig, tmp_path):
    out = tmp_path / "colmap"
    notes: list[str] = []
    paths = export_rig(rig, fmt="colmap", out_dir=out, notes=notes)
    assert {"cameras.txt", "images.txt"} <= {p.name for p in paths}
    assert listing(out) == sorted(p.name for p in paths)
    assert any("'wrist'" in n and "mounted" in n for n in notes)
    assert any("'spare'" in n and "intrinsics only" in n for n in notes)

    rec = pycolmap.Reconstruction()
    rec.read_text(str(out))
    names = list(rig.cameras)
    assert rec.num_cameras() == len(names)
    expect_model = {"front": "OPENCV", "side": "OPENCV_FISHEYE", "top": "PINHOLE", "wrist": "OPENCV",
                    "wrist2": "OPENCV", "spare": "OPENCV", "rational": "FULL_OPENCV", "k3": "FULL_OPENCV"}
    rng = np.random.default_rng(0)
    p_cam = np.concatenate([rng.uniform(-0.4, 0.4, (50, 2)), rng.uniform(0.8, 3.0, (50, 1))], axis=1)
    for camera_id, name in enumerate(names, start=1):
        cam, ccam = rig.cameras[name].camera, rec.cameras[camera_id]
        assert ccam.model_name == expect_model[name]
        assert (ccam.width, ccam.height) == (cam.width, cam.height)
        params = np.array(ccam.params)
        assert params[0] == cam.fx and params[1] == cam.fy
        assert params[2] == cam.cx + 0.5 and params[3] == cam.cy + 0.5  # COLMAP: top-left pixel centre (0.5, 0.5)
        extra = params[4:]
        if cam.model == "opencv" and ccam.model_name == "OPENCV":
            assert np.array_equal(extra, cam.dist[:4])
        elif ccam.model_name == "FULL_OPENCV":
            assert np.array_equal(extra, (list(cam.dist) + [0.0] * 8)[:8])
        elif cam.model == "fisheye":
            assert np.array_equal(extra, cam.dist)
        # the same lens: COLMAP's projection is ours shifted by half a pixel
        np.testing.assert_allclose(ccam.img_from_cam(p_cam), cam.project(p_cam) + 0.5, atol=1e-8)

    # images.txt by hand: IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME, then a points line
    rows = [line.split() for line in (out / "images.txt").read_text().splitlines()
            if line.strip() and not line.startswith("#")]
    fixed = [n for n, rc in rig.cameras.items() if rc.T_world_cam is not None]
    assert [r[9] for r in rows] == fixed
    p_world = rng.uniform(-1, 1, (20, 3))
    for r in rows:
        name = r[9]
        assert int(r[8]) == names.index(name) + 1
        qw, qx, qy, qz, tx, ty, tz = map(float, r[1:8])
        R_cam_world = _matrix_from_qwxyz_by_hand(qw, qx, qy, qz)
        p_cam_colmap = p_world @ R_cam_world.T + [tx, ty, tz]
        T_world_cam = rig.cameras[name].T_world_cam
        p_cam_rig = np.linalg.solve(T_world_cam, np.c_[p_world, np.ones(len(p_world))].T).T[:, :3]
        np.testing.assert_allclose(p_cam_colmap, p_cam_rig, atol=1e-12)
        # camera centre -R^T t is the rig's camera position
        np.testing.assert_allclose(-R_cam_world.T @ [tx, ty, tz], T_world_cam[:3, 3], atol=1e-12)
        # pycolmap reads the same pose
        image = rec.images[int(r[0])]
        np.testing.assert_allclose(image.cam_from_world().matrix(), np.linalg.inv(T_world_cam)[:3], atol=1e-12)


# ---- Kalibr --------------------------------------------------------------------------------------

def test_kalibr_round_trip(tmp_path):
    cameras = {"front": CAMERAS["front"], "side": CAMERAS["side"], "top": CAMERAS["top"],
               "wrist": CAMERAS["wrist"], "wrist2": CAMERAS["wrist2"], "spare": CAMERAS["spare"]}
    rig = make_rig(tmp_path, cameras)
    notes: list[str] = []
    paths = export_rig(rig, fmt="kalibr", out_dir=tmp_path / "kalibr", notes=notes)
    assert [p.name for p in paths] == ["camchain.yaml"]
    chain = yaml.safe_load(paths[0].read_text())
    names = list(cameras)
    assert list(chain) == [f"cam{i}" for i in range(len(names))]
    for i, name in enumerate(names):
        c, rc = chain[f"cam{i}"], rig.cameras[name]
        cam = rc.camera
        assert c["camera_model"] == "pinhole"
        assert c["intrinsics"] == [cam.fx, cam.fy, cam.cx, cam.cy]  # Kalibr: OpenCV pixels, no shift
        assert c["resolution"] == [cam.width, cam.height]
        assert c["rostopic"] == f"/{name}/image_raw"
        if cam.model == "fisheye":
            assert (c["distortion_model"], c["distortion_coeffs"]) == ("equidistant", list(cam.dist))
        elif cam.model == "pinhole":
            assert (c["distortion_model"], c["distortion_coeffs"]) == ("radtan", [0.0] * 4)
        else:
            assert (c["distortion_model"], c["distortion_coeffs"]) == ("radtan", list(cam.dist[:4]))
    # fixed -> fixed: through world; T_cn_cnm1 maps a point in camera n-1 to camera n
    p_world = np.array([0.3, -0.2, 0.5, 1.0])
    for n, (prev, cur) in {1: ("front", "side"), 2: ("side", "top")}.items():
        T = np.array(chain[f"cam{n}"]["T_cn_cnm1"])
        p_prev = np.linalg.solve(rig.cameras[prev].T_world_cam, p_world)
        p_cur = np.linalg.solve(rig.cameras[cur].T_world_cam, p_world)
        np.testing.assert_allclose(T @ p_prev, p_cur, atol=1e-12)
    # mounted -> mounted on the same link: through the link
    T = np.array(chain["cam4"]["T_cn_cnm1"])
    p_link = np.array([0.01, 0.02, 0.2, 1.0])
    np.testing.assert_allclose(T @ np.linalg.solve(rig.cameras["wrist"].T_link_cam, p_link),
                               np.linalg.solve(rig.cameras["wrist2"].T_link_cam, p_link), atol=1e-12)
    # fixed -> mounted, and mounted -> intrinsics only: no rigid transform, none written
    assert "T_cn_cnm1" not in chain["cam0"] and "T_cn_cnm1" not in chain["cam3"]
    assert "T_cn_cnm1" not in chain["cam5"]
    assert any("cam3" in n for n in notes) and any("cam5" in n for n in notes)


# ---- what a format cannot hold -------------------------------------------------------------------

@pytest.mark.parametrize("fmt, camera, words", [
    ("ros", PRISM12, "thin-prism"), ("ros", TILT14, "tilt"),
    ("colmap", PRISM12, "thin-prism"), ("colmap", TILT14, "tilt"),
    ("kalibr", K3, "k3"), ("kalibr", RATIONAL, "k3"),
])
def test_unsupported_camera_is_one_line_input_error(tmp_path, fmt, camera, words):
    rig = make_rig(tmp_path, {"front": CAMERAS["front"], "odd": camera})
    out = tmp_path / "out"
    with pytest.raises(InputError) as info:
        export_rig(rig, fmt=fmt, out_dir=out)
    msg = str(info.value)
    assert "\n" not in msg and "camera 'odd'" in msg and "rig.yaml" in msg and words in msg
    assert not out.exists()  # nothing written, not even the supported camera


def test_opencv_holds_every_model(tmp_path):
    rig = make_rig(tmp_path, {"a": PRISM12, "b": TILT14, "c": RATIONAL})
    export_rig(rig, fmt="opencv", out_dir=tmp_path / "o")
    fs = cv2.FileStorage(str(tmp_path / "o" / "b.yaml"), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("distortion_coefficients").mat().reshape(-1), TILT14["dist"])


def test_camera_name_that_is_no_file_name(tmp_path):
    rig = make_rig(tmp_path, {"../evil": CAMERAS["front"]})
    for exporter in (export_opencv, export_ros, export_colmap, export_kalibr):
        with pytest.raises(InputError, match=r"camera '\.\./evil'"):
            exporter(rig)


def test_a_rig_with_kinematic_offsets_is_exported_with_a_note_saying_what_no_format_holds(tmp_path, capsys):
    """``calib handeye`` may write joint offsets into the rig; no format holds them, and T_link_cam through
    the nominal arm is off by their effect: the export (the contract's command, unchanged) says so."""
    text = EXAMPLE_RIG.read_text()
    plain = "robot: {urdf: 'builtin:franka_panda'}"
    assert plain in text
    rig = tmp_path / "rig.yaml"
    rig.write_text(text.replace(plain, "robot: {urdf: 'builtin:franka_panda', joint_offsets_rad: {panda_joint7: 0.05}}"))
    rc, out, err = run_cli(["rig", "export", "--rig", rig, "--format", "ros", "--out", tmp_path / "r"], capsys)
    assert rc == 0, err
    assert "note: the robot carries kinematic offsets (robot.joint_offsets_rad: panda_joint7 0.05)" in out
    rc, out, err = run_cli(["rig", "export", "--rig", EXAMPLE_RIG, "--format", "ros", "--out", tmp_path / "p"], capsys)
    assert rc == 0 and "kinematic offsets" not in out


# ---- output folder -------------------------------------------------------------------------------

def test_output_folder_rules(rig, tmp_path):
    as_file = tmp_path / "file"
    as_file.write_text("x")
    with pytest.raises(InputError, match="not a folder"):
        export_rig(rig, fmt="opencv", out_dir=as_file)
    assert as_file.read_text() == "x"
    nested = tmp_path / "a" / "b"
    export_rig(rig, fmt="opencv", out_dir=nested)  # created
    export_rig(rig, fmt="opencv", out_dir=nested)  # exists: fine, replaced
    assert listing(nested) == sorted(f"{n}.yaml" for n in rig.cameras)


def test_refuses_to_overwrite_the_rig(tmp_path):
    rig = make_rig(tmp_path, {"front": CAMERAS["front"]}, name="front.yaml")
    with pytest.raises(InputError, match="overwrite an input"):
        export_rig(rig, fmt="opencv", out_dir=tmp_path)
    assert yaml.safe_load((tmp_path / "front.yaml").read_text())["version"] == 1


def test_rig_is_not_modified(rig, tmp_path):
    before_text, before = rig.source.read_text(), dump_rig(rig)
    for fmt in ("opencv", "ros", "colmap"):
        export_rig(rig, fmt=fmt, out_dir=tmp_path / fmt)
    assert rig.source.read_text() == before_text and dump_rig(rig) == before
    assert rig_to_dict(rig)["cameras"]["front"]["K"] == CAMERAS["front"]["K"]
    assert isinstance(rig.cameras["front"].camera, Camera)


# ---- command line --------------------------------------------------------------------------------

@pytest.mark.parametrize("fmt, files", [
    ("opencv", ["fixed.yaml", "wrist.yaml"]), ("ros", ["fixed.yaml", "wrist.yaml"]),
    ("colmap", ["cameras.txt", "images.txt"]), ("kalibr", ["camchain.yaml"])])
def test_cli_exports_the_example(tmp_path, capsys, fmt, files):
    out = tmp_path / fmt
    rc, stdout, err = run_cli(["rig", "export", "--rig", EXAMPLE_RIG, "--format", fmt, "--out", out], capsys)
    assert rc == 0, err
    assert err == ""
    assert set(files) <= set(listing(out))
    assert not [n for n in listing(out) if n.startswith(".")]
    if fmt == "colmap":
        assert "note: camera 'wrist' is mounted" in stdout


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"version": 1, "cameras": {"odd": K3}}))
    rc, _, err = run_cli(["rig", "export", "--rig", bad, "--format", "kalibr", "--out", tmp_path / "k"], capsys)
    assert rc == 2 and len(err.splitlines()) == 1 and "camera 'odd'" in err and "bad.yaml" in err, err
    assert not (tmp_path / "k").exists()

    broken = tmp_path / "broken.yaml"
    broken.write_text(EXAMPLE_RIG.read_text().replace("K:", "Q:", 1))
    rc, _, err = run_cli(["rig", "export", "--rig", broken, "--format", "colmap", "--out", tmp_path / "c"], capsys)
    assert rc == 2 and len(err.splitlines()) == 1 and "broken.yaml" in err and "'K'" in err, err
    assert "Traceback" not in err

    as_file = tmp_path / "out.txt"
    as_file.write_text("")
    rc, _, err = run_cli(["rig", "export", "--rig", EXAMPLE_RIG, "--format", "ros", "--out", as_file], capsys)
    assert rc == 2 and len(err.splitlines()) == 1 and "out.txt" in err, err

    rc, _, err = run_cli(["rig", "export", "--rig", EXAMPLE_RIG, "--format", "nope", "--out", tmp_path], capsys)
    assert rc == 2 and len(err.splitlines()) == 1, err
