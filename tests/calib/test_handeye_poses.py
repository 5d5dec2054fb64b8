"""Hand-eye from pose logs, on real sessions, with the noise model learned from the session, and
with 180-degree symmetric checkerboards (issue 14)."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.handeye import (Capture, HandEyeConfig, HandEyeError, board_scatter, calibrate_handeye, closed_form_spread,
                           closed_forms, diagnose, resolve_symmetric_views)
from calib.intrinsics import fit_T_cam_board
from calib.render import project_points
from calib.synthetic import default_handeye_geometry, sample_handeye_configurations, synthetic_handeye_session, \
    write_handeye_session
from calib.targets import AprilGrid, Checkerboard, target_to_dict
from rigtools.camera import Camera
from rigtools.logs import read_pose_table
from rigtools.rig import Rig, RigCamera, load_rig, save_rig
from rigtools.robot import load_robot
from rigtools.se3 import invert, rotvec_from_matrix, se3_exp, tum_row_from_transform

from clitools import assert_one_line_error, realdata_root, run_cli, run_cli_anyview_lines
from conftest import TRUE_OPENCV

DATA = Path(__file__).parent / "data"
KUKA_BOARD = Checkerboard(24, 17, 0.015, 0.015)
ROBOT = load_robot()
GRID = AprilGrid(6, 6, 0.04, 0.3)


def realdata() -> Path | None:
    return realdata_root()


def run(argv, capsys):
    return run_cli_anyview_lines(argv, capsys)


@pytest.fixture(scope="module")
def kuka():
    z = np.load(DATA / "kuka_corners.npz")
    cam = Camera(1920, 1200, "opencv", z["K"], z["dist"])
    table = read_pose_table(DATA / "kuka_poses.csv")
    pose = dict(zip(table.images, table.T_world_link))
    obj = KUKA_BOARD.object_points()
    return cam, [Capture(str(n), pose[str(n)], obj, u.astype(np.float64)) for n, u in zip(z["images"], z["uv"])]


def norms(s: dict) -> np.ndarray:
    return np.array([np.linalg.norm([s["rx_deg"], s["ry_deg"], s["rz_deg"]]),
                     np.linalg.norm([s["tx_mm"], s["ty_mm"], s["tz_mm"]])])


def test_kuka_real_session_accepted_and_honest(kuka):
    cam, caps = kuka
    res = calibrate_handeye(cam, caps, mode="eye-in-hand", poses_from_log=True)
    # the README's closed forms agree on Park t = (14.4, -107.9, -81.9) mm within 1.3 mm
    assert np.linalg.norm(res.T[:3, 3] * 1e3 - [14.4, -107.9, -81.9]) < 2.0
    assert not res.captures_rejected and len(res.captures_used) == 28
    # reported std within 0.5-2x the jackknife (leave-one-capture-out) std, rotation and translation
    ratio = norms(res.std_deg_mm) / norms(res.jackknife_std)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), (res.std_deg_mm, res.jackknife_std)
    # leave-one-out prediction error per capture, px and mm at the board
    assert set(res.loo["per_capture"]) == set(res.captures_used)
    assert 1.0 < res.loo["rms_px"] < 4.0 and 0.2 < res.loo["rms_mm"] < 3.0
    assert res.consistency["board_scatter_mm"] < 3.0 and res.consistency["closed_form_spread_mm"] < 3.0
    block = res.summary()
    assert {"noise_model", "leave_one_out", "jackknife_std", "consistency"} <= set(block)
    # issue 22: the whole procedure refitted on 10 groups spreads within what 10 folds explain on this
    # session (measured 0.9-1.4x the model's std per axis, each below its own axis's bound): the model's std
    w = res.whole_procedure
    assert w["folds"] == 10 and w["folds_refused"] == 0 and res.std_source == "model"
    bounds = w.get("bound_std_ratio_per_axis") or dict.fromkeys(w["std_ratio"], w["bound_std_ratio"])
    assert all(0.5 < r < bounds[a] for a, r in w["std_ratio"].items()), (w["std_ratio"], bounds)


def test_kuka_inverted_poses_refused_naming_the_inversion(kuka):
    cam, caps = kuka
    inv = [Capture(c.name, invert(c.T_world_link), c.obj, c.uv) for c in caps[::2]]
    with pytest.raises(HandEyeError, match="poses look inverted") as exc:
        calibrate_handeye(cam, inv, mode="eye-in-hand", poses_from_log=True)
    assert "disagree by" in str(exc.value) and "scatters by" in str(exc.value)


def test_doosan_flange_and_board_poses_closed_forms_agree():
    flange = read_pose_table(DATA / "doosan_flange_poses.csv")
    board = read_pose_table(DATA / "doosan_board_poses_T_cam_board.csv")
    assert flange.images == board.images and len(flange) == 31
    forms = closed_forms("eye-in-hand", list(flange.T_world_link), list(board.T_world_link))
    T = forms["park"][0]
    assert 30 < np.linalg.norm(T[:3, 3]) * 1e3 < 46                         # ~38 mm from the tool
    assert abs(np.rad2deg(rotvec_from_matrix(T[:3, :3]))[2] + 90.7) < 1.0  # about -90.7 deg about z
    for a in ("tsai", "horaud"):
        D = invert(forms[a][0]) @ T
        assert np.linalg.norm(D[:3, 3]) < 1e-3 and np.rad2deg(np.linalg.norm(rotvec_from_matrix(D[:3, :3]))) < 0.15
    mm, deg = board_scatter("eye-in-hand", T, list(flange.T_world_link), list(board.T_world_link))
    assert mm < 3.0 and deg < 0.6                                            # README: 1.5 mm / 0.36 deg
    spread_mm, _ = closed_form_spread(forms)
    inv = closed_forms("eye-in-hand", [invert(L) for L in flange.T_world_link], list(board.T_world_link))
    assert closed_form_spread(inv)[0] > 20 * spread_mm


def test_kuka_cli_with_pose_log_on_real_images(tmp_path, capsys, kuka):
    root = realdata()
    if root is None:
        pytest.skip("../shared/realdata not present")
    src = root / "kuka_eye_in_hand"
    cam, _ = kuka
    names = [f"im_{k:02d}.png" for k in range(1, 29, 3)]                  # 10 images, all 9 positions
    (tmp_path / "imgs").mkdir()
    for n in names:
        (tmp_path / "imgs" / n).symlink_to(src / "images" / n)
    save_rig(Rig({"kuka": RigCamera("kuka", cam)}), tmp_path / "rig.yaml")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(KUKA_BOARD)))
    argv = ["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "kuka", "--mode", "eye-in-hand",
            "--target", str(tmp_path / "t.yaml"), "--images", str(tmp_path / "imgs"), "--link", "flange",
            "--out", str(tmp_path / "he.yaml"), "--quiet"]
    code, out, err = run(argv + ["--poses", str(src / "poses.csv")], capsys)
    assert code == 0, err
    assert "leave-one-capture-out prediction" in out and "image file missing" in out   # 18 rows not copied
    rig = load_rig(tmp_path / "he.yaml")                                   # a robot known by its link only
    rc = rig.cameras["kuka"]
    assert rc.mount == "flange" and rig.links == ("flange",)
    assert np.linalg.norm(rc.T_link_cam[:3, 3] * 1e3 - [14.4, -107.9, -81.9]) < 4.0
    assert rc.calibration["handeye"]["leave_one_out"]["rms_px"] > 0
    # the same log inverted (T_flange_base rows): refused, naming the inversion, nothing written
    T = read_pose_table(src / "poses.csv")
    rows = [",".join([n] + [f"{v:.9f}" for v in tum_row_from_transform(invert(L))]) for n, L in zip(T.images, T.T_world_link)]
    (tmp_path / "inv.csv").write_text("image,x,y,z,qx,qy,qz,qw\n" + "\n".join(rows) + "\n")
    code, _, err = run(argv[:-3] + ["--out", str(tmp_path / "inv.yaml"), "--quiet", "--poses", str(tmp_path / "inv.csv")],
                       capsys)
    assert code == 2 and len(err) == 1 and "inv.csv" in err[0] and "inverted" in err[0]
    assert not (tmp_path / "inv.yaml").exists()


def test_joints_and_equivalent_poses_give_the_same_answer(tmp_path, capsys):
    from scipy.spatial.transform import Rotation

    session = synthetic_handeye_session(GRID, TRUE_OPENCV, mode="eye-in-hand", n_captures=10, seed=7)
    images, csv = write_handeye_session(session, tmp_path / "s")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    # libfranka's O_T_EE is panda_hand_tcp: the pose log is FK of that link, 16 numbers column-major
    L = ROBOT.fk(session.q_logged, "panda_hand_tcp")
    lines = ["image," + ",".join(f"O_T_EE_{k}" for k in range(16))]
    lines += [v.name + "," + ",".join(repr(float(x)) for x in T.T.reshape(-1)) for v, T in zip(session.views, L)]
    (tmp_path / "o_t_ee.csv").write_text("\n".join(lines) + "\n")
    base = ["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode", "eye-in-hand",
            "--target", str(tmp_path / "t.yaml"), "--images", str(images), "--link", "panda_hand_tcp", "--quiet"]
    code, _, err = run(base + ["--captures", str(csv), "--out", str(tmp_path / "j.yaml")], capsys)
    assert code == 0, err
    code, _, err = run_cli(base + ["--poses", str(tmp_path / "o_t_ee.csv"), "--pose-format", "libfranka",
                                   "--out", str(tmp_path / "p.yaml")], capsys)
    assert code == 0, err
    assert "--poses read as" not in err            # --link given: nothing guessed
    assert load_rig(tmp_path / "p.yaml").cameras["wrist"].calibration["handeye"]["link_given"] is True
    # the same poses as x y z and xyz Euler angles in radians, given as degrees (--units m,deg): each
    # rotation 57 times too small is refused as too little motion, and the refusal names the unit
    rpy_rad = [Rotation.from_matrix(T[:3, :3]).as_euler("xyz") for T in L]
    (tmp_path / "rad.csv").write_text("image,x,y,z,a,b,c\n" + "\n".join(
        v.name + "," + ",".join(f"{x:.9f}" for x in np.r_[T[:3, 3], e]) for v, T, e in zip(session.views, L, rpy_rad)))
    code, _, err = run_cli(base + ["--poses", str(tmp_path / "rad.csv"), "--pose-format", "xyzeuler",
                                   "--units", "m,deg", "--out", str(tmp_path / "r.yaml")], capsys)
    assert_one_line_error(code, err, "rad.csv", "rotates by at most", "look like radians", "give --units m,rad")
    # a pose log has no joints to free the arm's origins with: refused by name, not silently ignored
    code, _, err = run(base + ["--poses", str(tmp_path / "o_t_ee.csv"), "--pose-format", "libfranka",
                               "--link-origins", "--out", str(tmp_path / "o.yaml")], capsys)
    assert code == 2 and len(err) == 1 and "o_t_ee.csv" in err[0] and "joint angles" in err[0], err
    assert not (tmp_path / "o.yaml").exists()
    a, b = load_rig(tmp_path / "j.yaml").cameras["wrist"], load_rig(tmp_path / "p.yaml").cameras["wrist"]
    assert a.mount == b.mount == "panda_hand_tcp"
    np.testing.assert_allclose(a.T_link_cam, b.T_link_cam, atol=1e-7)
    np.testing.assert_allclose(a.calibration["covariance"]["matrix"], b.calibration["covariance"]["matrix"],
                               rtol=1e-3, atol=1e-14)
    T_tcp = ROBOT.fk(session.q_true[:1], "panda_hand_tcp")[0]
    T_l8 = ROBOT.fk(session.q_true[:1], "panda_link8")[0]
    true = invert(T_tcp) @ T_l8 @ session.T_true
    assert np.linalg.norm(a.T_link_cam[:3, 3] - true[:3, 3]) < 2e-3


def test_cli_bad_pose_log_is_one_line(tmp_path, capsys):
    save_rig(Rig({"wrist": RigCamera("wrist", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    (tmp_path / "imgs").mkdir()
    (tmp_path / "p.csv").write_text("image,x,y,z,qx,qy,qz,qw\na.png,0.1,0.2,0.3,0,0,0,1\nb.png,0.1,0.2,x,0,0,0,1\n")
    base = ["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode", "eye-in-hand",
            "--target", str(tmp_path / "t.yaml"), "--images", str(tmp_path / "imgs"), "--out",
            str(tmp_path / "o.yaml"), "--quiet"]
    code, _, err = run(base + ["--poses", str(tmp_path / "p.csv")], capsys)
    assert code == 2 and len(err) == 1 and "p.csv" in err[0] and "line 3, column z" in err[0]
    code, _, err = run(base + ["--poses", str(tmp_path / "p.csv"), "--captures", str(tmp_path / "p.csv")], capsys)
    assert code == 2 and len(err) == 1 and "not allowed with" in err[0]
    code, _, err = run(base + ["--poses", str(tmp_path / "p.csv"), "--link", "panda_hand"], capsys)
    assert code == 2 and len(err) == 1 and "line 3" in err[0]
    assert not (tmp_path / "o.yaml").exists()


# ---- noise model ---------------------------------------------------------------------------

def exact_captures(target, camera, mode, n, seed, *, link_noise=(0.0, 0.0), noise_px=0.3, min_visible=None):
    """Exact corner projections at sampled configurations, logged link poses perturbed by
    (rotation deg, translation m) per capture, N(0, noise_px) on the corners."""
    T, N = default_handeye_geometry(target, mode)
    rng = np.random.default_rng(seed)
    q, Tcbs = sample_handeye_configurations(target, camera, mode=mode, n=n, rng=rng, T=T, T_nuisance=N,
                                            min_visible=min_visible)
    L = ROBOT.fk(q, "panda_link8")
    caps = []
    for k, Tcb in enumerate(Tcbs):
        uv = project_points(target, camera, Tcb)
        ok = np.all(np.isfinite(uv), axis=1)
        xi = np.r_[rng.normal(0, np.deg2rad(link_noise[0]) / np.sqrt(3), 3), rng.normal(0, link_noise[1], 3)]
        caps.append(Capture(f"{k:02d}", L[k] @ se3_exp(xi), target.object_points()[ok],
                            uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2))))
    return T, caps


def test_real_like_session_noise_model_is_learned():
    """Robot poses off by 2 mm / 0.3 deg per capture (real-robot level): the session is accepted with
    a warning that says how good it is, the robot-pose noise is estimated, the reported std matches
    the jackknife and covers the truth."""
    T, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 20, 1, link_noise=(0.3, 0.002))
    # the model's std against its own jackknife (the whole-procedure check: test_handeye_uncertainty.py)
    res = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-in-hand", config=HandEyeConfig(whole_procedure_folds=0))
    assert 1.3 < res.noise["robot_pose_mm"] < 3.0 and 0.08 < res.noise["robot_pose_deg"] < 0.3
    assert res.rms_px > 1.0 and any("consistent session with real-robot noise" in w for w in res.warnings)
    ratio = norms(res.std_deg_mm) / norms(res.jackknife_std)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    D = invert(T) @ res.T
    err = np.r_[np.rad2deg(rotvec_from_matrix(D[:3, :3])), (res.T[:3, 3] - T[:3, 3]) * 1e3]
    s = res.std_deg_mm
    assert np.all(np.abs(err) < 3.5 * np.array([s[k] for k in ("rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm")]))
    # the other estimator: fitted at the logged poses, its sandwich std still matches its own spread
    rep = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-in-hand",
                            config=HandEyeConfig(estimator="reprojection", whole_procedure_folds=0))
    ratio = norms(rep.std_deg_mm) / norms(rep.jackknife_std)
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio


def test_intrinsics_uncertainty_is_propagated_into_the_reported_std():
    """A rig's intrinsics covariance adds its first-order effect on T: the added covariance is the
    outer product of the shift a refit with fx moved by its 1 sigma makes (fixed camera ~1 m away:
    a 0.5 % focal error moves it by millimetres along the view)."""
    import gtsam

    _, caps = exact_captures(GRID, TRUE_OPENCV, "eye-to-hand", 12, 3, noise_px=0.2)
    # noise model fixed (not re-learned at the moved fx), so the refit is the same estimator
    cfg = HandEyeConfig(estimator="errors-in-variables", leave_one_out=False, estimate_noise=False, robust=False)
    base = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-to-hand", config=cfg)
    s_fx = 0.005 * TRUE_OPENCV.fx
    prop = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-to-hand", config=cfg,
                             intrinsics_covariance=(["fx", "k9"], np.array([[s_fx**2, 0.0], [0.0, 1.0]])))
    np.testing.assert_allclose(prop.T, base.T, atol=1e-12)
    assert prop.noise["intrinsics_uncertainty_included"] == ["fx"] and base.noise["intrinsics_uncertainty_included"] == []
    K = TRUE_OPENCV.K.copy()
    K[0, 0] += s_fx
    moved = calibrate_handeye(TRUE_OPENCV.with_intrinsics(K=K), caps, mode="eye-to-hand", config=cfg)
    d = gtsam.Pose3.Logmap(gtsam.Pose3(base.T).between(gtsam.Pose3(moved.T)))
    added = np.sqrt(np.clip(np.diag(prop.covariance - base.covariance), 0, None))
    assert np.linalg.norm(d[3:]) > 3 * np.sqrt(np.trace(base.covariance[3:, 3:]))   # the focal error dominates
    np.testing.assert_allclose(added, np.abs(d), rtol=0.15, atol=0.05 * np.max(np.abs(d)))


# ---- symmetric checkerboards ------------------------------------------------------------------

SYM = Checkerboard(7, 5, 0.04, 0.04)        # 7 + 5 even: looks the same turned by 180 degrees


def fit(c):
    return fit_T_cam_board(TRUE_OPENCV, c.obj, c.uv)


@pytest.fixture(scope="module")
def sym_session():
    return exact_captures(SYM, TRUE_OPENCV, "eye-in-hand", 12, 4, noise_px=0.2, min_visible=1.0)


def test_symmetric_board_order_fixed_by_the_robot_motion(sym_session):
    assert SYM.symmetric
    T, caps = sym_session
    turned = {"03", "07", "08"}
    detected = [Capture(c.name, c.T_world_link, c.obj, c.uv[::-1]) if c.name in turned else c for c in caps]
    fixed, names = resolve_symmetric_views(TRUE_OPENCV, detected, centre=SYM.object_points().mean(axis=0))
    assert set(names) == turned
    res = calibrate_handeye(TRUE_OPENCV, fixed, mode="eye-in-hand")
    assert np.linalg.norm(res.T[:3, 3] - T[:3, 3]) < 2e-3 and not res.captures_rejected
    # without the fix the turned views make the session inconsistent (the board's pose jumps by 180 deg)
    d = diagnose(TRUE_OPENCV, "eye-in-hand", detected, [fit(c) for c in detected])
    assert not d["consistent"] and d["scatter_deg"] > 20


def test_symmetric_board_refused_naming_views_the_motion_cannot_resolve(sym_session):
    caps = list(sym_session[1])
    # view 04 paired with a pose from elsewhere: no capture pair pins its corner order
    other = ROBOT.fk(np.array([0.4, -0.3, 0.2, -2.0, 0.3, 1.6, 0.1]), "panda_link8")
    caps[4] = Capture(caps[4].name, other, caps[4].obj, caps[4].uv)
    with pytest.raises(HandEyeError, match="does not fix the corner order of 04"):
        resolve_symmetric_views(TRUE_OPENCV, caps, centre=SYM.object_points().mean(axis=0))


def test_cli_eye_to_hand_symmetric_board_from_an_industrial_pose_log(tmp_path, capsys):
    """A fixed camera over an arm carrying a 7x5 checkerboard, poses logged as x y z in mm and
    KUKA-style Z-Y-X Euler angles in degrees: accepted, the corner order fixed by the motion."""
    from scipy.spatial.transform import Rotation
    session = synthetic_handeye_session(SYM, TRUE_OPENCV, mode="eye-to-hand", n_captures=10, seed=3)
    images, _ = write_handeye_session(session, tmp_path / "s")
    L = ROBOT.fk(session.q_logged, "panda_link8")
    abc = Rotation.from_matrix(L[:, :3, :3]).as_euler("ZYX", degrees=True)
    rows = [f"{v.name}," + ",".join(f"{x:.6f}" for x in np.r_[T[:3, 3] * 1e3, e]) for v, T, e in zip(session.views, L, abc)]
    (tmp_path / "poses.csv").write_text("image,X,Y,Z,A,B,C\n" + "\n".join(rows) + "\n")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(SYM)))
    save_rig(Rig({"fixed": RigCamera("fixed", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    code, out, err = run_cli(["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "fixed", "--mode",
                              "eye-to-hand", "--target", str(tmp_path / "t.yaml"), "--images", str(images),
                              "--poses", str(tmp_path / "poses.csv"), "--pose-format", "xyzeuler", "--euler", "ZYX",
                              "--units", "mm,deg", "--out", str(tmp_path / "he.yaml"), "--quiet"], capsys)
    assert code == 0, err
    rc = load_rig(tmp_path / "he.yaml").cameras["fixed"]
    # eye-to-hand: poses of another link than the default only move the board on it, so no --link warning
    assert "--poses read as" not in err and rc.calibration["handeye"]["link_given"] is False
    assert np.linalg.norm(rc.T_world_cam[:3, 3] - session.T_true[:3, 3]) < 5e-3
    assert "symmetric_views_flipped" in rc.calibration["handeye"]


@pytest.mark.parametrize("mode", ["eye-in-hand", "eye-to-hand"])
def test_board_scale_measures_a_wrongly_sized_target(mode):
    """``board_scale``: the robot's motion measures the board against the target's size (the true size
    over the given one), exactly on noise-free corners; with 0.3 px noise a right size is not flagged and a
    5 % wrong one (a print scaled to fit the page) is, at its own jackknife std."""
    from calib.handeye import board_scale
    T, caps = exact_captures(GRID, TRUE_OPENCV, mode, 12, 31, noise_px=0.0)
    links = [c.T_world_link for c in caps]
    for given in (1.0, 2.0, 1.05):
        meas = [fit_T_cam_board(TRUE_OPENCV, c.obj * given, c.uv) for c in caps]
        assert board_scale(mode, T, links, meas)["scale"] == pytest.approx(1 / given, rel=1e-7)
    T, caps = exact_captures(GRID, TRUE_OPENCV, mode, 12, 32, noise_px=0.3)
    right = board_scale(mode, T, links := [c.T_world_link for c in caps],
                        [fit_T_cam_board(TRUE_OPENCV, c.obj, c.uv) for c in caps])
    assert not right["significant"] and abs(right["scale"] - 1) < 3 * right["std"] and right["std"] < 2e-3
    wrong = board_scale(mode, T, links, [fit_T_cam_board(TRUE_OPENCV, c.obj * 1.05, c.uv) for c in caps])
    assert wrong["significant"] and wrong["scale"] == pytest.approx(1 / 1.05, abs=3 * wrong["std"])
    assert wrong["shift_mm"] == pytest.approx(abs(wrong["scale"] - 1) * 1e3 * np.median(
        [np.linalg.norm(fit_T_cam_board(TRUE_OPENCV, c.obj * 1.05, c.uv)[:3, 3]) for c in caps]))


def test_a_target_of_the_wrong_size_is_refused_or_warned():
    """A target twice its size (or in other units) is refused before anything is fitted, naming the cause;
    one printed 5 % small is calibrated with a warning that says how far the translation moves, the scale
    kept in the consistency block; the right size earns no such warning (issue: a wrong square size gave a
    confident wrong translation, 420 mm off with a 4 mm std)."""
    from calib.handeye import BoardScaleError
    T, caps = exact_captures(GRID, TRUE_OPENCV, "eye-in-hand", 12, 33, noise_px=0.3)
    cfg = HandEyeConfig(whole_procedure_folds=0)
    scaled = lambda g: [Capture(c.name, c.T_world_link, c.obj * g, c.uv) for c in caps]   # noqa: E731
    with pytest.raises(BoardScaleError, match="square size is wrong by -50 %"):
        calibrate_handeye(TRUE_OPENCV, scaled(2.0), mode="eye-in-hand", config=cfg)
    res = calibrate_handeye(TRUE_OPENCV, scaled(1.05), mode="eye-in-hand", config=cfg)
    got = [w for w in res.warnings if "measures the board at" in w]
    assert len(got) == 1 and "fit to page" in got[0]
    assert res.consistency["board_scale"] == pytest.approx(1 / 1.05, abs=3 * res.consistency["board_scale_std"])
    res = calibrate_handeye(TRUE_OPENCV, caps, mode="eye-in-hand", config=cfg)
    assert not [w for w in res.warnings if "measures the board at" in w]
    assert abs(res.consistency["board_scale"] - 1) < 3 * res.consistency["board_scale_std"]
