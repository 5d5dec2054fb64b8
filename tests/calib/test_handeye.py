import re

import numpy as np
import pytest
import yaml

from calib.detect import Detection, detect
from calib.handeye import KINEMATIC, NESTED_FOLDS, Capture, HandEyeConfig, HandEyeError, calibrate_handeye, check_motion
from calib.render import project_points
from calib.synthetic import default_handeye_geometry, synthetic_handeye_session, write_handeye_session
from calib.targets import AprilGrid, Checkerboard, target_to_dict
from rigtools.rig import Rig, RigCamera, load_rig, save_rig
from rigtools.robot import load_robot
from rigtools.se3 import compose, invert, rotvec_from_matrix

from clitools import run_cli_anyview_lines
from conftest import TRUE_OPENCV

GRID = AprilGrid(6, 6, 0.04, 0.3)
ROBOT = load_robot()


@pytest.fixture(scope="module", params=["eye-in-hand", "eye-to-hand"])
def session(request):
    return synthetic_handeye_session(GRID, TRUE_OPENCV, mode=request.param, n_captures=16, seed=2)


def captures_from(session, q=None):
    q = session.q_logged if q is None else q
    caps = []
    for v, qi in zip(session.views, q):
        d = detect(GRID, v.image)
        if isinstance(d, Detection):
            caps.append(Capture(v.name, ROBOT.fk(qi, "panda_link8"), GRID.object_points()[d.ids], d.uv))
    return caps


def test_recovers_truth_within_reported_3_sigma(session):
    res = calibrate_handeye(TRUE_OPENCV, captures_from(session), mode=session.mode)
    D = invert(session.T_true) @ res.T
    rot_err_deg = np.rad2deg(rotvec_from_matrix(D[:3, :3]))          # about the camera's axes
    trans_err_mm = (res.T[:3, 3] - session.T_true[:3, 3]) * 1e3      # parent frame
    s = res.std_deg_mm
    assert np.all(np.abs(rot_err_deg) < 3 * np.array([s["rx_deg"], s["ry_deg"], s["rz_deg"]])), (rot_err_deg, s)
    assert np.all(np.abs(trans_err_mm) < 3 * np.array([s["tx_mm"], s["ty_mm"], s["tz_mm"]])), (trans_err_mm, s)
    assert np.linalg.norm(trans_err_mm) < 2.0 and np.abs(rot_err_deg).max() < 0.1
    assert np.linalg.det(res.T[:3, :3]) == pytest.approx(1.0)
    assert {"tsai", "park", "horaud", "andreff", "daniilidis", "shah", "li"} == set(res.closed_forms)
    # no noise or intrinsics warning; the whole-procedure check may raise the std (with its warning)
    # where the refits spread beyond the model's std by more than the folds explain
    assert res.rms_px < 1.0 and not [w for w in res.warnings if not w.startswith("the whole procedure")]
    assert res.whole_procedure["folds"] == folds_expected(res) and res.std_source.startswith("model")


def folds_expected(res) -> int:
    """Every capture left out in turn, unless the folds redo a near-tied choice (then at most NESTED_FOLDS groups)."""
    n = len(res.captures_used)
    return min(n, NESTED_FOLDS) if res.whole_procedure["nested_choice"] else n


def test_wrong_mode_is_caught_and_named(session):
    wrong = "eye-to-hand" if session.mode == "eye-in-hand" else "eye-in-hand"
    with pytest.raises(HandEyeError, match=f"use --mode {session.mode}"):
        calibrate_handeye(TRUE_OPENCV, captures_from(session), mode=wrong)


def test_mispaired_capture_is_rejected(session):
    q = session.q_logged.copy()
    q[[3, 4]] = q[[4, 3]]                                  # two images paired with each other's joints
    res = calibrate_handeye(TRUE_OPENCV, captures_from(session, q), mode=session.mode,
                            config=HandEyeConfig(whole_procedure_folds=0))    # the std is not checked here
    assert {"0003.png", "0004.png"} & set(res.captures_rejected)
    assert "wrong joint row" in next(iter(res.captures_rejected.values()))


