"""ROS bags written by rosbags itself -> calibration session folders -> read back by load_session."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from bag_files import DELAY_NS, PANDA, T0_NS, pattern, q_at, write_bag
from clitools import assert_one_line_error, run_cli
from session_folders import write_session

from calib.bag import bag_to_session, decode_image, ns_text
from calib.session import load_session
from rigtools.errors import InputError

WRIST_T = [0.2, 0.5123456789, 0.9]
FIXED_T = [0.3, 0.7]


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    """rig.yaml (wrist on panda_hand without T_link_cam, fixed without pose) and target.yaml."""
    return write_session(tmp_path_factory.mktemp("rig") / "s")


def _bag(tmp_path: Path, version: int, storage: str = "sqlite3", *, wrist=("rgb8", 3), fixed=("jpeg", 3), **kw):
    cams = {"/wrist/image_raw": (wrist[0], WRIST_T, pattern(640, 480, 1, wrist[1], np.uint16 if wrist[0] == "mono16"
                                                           else np.uint8)),
            "/fixed/image/compressed": (fixed[0], FIXED_T, pattern(640, 480, 2, fixed[1]))}
    path = tmp_path / ("capture.bag" if version == 1 else "capture")
    return write_bag(path, version=version, storage=storage, cameras=cams, **kw), cams


def _session(bag, files, out, **kw):
    return bag_to_session(bag=bag, images={"/wrist/image_raw": "wrist", "/fixed/image/compressed": "fixed"},
                          joints_topic="/joint_states", rig=files / "rig.yaml", target=files / "target.yaml",
                          board="fixed", out=out, **kw)


def _rel_s(t_ns: int, t_ref_s: int) -> float:
    return (t_ns - t_ref_s * 1_000_000_000) / 1e9


@pytest.mark.parametrize("version,storage,single_mcap", [(1, "sqlite3", False), (2, "sqlite3", False),
                                                         (2, "mcap", False), (2, "mcap", True)])
def test_bag_to_session_round_trip(tmp_path, files, version, storage, single_mcap):
    bag, cams = _bag(tmp_path, version, storage)
    if single_mcap:
        bag = next(bag.glob("*.mcap"))
    out, _ = _session(bag, files, tmp_path / "session")
    s = load_session(out)
    assert s.cameras == ("wrist", "fixed") and s.board == "fixed"
    # joints: only the rig's (the gripper dropped), in the URDF's order, values and times exact
    assert (out / "joints.csv").read_text().splitlines()[0] == "t," + ",".join(PANDA)
    t_ns = T0_NS + np.arange(51) * 20_000_000
    assert s.joints.t_s.tolist() == [_rel_s(int(t), s.t_ref_s) for t in t_ns]
    assert np.array_equal(s.joints.q, np.stack([q_at((t - T0_NS) / 1e9) for t in t_ns]))
    # images: named by the header stamp (exact ns), rgb8 pixels identical, JPEG within its tolerance
    for cam, topic, times in (("wrist", "/wrist/image_raw", WRIST_T), ("fixed", "/fixed/image/compressed", FIXED_T)):
        stamps = [T0_NS + int(round(t * 1e9)) for t in times]
        assert [im.path.name for im in s.images[cam]] == [f"{ns_text(t)}.png" for t in stamps]
        assert [im.t_cam_s for im in s.images[cam]] == [_rel_s(t, s.t_ref_s) for t in stamps]
        for im in s.images[cam]:
            got = cv2.imread(str(im.path), cv2.IMREAD_UNCHANGED)
            if cam == "wrist":
                assert np.array_equal(got, cv2.cvtColor(cams[topic][2], cv2.COLOR_RGB2BGR))
            else:
                assert np.abs(got.astype(int) - cams[topic][2]).max() <= 8
    assert s.joints_at_images("wrist")[1] == pytest.approx(q_at(0.5123456789), abs=2e-4)
    assert not list(tmp_path.glob(".session*"))       # no staging folder left


def test_mono16_png_and_receive_times(tmp_path, files):
    bag, cams = _bag(tmp_path, 1, wrist=("mono16", 1), fixed=("png", 3))
    out, _ = _session(bag, files, tmp_path / "session", stamp="receive")
    s = load_session(out)
    stamps = [T0_NS + int(round(t * 1e9)) + DELAY_NS for t in WRIST_T]
    assert [im.path.name for im in s.images["wrist"]] == [f"{ns_text(t)}.png" for t in stamps]
    assert s.joints.t_s[0] == _rel_s(T0_NS + DELAY_NS, s.t_ref_s)
    wrist = cv2.imread(str(s.images["wrist"][0].path), cv2.IMREAD_UNCHANGED)
    assert wrist.dtype == np.uint16 and np.array_equal(wrist, cams["/wrist/image_raw"][2])
    fixed = cv2.imread(str(s.images["fixed"][0].path), cv2.IMREAD_UNCHANGED)
    assert np.array_equal(fixed, cams["/fixed/image/compressed"][2])


def _image_msg(encoding: str, img: np.ndarray, *, big_endian: bool = False, pad: int = 0):
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    h, w = img.shape[:2]
    rows = np.ascontiguousarray(img.astype(img.dtype.newbyteorder(">")) if big_endian else img).view(np.uint8)
    rows = rows.reshape(h, -1)
    rows = np.concatenate([rows, np.full((h, pad), 7, np.uint8)], axis=1)
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="c")
    return T["sensor_msgs/msg/Image"](header=header, height=h, width=w, encoding=encoding,
                                      is_bigendian=int(big_endian), step=rows.shape[1], data=rows.reshape(-1))


@pytest.mark.parametrize("encoding,channels,convert", [
    ("bgr8", 3, None), ("mono8", 1, None), ("rgba8", 4, cv2.COLOR_RGBA2BGRA), ("rgb8", 3, cv2.COLOR_RGB2BGR)])
def test_decode_raw_encodings_with_row_padding(encoding, channels, convert):
    img = pattern(13, 5, 3, channels)
    got = decode_image(_image_msg(encoding, img, pad=3), "sensor_msgs/msg/Image")
    assert np.array_equal(got, img if convert is None else cv2.cvtColor(img, convert))


def test_decode_big_endian_mono16_and_refusals():
    img = pattern(9, 4, 1, 1, np.uint16)
    assert np.array_equal(decode_image(_image_msg("mono16", img, big_endian=True), "sensor_msgs/msg/Image"), img)
    with pytest.raises(ValueError, match="encoding 'yuv422' is not supported"):
        decode_image(_image_msg("yuv422", pattern(4, 2, 1, 2)), "sensor_msgs/msg/Image")
    short = _image_msg("rgb8", pattern(4, 2, 1, 3))
    with pytest.raises(ValueError, match="does not hold 5x2 rgb8"):
        decode_image(type(short)(header=short.header, height=2, width=5, encoding="rgb8", is_bigendian=0, step=12,
                                 data=short.data), "sensor_msgs/msg/Image")


def _cli(bag, files, out, images=("/wrist/image_raw=wrist", "/fixed/image/compressed=fixed"), joints="/joint_states"):
    return ["calib", "session-from-bag", "--bag", bag, "--images", *images, "--joints", joints, "--rig",
            files / "rig.yaml", "--target", files / "target.yaml", "--board", "fixed", "--out", out]


def test_cli_writes_a_session(tmp_path, files, capsys):
    bag, _ = _bag(tmp_path, 2, "mcap")
    rc, out, err = run_cli(_cli(bag, files, tmp_path / "s"), capsys)
    assert rc == 0, err
    assert "camera 'wrist' (/wrist/image_raw): 3 images" in out and "51 rows" in out
    assert len(load_session(tmp_path / "s").images["fixed"]) == 2
    rc, out, err = run_cli(["calib", "session-from-bag", "--help"], capsys)
    assert rc == 0 and "example:" in out and "--stamp" in out


def test_cli_refusals_one_line_nothing_written(tmp_path, files, capsys):
    bag, _ = _bag(tmp_path, 1)
    cases = [
        (dict(images=("/wrist/image=wrist",)),
         ["no topic '/wrist/image'", "/joint_states (sensor_msgs/msg/JointState"]),
        (dict(images=("/joint_states=wrist",)), ["'/joint_states' carries sensor_msgs/msg/JointState"]),
        (dict(joints="/wrist/image_raw"), ["'/wrist/image_raw' carries sensor_msgs/msg/Image, not"]),
        (dict(images=("/wrist/image_raw=left",)), ["no camera 'left'"]),
        (dict(images=("wrist",)), ["expected TOPIC=CAMERA"]),
    ]
    for kw, names in cases:
        rc, _, err = run_cli(_cli(bag, files, tmp_path / "s", **kw), capsys)
        assert_one_line_error(rc, err, *names)
        assert not (tmp_path / "s").exists() and not list(tmp_path.glob(".s.*"))


def test_refusals_of_the_bag_contents(tmp_path, files, capsys):
    cases = [(dict(joint_names=["finger_a", "finger_b"]), ["names no joint of the rig's robot", "panda_joint1"]),
             (dict(joint_names=PANDA[:6]), ["lacks joint panda_joint7"]),
             (dict(wrist=("yuv422", 2)), ["encoding 'yuv422' is not supported"]),
             (dict(stamp_zero=True), ["no header stamp", "--stamp receive"])]
    for k, (kw, names) in enumerate(cases):
        (tmp_path / str(k)).mkdir()
        bag, _ = _bag(tmp_path / str(k), 2, **kw)
        rc, _, err = run_cli(_cli(bag, files, tmp_path / "s"), capsys)
        assert_one_line_error(rc, err, str(bag), *names)
        assert not (tmp_path / "s").exists() and not list(tmp_path.glob(".s.*"))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    with pytest.raises(InputError, match="not an empty folder"):
        _session(bag, files, tmp_path / "full")
    with pytest.raises(InputError, match="must not be inside the bag"):
        _session(bag, files, bag / "s")


def test_board_on_a_link_fixed_camera_only(tmp_path, files):
    bag, cams = _bag(tmp_path, 2, "mcap")
    out, capture = bag_to_session(bag=bag, images={"/fixed/image/compressed": "fixed"}, joints_topic="/joint_states",
                                  rig=files / "rig.yaml", target=files / "target.yaml", board="panda_link8",
                                  out=tmp_path / "s")
    s = load_session(out)
    assert s.cameras == ("fixed",) and s.board_link == "panda_link8"
    assert s.joints.joint_names == tuple(PANDA) and capture.joints.skipped == {}
    assert s.joints_at_images("fixed")[0] == pytest.approx(q_at(FIXED_T[0]), abs=2e-4)


def test_not_a_bag(tmp_path, files, capsys):
    (tmp_path / "x.bag").write_text("not a bag")
    (tmp_path / "folder").mkdir()
    for bag, names in ((tmp_path / "x.bag", ["not a readable bag"]), (tmp_path / "missing.bag", ["bag not found"]),
                       (tmp_path / "folder", ["not a readable bag", "metadata"])):
        rc, _, err = run_cli(_cli(bag, files, tmp_path / "s"), capsys)
        assert_one_line_error(rc, err, str(bag), *names)
        assert not (tmp_path / "s").exists()


def test_image_outside_the_joint_log_names_the_session_not_the_staging_folder(tmp_path, files, capsys):
    bag = write_bag(tmp_path / "late.bag", version=1,
                    cameras={"/wrist/image_raw": ("rgb8", [0.5, 1.5], pattern(640, 480, 1, 3))})
    rc, _, err = run_cli(_cli(bag, files, tmp_path / "s", images=("/wrist/image_raw=wrist",)), capsys)
    line = assert_one_line_error(rc, err, str(tmp_path / "s" / "wrist"), "outside joints.csv's span")
    assert ".writing" not in line and not (tmp_path / "s").exists() and not list(tmp_path.glob(".s.*"))


def test_a_rig_without_intrinsics_makes_a_session_for_calibrate(tmp_path, files, capsys):
    """A rig whose wrist camera has no K (a session for calib rig --intrinsics calibrate): the wrist's size
    comes from its images; without ``intrinsics_optional`` it is refused before the bag is read."""
    import yaml

    rig = yaml.safe_load((files / "rig.yaml").read_text())
    for key in ("K", "dist", "width", "height", "model"):
        del rig["cameras"]["wrist"][key]
    given = tmp_path / "files"
    given.mkdir()
    (given / "rig.yaml").write_text(yaml.safe_dump(rig))
    (given / "target.yaml").write_text((files / "target.yaml").read_text())
    bag, _ = _bag(tmp_path, 2, "mcap")
    with pytest.raises(InputError, match="camera 'wrist' has no intrinsics: give them, or use --intrinsics calibrate"):
        _session(bag, given, tmp_path / "refused")
    assert not (tmp_path / "refused").exists()
    rc, _, err = run_cli(_cli(bag, given, tmp_path / "s"), capsys)
    assert rc == 0, err
    s = load_session(tmp_path / "s", intrinsics_optional=True)
    wrist = s.rig.cameras["wrist"].camera
    assert s.without_intrinsics == ("wrist",) and (wrist.width, wrist.height) == (640, 480)
