"""The calibration-session reader (CONTRACT.md "Calibration session") and time matching on a
simulated moving Panda with Unix timestamps and a camera clock 40 ms ahead of the robot's."""

from decimal import Decimal

import numpy as np
import pytest
import yaml
from session_folders import AMPLITUDE_RAD, OMEGA_RAD_S, T0_UNIX_S, image_name_s, q_true, write_session

from calib.session import load_session
from rigtools.errors import InputError
from rigtools.robot import load_robot

OFFSET_S = 0.04


def test_session_loads_with_exact_unix_times(tmp_path):
    root = write_session(tmp_path / "s", time_offset_s=OFFSET_S)
    s = load_session(root, time_offset_s=OFFSET_S)
    assert s.cameras == ("wrist", "fixed") and s.board_link is None
    assert s.rig.cameras["wrist"].mount == "panda_hand" and not s.rig.cameras["wrist"].has_pose
    assert not s.rig.cameras["fixed"].has_pose
    assert s.t_ref_s == int(T0_UNIX_S) and s.joints.joint_names == tuple(f"panda_joint{i}" for i in range(1, 8))
    wrist = s.images["wrist"]
    assert [im.path.name for im in wrist] == [f"{image_name_s(t, OFFSET_S)}.png" for t in (0.5, 1.2345, 2.0, 3.3)]
    # times relative to the reference, exact to float64 of the small difference (not of 1.7e9)
    for im in wrist:
        assert im.t_cam_s == float(Decimal(im.path.stem) - s.t_ref_s)
    assert np.allclose(s.t_robot_s("wrist") - (float(T0_UNIX_S) - s.t_ref_s), [0.5, 1.2345, 2.0, 3.3], atol=1e-12)
    naive = np.array([float(im.path.stem) for im in wrist]) - float(T0_UNIX_S) - OFFSET_S   # float64 at 1.7e9
    assert np.abs(naive - [0.5, 1.2345, 2.0, 3.3]).max() > 1e-8                            # what the reference avoids


@pytest.mark.parametrize("rate_hz, bound_rad", [(100.0, 2e-5), (20.0, 5e-4)])
def test_joints_interpolated_at_image_times(tmp_path, rate_hz, bound_rad):
    """Linear per joint: error within max|q''| dt^2 / 8 (the simulated sines' A w^2); a capture between
    log rows still gets its own joints."""
    root = write_session(tmp_path / "s", log_rate_hz=rate_hz, time_offset_s=OFFSET_S)
    s = load_session(root, time_offset_s=OFFSET_S)
    t_capture = np.array([0.5, 1.2345, 2.0, 3.3])
    q = s.joints_at_images("wrist")
    err = np.abs(q - q_true(t_capture)).max()
    dt = 1 / rate_hz
    q_dd_max = float(np.max(AMPLITUDE_RAD * OMEGA_RAD_S ** 2))
    assert err <= q_dd_max * dt ** 2 / 8 * 1.01 + 1e-11 and err < bound_rad
    # a capture at a row's time gets that row exactly (t = 2.0 is a row at both rates)
    row = int(np.argmin(np.abs(s.joints.t_s - (s.joints.t_s[0] + 2.0))))
    assert np.array_equal(q[2], s.joints.q[row])


def test_offset_sign_camera_minus_robot(tmp_path):
    """Images stamped by a camera clock 40 ms ahead: with the offset the wrist camera sits where the
    robot was; ignoring it (or the opposite sign) puts it millimetres off while the arm moves."""
    root = write_session(tmp_path / "s", time_offset_s=OFFSET_S)
    robot = load_robot()
    t_capture = np.array([0.5, 1.2345, 2.0, 3.3])
    p_true = robot.fk(q_true(t_capture), "panda_hand")[:, :3, 3]
    err_mm = {}
    for offset in (OFFSET_S, 0.0, -OFFSET_S):
        q = load_session(root, time_offset_s=offset).joints_at_images("wrist")
        err_mm[offset] = 1e3 * np.linalg.norm(robot.fk(q, "panda_hand")[:, :3, 3] - p_true, axis=-1).max()
    assert err_mm[OFFSET_S] < 0.01
    assert err_mm[0.0] > 3 and err_mm[-OFFSET_S] > 1.5 * err_mm[0.0]
    per_camera = load_session(root, time_offset_s={"wrist": OFFSET_S, "fixed": 0.0})
    assert per_camera.time_offset_s == {"wrist": OFFSET_S, "fixed": 0.0}


def _edit_yaml(path, fn):
    data = yaml.safe_load(path.read_text())
    fn(data)
    path.write_text(yaml.safe_dump(data))


def _bad_cases():
    def missing_folder(root):
        for p in (root / "fixed").iterdir():
            p.unlink()
        (root / "fixed").rmdir()
        return root / "fixed", "camera folder missing"

    def not_a_timestamp(root):
        p = next((root / "wrist").iterdir())
        p.rename(root / "wrist" / "frame_0001.png")
        return root / "wrist" / "frame_0001.png", "not a timestamp"

    def no_images(root):
        for p in (root / "fixed").iterdir():
            p.unlink()
        (root / "fixed" / "notes.txt").write_text("x")
        return root / "fixed", "no images"

    def camera_not_in_rig(root):
        _edit_yaml(root / "session.yaml", lambda d: d["cameras"].append("left"))
        (root / "left").mkdir()
        return root / "session.yaml", "camera 'left' is not in the rig"

    def joints_without_t(root):
        text = (root / "joints.csv").read_text()
        (root / "joints.csv").write_text(text.replace("t,panda_joint1", "time,panda_joint1", 1))
        return root / "joints.csv", "missing column t"

    def joints_without_joint(root):
        text = (root / "joints.csv").read_text()
        (root / "joints.csv").write_text(text.replace("panda_joint4", "joint4", 1))
        return root / "joints.csv", "missing column panda_joint4"

    def image_after_log(root):
        (root / "wrist" / f"{image_name_s(4.5, OFFSET_S)}.png").write_bytes(
            next((root / "wrist").iterdir()).read_bytes())
        return root / "wrist" / f"{image_name_s(4.5, OFFSET_S)}.png", "outside joints.csv's span"

    def wrong_size(root):
        import cv2
        p = next((root / "wrist").iterdir())
        cv2.imwrite(str(p), np.zeros((10, 20), np.uint8))
        return p, "image is 20x10"

    return [missing_folder, not_a_timestamp, no_images, camera_not_in_rig, joints_without_t, joints_without_joint,
            image_after_log, wrong_size]