def synthetic_captures(qs, mode="eye-in-hand", noise_px=0.2, seed=0):
    """Exact corner projections for given joint positions (no rendering)."""
    T, N = default_handeye_geometry(GRID, mode)
    rng = np.random.default_rng(seed)
    caps = []
    for k, q in enumerate(qs):
        L = ROBOT.fk(q, "panda_link8")
        Tcb = compose(invert(T), invert(L), N) if mode == "eye-in-hand" else compose(invert(T), L, N)
        uv = project_points(GRID, TRUE_OPENCV, Tcb)
        ok = np.all(np.isfinite(uv), axis=1)
        caps.append(Capture(f"{k}", L, GRID.object_points()[ok], uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2))))
    return caps


def test_degenerate_sessions_say_which_motion_to_add():
    q0 = np.array([0.0, 0.2, 0.0, -1.9, 0.0, 2.1, 0.785])
    one_axis = [q0 + [0, 0, 0, 0, 0, 0, a] for a in np.linspace(-0.6, 0.6, 8)]   # joint 7 only
    with pytest.raises(HandEyeError, match="about one axis.*second axis"):
        check_motion([ROBOT.fk(q, "panda_link8") for q in one_axis])
    tiny = [q0 + np.r_[0.01 * np.sin(k), 0.01 * np.cos(k), 0, 0, 0.01, 0, 0.02 * k / 8] for k in range(8)]
    with pytest.raises(HandEyeError, match="rotates by at most"):
        check_motion([ROBOT.fk(q, "panda_link8") for q in tiny])
    with pytest.raises(HandEyeError, match="at least 5"):
        calibrate_handeye(TRUE_OPENCV, synthetic_captures(one_axis[:3]), mode="eye-in-hand")


def test_refining_intrinsics_and_flagging_them():
    """With fx 1 % wrong, refinement recovers it and flags the mismatch."""
    session = synthetic_handeye_session(GRID, TRUE_OPENCV, mode="eye-in-hand", n_captures=16, seed=5)
    K = TRUE_OPENCV.K.copy()
    K[0, 0] *= 1.01
    K[1, 1] *= 1.01
    wrong = TRUE_OPENCV.with_intrinsics(K=K)
    caps = captures_from(session)
    plain = calibrate_handeye(wrong, caps, mode="eye-in-hand", config=HandEyeConfig(whole_procedure_folds=0))
    assert any("inconsistent" in w for w in plain.warnings)          # flagged without being asked
    res = calibrate_handeye(wrong, caps, mode="eye-in-hand",
                            config=HandEyeConfig(refine_intrinsics=True, whole_procedure_folds=0))
    assert abs(res.camera.fx - TRUE_OPENCV.fx) < 0.3 * abs(wrong.fx - TRUE_OPENCV.fx)
    assert any("intrinsics" in w for w in res.warnings)
    assert np.linalg.norm(res.T[:3, 3] - session.T_true[:3, 3]) < np.linalg.norm(plain.T[:3, 3] - session.T_true[:3, 3])


def run(argv, capsys):
    return run_cli_anyview_lines(argv, capsys)


