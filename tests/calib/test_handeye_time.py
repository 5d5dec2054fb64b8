"""``calib handeye --time-offset``: images named by camera-clock timestamps, a TUM pose log in the
robot's clock 40 ms behind (Unix times); a joint log of a robot that moves at the image times."""

from decimal import Decimal

import cv2
import numpy as np
import pytest
import yaml
from clitools import run_cli, run_cli_anyview_lines

from calib.synthetic import synthetic_handeye_session
from calib.targets import AprilGrid, target_to_dict
from conftest import TRUE_OPENCV
from rigtools.rig import Rig, RigCamera, load_rig, save_rig
from rigtools.robot import load_robot
from rigtools.se3 import tum_row_from_transform

GRID = AprilGrid(6, 6, 0.04, 0.3)
T0 = Decimal("1712345678.000000")
OFFSET_S = 0.04


@pytest.fixture(scope="module")
def session():
    """One rendered 8-capture eye-in-hand session for every test here (rendering is most of their cost)."""
    return synthetic_handeye_session(GRID, TRUE_OPENCV, mode="eye-in-hand", n_captures=8, seed=7)


def test_handeye_from_tum_poses_with_a_clock_offset(tmp_path, capsys, session):
    L = load_robot().fk(session.q_logged, "panda_link8")
    (tmp_path / "images").mkdir()
    rows = []
    for k, (view, T) in enumerate(zip(session.views, L)):
        t_robot = T0 + Decimal(2 * k)
        rows.append(f"{t_robot:.6f} " + " ".join(f"{v:.12f}" for v in tum_row_from_transform(T)))
        cv2.imwrite(str(tmp_path / "images" / f"{t_robot + Decimal(str(OFFSET_S)):.6f}.png"), view.image)
    (tmp_path / "poses.tum").write_text("\n".join(rows) + "\n")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    base = ["calib", "handeye", "--rig", tmp_path / "rig.yaml", "--camera", "wrist", "--mode", "eye-in-hand",
            "--target", tmp_path / "t.yaml", "--images", tmp_path / "images", "--quiet",
            "--poses", tmp_path / "poses.tum", "--pose-format", "tum", "--max-time-diff-s", "0.001"]
    # the offset ignored: every image is 40 ms from its pose
    code, _, err = run_cli_anyview_lines(base + ["--out", tmp_path / "none.yaml"], capsys)
    assert code == 2 and len(err) == 1 and "poses.tum" in err[0] and "no pose within 0.001 s" in err[0]
    assert not (tmp_path / "none.yaml").exists()
    code, _, err = run_cli(base + ["--out", tmp_path / "he.yaml", "--time-offset", "0.04"], capsys)
    assert code == 0, err
    rc = load_rig(tmp_path / "he.yaml").cameras["wrist"]
    assert rc.calibration["handeye"]["time_offset_s"] == OFFSET_S
    assert np.linalg.norm(rc.T_link_cam[:3, 3] - session.T_true[:3, 3]) < 2e-3
    # poses without --link are read as the flange's (right here), but a libfranka O_T_EE log is panda_hand_tcp's
    # and would fit as well, 10 cm off: said once, and recorded
    warned = [line for line in err.splitlines() if line.startswith("warning: --poses read as T_world_panda_link8")]
    assert len(warned) == 1 and "--link panda_hand_tcp" in warned[0], err
    assert rc.calibration["handeye"]["link_given"] is False and rc.calibration["handeye"]["time_offset_given"] is True
    # --time-offset means nothing where each row names its image
    names = sorted(p.name for p in (tmp_path / "images").iterdir())
    (tmp_path / "c.csv").write_text("image," + ",".join(session.joint_names) + "\n" + "\n".join(
        n + "," + ",".join(f"{v:.9f}" for v in q) for n, q in zip(names, session.q_logged)) + "\n")
    code, _, err = run_cli_anyview_lines(["calib", "handeye", "--rig", tmp_path / "rig.yaml", "--camera", "wrist",
                                          "--mode", "eye-in-hand", "--target", tmp_path / "t.yaml", "--images",
                                          tmp_path / "images", "--captures", tmp_path / "c.csv", "--time-offset", "0.1",
                                          "--out", tmp_path / "x.yaml"], capsys)
    assert code == 2 and len(err) == 1 and "c.csv" in err[0] and "--time-offset needs images matched by time" in err[0]