@pytest.mark.parametrize("case", _bad_cases(), ids=lambda f: f.__name__)
def test_refusals_are_one_line_naming_the_file(tmp_path, case):
    root = write_session(tmp_path / "s", time_offset_s=OFFSET_S)
    path, words = case(root)
    with pytest.raises(InputError) as err:
        load_session(root, time_offset_s=OFFSET_S)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and words in msg, msg


def test_offset_moves_an_image_out_of_the_log(tmp_path):
    """The span check is in the robot's clock: an image 30 ms before the log's end, taken by a camera
    50 ms behind the robot (offset -0.05), falls after it."""
    root = write_session(tmp_path / "s", time_offset_s=0.0, image_times_s={"wrist": [1.0, 3.97], "fixed": [1.0]})
    load_session(root, time_offset_s=0.0)
    with pytest.raises(InputError, match="outside joints.csv's span"):
        load_session(root, time_offset_s=-0.05)
    # a fixed camera with a fixed board needs no joints: its times are not checked
    root2 = write_session(tmp_path / "s2", time_offset_s=0.0, image_times_s={"wrist": [1.0], "fixed": [9.0]})
    assert len(load_session(root2).images["fixed"]) == 1
    # a board on the hand: the fixed camera's images need joints too
    root3 = write_session(tmp_path / "s3", time_offset_s=0.0, image_times_s={"wrist": [1.0], "fixed": [9.0]},
                          board="panda_hand")
    with pytest.raises(InputError, match="outside joints.csv's span"):
        load_session(root3)


def _drop_intrinsics(camera: str):
    def edit(rig):
        for key in ("K", "dist", "width", "height", "model"):
            rig["cameras"][camera].pop(key)
    return edit


def test_a_camera_without_intrinsics_only_for_calibrate(tmp_path):
    """A session camera without K: refused by default in one line naming the rig and the camera; with
    ``intrinsics_optional`` (``--intrinsics calibrate``) its size comes from its images, its model from
    the rig or opencv, and the session names it. dist without K is half the intrinsics: refused."""
    root = write_session(tmp_path / "s", time_offset_s=OFFSET_S)
    _edit_yaml(root / "rig.yaml", _drop_intrinsics("wrist"))
    with pytest.raises(InputError) as err:
        load_session(root, time_offset_s=OFFSET_S)
    assert str(err.value) == (f"{root / 'rig.yaml'}: camera 'wrist' has no intrinsics: give them, or use "
                              "--intrinsics calibrate")
    s = load_session(root, time_offset_s=OFFSET_S, intrinsics_optional=True)
    assert s.without_intrinsics == ("wrist",) and s.rig.cameras["wrist"].mount == "panda_hand"
    cam = s.rig.cameras["wrist"].camera
    assert (cam.width, cam.height, cam.model) == (640, 480, "opencv") and len(s.images["wrist"]) == 4
    _edit_yaml(root / "rig.yaml", lambda d: d["cameras"]["wrist"].update(model="fisheye", width=320))
    with pytest.raises(InputError, match="image is 640x480 but camera 'wrist' is 320x480"):
        load_session(root, time_offset_s=OFFSET_S, intrinsics_optional=True)
    _edit_yaml(root / "rig.yaml", lambda d: d["cameras"]["wrist"].update(width=640))
    s = load_session(root, time_offset_s=OFFSET_S, intrinsics_optional=True)
    assert s.rig.cameras["wrist"].camera.model == "fisheye"
    _edit_yaml(root / "rig.yaml", lambda d: d["cameras"]["wrist"].update(dist=[0.1, 0.0, 0.0, 0.0]))
    with pytest.raises(InputError, match="camera 'wrist' has dist but no K"):
        load_session(root, time_offset_s=OFFSET_S, intrinsics_optional=True)


@pytest.mark.parametrize("board", ["fixed", "panda_hand"])
def test_a_fixed_camera_without_intrinsics_needs_the_board_to_move(tmp_path, board):
    """A fixed camera looking at a fixed board sees one pose of it: no intrinsics from that, refused even for
    calibrate; with the board on the hand it sees many, and ``fixed:`` alone (no entry) is accepted."""
    root = write_session(tmp_path / "s", time_offset_s=OFFSET_S, board=board)
    _edit_yaml(root / "rig.yaml", lambda d: d["cameras"].update(fixed=None))
    if board == "fixed":
        with pytest.raises(InputError) as err:
            load_session(root, time_offset_s=OFFSET_S, intrinsics_optional=True)
        assert str(err.value) == (f"{root / 'rig.yaml'}: camera 'fixed' sees the fixed board from one pose only: its "
                                  "intrinsics cannot be calibrated from this session; give them in the rig or "
                                  "calibrate it first with anyview calib intrinsics")
    else:
        s = load_session(root, time_offset_s=OFFSET_S, intrinsics_optional=True)
        assert s.without_intrinsics == ("fixed",) and not s.rig.cameras["fixed"].has_pose
        assert s.rig.cameras["fixed"].camera.width == 640