def test_cli_eye_in_hand_then_wrist_poses(tmp_path, capsys):
    session = synthetic_handeye_session(GRID, TRUE_OPENCV, mode="eye-in-hand", n_captures=14, seed=7)
    images, csv = write_handeye_session(session, tmp_path / "s")
    lines = csv.read_text().splitlines()
    csv.write_text("\n".join(lines + [lines[3], "missing.png," + lines[5].split(",", 1)[1]]) + "\n")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    code, out, err = run(["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode",
                          "eye-in-hand", "--target", str(tmp_path / "t.yaml"), "--captures", str(csv), "--images",
                          str(images), "--out", str(tmp_path / "he.yaml"), "--quiet"], capsys)
    assert code == 0, err
    assert "duplicate of line" in out and "missing.png" in out
    rc = load_rig(tmp_path / "he.yaml").cameras["wrist"]
    assert rc.mount == "panda_link8"
    assert np.linalg.norm(rc.T_link_cam[:3, 3] - session.T_true[:3, 3]) < 2e-3
    assert rc.calibration["covariance"]["names"][:6] == ["rx", "ry", "rz", "tx", "ty", "tz"]
    block = rc.calibration["handeye"]
    assert block["mode"] == "eye-in-hand" and len(block["closed_forms"]) == 7
    # issue 22: the whole procedure's spread beside the model's, and where the reported std comes from
    wp = block["whole_procedure_jackknife"]
    n = len(block["leave_one_out"]["per_capture_px"])
    assert wp["folds"] == (min(n, NESTED_FOLDS) if wp["nested_choice"] else n)
    assert set(wp["std"]) == set(block["std"]) and block["std_source"].startswith("model")
    assert {"jackknife_std", "leave_one_out", "estimator_selection"} <= set(block)     # the old keys stay
    page = (tmp_path / "he_wrist_handeye_report" / "index.html").read_text(encoding="utf-8")
    assert "whole-procedure jackknife" in page and f"{wp['std']['tx_mm']:.4f}" in page
    # poses from joints: the arm's joint offsets are a candidate, printed, kept and in the report
    jo = block["joint_offsets"]
    assert len(jo["deg"]) == 7 and jo["determined"] == 5 and jo["used"] == (block["estimator"] == KINEMATIC)
    assert "reprojection + joint offsets" in block["estimator_selection"]["leave_one_out_rms_px"]
    assert "joint offsets estimated" in out and "<h2>Joint offsets</h2>" in page
    # a whole-procedure jackknife with fewer than 3 folds: one line, nothing written
    code, _, err = run(["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode",
                        "eye-in-hand", "--target", str(tmp_path / "t.yaml"), "--captures", str(csv), "--images",
                        str(images), "--out", str(tmp_path / "he2.yaml"), "--quiet", "--whole-procedure-folds", "2"],
                       capsys)
    assert code == 2 and len(err) == 1 and "--whole-procedure-folds 2" in err[0] and not (tmp_path / "he2.yaml").exists()
    # the calibrated rig gives wrist poses from a joint log
    code, _, _ = run(["rig", "wrist-poses", "--rig", str(tmp_path / "he.yaml"), "--camera", "wrist", "--joints",
                      "examples/joint_log.csv", "--out", str(tmp_path / "w.tum")], capsys)
    assert code == 0 and len((tmp_path / "w.tum").read_text().splitlines()) == 11