def test_handeye_from_a_joint_log_with_images_named_by_time(tmp_path, capsys, session):
    """--captures as a joint log (column t): the robot holds each station 20 ms around its capture and
    moves between stations; images are stamped by a camera clock 40 ms ahead."""
    (tmp_path / "images").mkdir()
    lines = ["t," + ",".join(session.joint_names)]
    for k, (view, q) in enumerate(zip(session.views, session.q_logged)):
        t_capture = T0 + Decimal(2 * k + 1)
        for dt in ("-0.01", "0.01"):
            lines.append(f"{t_capture + Decimal(dt):.6f}," + ",".join(f"{v:.12f}" for v in q))
        cv2.imwrite(str(tmp_path / "images" / f"{t_capture + Decimal(str(OFFSET_S)):.6f}.png"), view.image)
    (tmp_path / "joints.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    base = ["calib", "handeye", "--rig", tmp_path / "rig.yaml", "--camera", "wrist", "--mode", "eye-in-hand",
            "--target", tmp_path / "t.yaml", "--images", tmp_path / "images", "--quiet",
            "--captures", tmp_path / "joints.csv"]
    code, out, err = run_cli_anyview_lines(base + ["--out", tmp_path / "he.yaml", "--time-offset", "0.04"], capsys)
    assert code == 0, err
    assert "skipped" not in out
    rc = load_rig(tmp_path / "he.yaml").cameras["wrist"]
    assert rc.calibration["handeye"]["time_offset_s"] == OFFSET_S
    err_with_mm = 1e3 * np.linalg.norm(rc.T_link_cam[:3, 3] - session.T_true[:3, 3])
    assert err_with_mm < 2
    # the offset ignored: each image gets the joints 30 ms into the move to the next station (the last
    # one falls after the log): the session no longer fits, and the guard says so
    code, _, err = run_cli_anyview_lines(base + ["--out", tmp_path / "he0.yaml"], capsys)
    assert code == 2 and len(err) == 1 and "joints.csv" in err[0] and "does not fit this session" in err[0]
    assert not (tmp_path / "he0.yaml").exists()


def test_a_robot_moving_at_the_images_without_time_offset_is_warned(tmp_path, capsys, session):
    """A joint log of a robot passing each capture at up to 0.3 rad/s, the camera clock 20 ms ahead:
    without --time-offset the session still fits (exit 0, the transform millimetres off), so the
    guess of 0 is said and recorded; the right --time-offset fits it exactly, without that warning."""
    true_s = 0.02
    rng = np.random.default_rng(1)
    (tmp_path / "images").mkdir()
    lines = ["t," + ",".join(session.joint_names)]
    for k, (view, q) in enumerate(zip(session.views, session.q_true)):
        v = rng.normal(size=q.shape)
        v *= 0.3 / np.abs(v).max()
        t_capture = T0 + Decimal(2 * k + 1)
        for i in range(-40, 41):                         # 200 Hz, +-0.2 s around the capture
            lines.append(f"{t_capture + Decimal(i) / 200:.6f}," + ",".join(f"{x:.12f}" for x in q + v * i / 200))
        cv2.imwrite(str(tmp_path / "images" / f"{t_capture + Decimal(str(true_s)):.6f}.png"), view.image)
    (tmp_path / "joints.csv").write_text("\n".join(lines) + "\n")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    # the cheapest fit: what is checked here is the command's own warning, not the estimator's choice
    base = ["calib", "handeye", "--rig", tmp_path / "rig.yaml", "--camera", "wrist", "--mode", "eye-in-hand",
            "--target", tmp_path / "t.yaml", "--images", tmp_path / "images", "--quiet", "--captures",
            tmp_path / "joints.csv", "--estimator", "reprojection", "--whole-procedure-folds", "0",
            "--link-origins", "never"]
    found = {}
    for given in (None, str(true_s)):
        out = tmp_path / f"he_{given}.yaml"
        code, _, err = run_cli(base + ["--out", out] + ([] if given is None else ["--time-offset", given]), capsys)
        assert code == 0, err
        rc = load_rig(out).cameras["wrist"]
        block = rc.calibration["handeye"]
        found[given] = ([line for line in err.splitlines() if line.startswith("warning: the robot moves up to")],
                        block, 1e3 * np.linalg.norm(rc.T_link_cam[:3, 3] - session.T_true[:3, 3]))
    warned, block, err_mm = found[None]
    assert len(warned) == 1 and "0.30 rad/s" in warned[0] and "--time-offset was not given (0 used)" in warned[0]
    assert "a clock offset of 10 ms moves the camera by about" in warned[0] and "--time-offset estimate" in warned[0]
    assert block["time_offset_given"] is False and block["robot_moves_at_images"] is True
    assert abs(block["max_joint_speed_rad_s"] - 0.3) < 1e-6 and 1.0 < block["camera_shift_per_10ms_mm"] < 5.0
    assert err_mm > 5                                   # the silently wrong answer the warning is for
    warned, block, err_mm = found[str(true_s)]
    assert warned == [] and block["time_offset_given"] is True and block["time_offset_s"] == true_s
    assert not any("camera's clock" in w for w in block["warnings"]) and err_mm < 2