def test_cli_refuses_missing_columns(tmp_path, capsys):
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    (tmp_path / "imgs").mkdir()
    (tmp_path / "c.csv").write_text("image,panda_joint1\na.png,0.1\n")
    base = ["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode", "eye-in-hand",
            "--captures", str(tmp_path / "c.csv"), "--images", str(tmp_path / "imgs"), "--out",
            str(tmp_path / "o.yaml"), "--quiet"]
    (tmp_path / "ag.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    code, _, err = run(base + ["--target", str(tmp_path / "ag.yaml")], capsys)
    assert code == 2 and len(err) == 1 and "c.csv" in err[0] and "panda_joint2" in err[0]
    assert not (tmp_path / "o.yaml").exists()


def test_pixel_jacobian_matches_the_projection_and_its_analytic_derivative():
    """The factor's pixels and d(uv)/d(p_cam): the error-only path gives the same pixels bit for bit,
    the batched central differences agree with the lens model's analytic Jacobian."""
    from calib.handeye import _pixel_jacobian
    from rigtools.camera import _opencv_distort_jacobian

    rng = np.random.default_rng(5)
    p = np.c_[rng.uniform(-0.4, 0.4, (50, 2)), rng.uniform(0.5, 2.0, 50)]       # (N, 3) in front of the camera
    uv, J, xd = _pixel_jacobian(TRUE_OPENCV, p)
    uv0, J0, xd0 = _pixel_jacobian(TRUE_OPENCV, p, jacobian=False)
    assert J0 is None and np.array_equal(uv, uv0) and np.array_equal(xd, xd0)
    np.testing.assert_allclose(uv, TRUE_OPENCV.project(p), atol=1e-9)
    xy = p[:, :2] / p[:, 2:]
    Jp = np.zeros((50, 2, 3))
    Jp[:, 0, 0] = Jp[:, 1, 1] = 1 / p[:, 2]
    Jp[:, :, 2] = -xy / p[:, 2:]
    expect = np.diag([TRUE_OPENCV.fx, TRUE_OPENCV.fy]) @ _opencv_distort_jacobian(xy, TRUE_OPENCV.dist) @ Jp
    np.testing.assert_allclose(J, expect, rtol=1e-6, atol=1e-4)


def test_cli_refuses_a_target_of_the_wrong_size(tmp_path, capsys):
    """Squares given twice their size: exit 2, one line naming the target file and the measured scale, nothing written."""
    session = synthetic_handeye_session(GRID, TRUE_OPENCV, mode="eye-in-hand", n_captures=10, seed=7)
    images, csv = write_handeye_session(session, tmp_path / "s")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(AprilGrid(6, 6, 0.08, 0.3))))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    code, _, err = run(["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode",
                        "eye-in-hand", "--target", str(tmp_path / "t.yaml"), "--captures", str(csv), "--images",
                        str(images), "--out", str(tmp_path / "he.yaml"), "--quiet"], capsys)
    assert code == 2 and len(err) == 1, err
    assert "t.yaml" in err[0] and "square size is wrong by -50 %" in err[0]
    assert float(re.search(r"measures the board at ([0-9.]+)", err[0]).group(1)) == pytest.approx(0.5, abs=0.01)
    assert not (tmp_path / "he.yaml").exists()


def test_cli_refuses_an_image_paired_twice_with_other_joints(tmp_path, capsys):
    """The same image on two rows with different joints: which is its pose is a guess, so exit 2 naming both lines
    (an identical repeated row is still skipped as a duplicate: test_cli_eye_in_hand_then_wrist_poses)."""
    session = synthetic_handeye_session(GRID, TRUE_OPENCV, mode="eye-in-hand", n_captures=6, seed=7)
    images, csv = write_handeye_session(session, tmp_path / "s")
    lines = csv.read_text().splitlines()
    name, rest = lines[2].split(",", 1)
    other = [float(x) for x in rest.split(",")]
    other[0] += 0.05
    csv.write_text("\n".join(lines + [name + "," + ",".join(repr(x) for x in other)]) + "\n")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    code, _, err = run(["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode",
                        "eye-in-hand", "--target", str(tmp_path / "t.yaml"), "--captures", str(csv), "--images",
                        str(images), "--out", str(tmp_path / "he.yaml"), "--quiet"], capsys)
    assert code == 2 and len(err) == 1, err
    assert csv.name in err[0] and f"line {len(lines) + 1}: {name} is paired again" in err[0] and "line 3" in err[0]
    assert not (tmp_path / "he.yaml").exists()


def test_cli_refuses_a_charuco_target_of_the_other_layout(tmp_path, capsys):
    """A legacy ChArUco board with legacyPattern false: exit 2 before any fit, one line naming the target
    file and the value that fits, nothing written."""
    from dataclasses import replace

    from calib.targets import Charuco
    board = Charuco(11, 8, 0.03, 0.02, "DICT_5X5_100", legacy=True)
    session = synthetic_handeye_session(board, TRUE_OPENCV, mode="eye-in-hand", n_captures=6, seed=7)
    images, csv = write_handeye_session(session, tmp_path / "s")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(replace(board, legacy=False))))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    code, _, err = run(["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode",
                        "eye-in-hand", "--target", str(tmp_path / "t.yaml"), "--captures", str(csv), "--images",
                        str(images), "--out", str(tmp_path / "he.yaml"), "--quiet"], capsys)
    assert code == 2 and len(err) == 1, err
    assert "t.yaml" in err[0] and "key 'legacyPattern'" in err[0] and "set legacyPattern: true" in err[0], err
    assert not (tmp_path / "he.yaml").exists()
