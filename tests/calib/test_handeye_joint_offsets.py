"""Hand-eye with the arm's constant joint offsets freed (``calib.handeye.KINEMATIC``, issue 22): what the
session can determine, the estimate on simulated Franka sessions with known offsets, and the candidate
in ``calibrate_handeye``'s selection."""

from dataclasses import replace

import numpy as np
import pytest

from calib.handeye import (KINEMATIC, HandEyeConfig, _adjoint, calibrate_handeye, can_fit_joint_offsets,
                           diagnose, fit_joint_offsets, joint_offset_directions, with_joint_offsets)
from calib.intrinsics import fit_T_cam_board
from calib.synthetic import SessionErrors, franka_session_with_errors
from calib.targets import Checkerboard
from rigtools.camera import Camera
from rigtools.se3 import invert, make_transform, matrix_from_rotvec, rotvec_from_matrix, se3_exp

from clitools import run_cli

CAMERA = Camera(640, 480, "opencv", [[615.0, 0, 321.3], [0, 615.5, 238.2], [0, 0, 1]], [-0.04, 0.02, 0.0, 0.0, 0.0])
BOARD = Checkerboard(9, 6, 0.03, 0.03)
FAST = HandEyeConfig(whole_procedure_folds=0)
JOINTS = SessionErrors(joint_offset_deg=(0.1, 0.3), captures=(10, 11))


def _err_deg_mm(T, T_true):
    D = invert(T_true) @ T
    return np.rad2deg(np.linalg.norm(rotvec_from_matrix(D[:3, :3]))), 1e3 * np.linalg.norm(T[:3, 3] - T_true[:3, 3])


def test_adjoint_moves_a_twist_between_frames():
    rng = np.random.default_rng(0)
    for _ in range(5):
        T = make_transform(matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3))
        xi = 0.3 * rng.normal(size=6)
        assert np.allclose(T @ se3_exp(xi) @ invert(T), se3_exp(_adjoint(T) @ xi), atol=1e-12)


@pytest.fixture(scope="module")
def session():
    return franka_session_with_errors(BOARD, CAMERA, errors=JOINTS, seed=3)


def test_the_offsets_no_session_can_tell_from_the_two_transforms_are_left_out(session):
    """Joint 7 turns the flange about its own axis (absorbed by T_link_cam), joint 1 turns the whole arm
    about the base's z (absorbed by T_world_board): the basis spans exactly joints 2-6. (Eye-to-hand
    absorbs the same two, on the other sides: the basis does not depend on the mode.)"""
    V = joint_offset_directions(session.captures)
    assert V.shape == (7, 5)
    assert np.allclose(V.T @ V, np.eye(5), atol=1e-10)
    assert np.abs(V[[0, 6]]).max() < 1e-8
    # poses from a log have no Jacobian: no such candidate
    assert can_fit_joint_offsets(session.captures)
    assert not can_fit_joint_offsets([replace(c, J_link_q=None) for c in session.captures])
    assert not can_fit_joint_offsets(session.captures[:4])          # 24 equations for 12 + 5 unknowns


def test_with_joint_offsets_is_fk_of_the_offset_joints(session):
    from rigtools.robot import load_robot

    delta = np.deg2rad([0.0, 0.2, -0.3, 0.1, 0.25, -0.15, 0.0])
    moved = with_joint_offsets(session.captures, delta)
    exact = load_robot("builtin:franka_panda").fk(session.q_logged + delta, "panda_link8")
    # first order: the square of the offsets (5e-3 rad) times the reach, 3e-5 m (and rad) here
    assert max(np.abs(m.T_world_link - e).max() for m, e in zip(moved, exact)) < 5e-5
    assert all(m.obj is c.obj and m.J_link_q is c.J_link_q for m, c in zip(moved, session.captures))


def test_the_offsets_are_recovered_and_the_hand_eye_with_them(session):
    cam, caps = session.camera_given, session.captures
    meas = [fit_T_cam_board(cam, c.obj, c.uv) for c in caps]
    d = diagnose(cam, "eye-in-hand", caps, meas)
    f = fit_joint_offsets(cam, "eye-in-hand", d["best"][2], d["best"][3], caps)
    true = np.rad2deg(session.joint_offset_rad)
    got = np.rad2deg(f.delta_rad)
    assert abs(got[0]) < 1e-6 and abs(got[6]) < 1e-6             # minimum norm over the confounded joints
    assert np.abs(got[1:6] - true[1:6]).max() < 0.03, (got, true)   # offsets of 0.1-0.3 deg
    assert np.all(f.delta_std_rad[1:6] > 0)
    rot, tr = _err_deg_mm(f.T, session.T_link_cam_identifiable)
    rot_cf, tr_cf = _err_deg_mm(d["best"][2], session.T_link_cam_identifiable)
    assert rot < rot_cf / 3 and tr < tr_cf / 2, (rot, rot_cf, tr, tr_cf)


def test_the_offsets_alone_report_the_models_covariance_from_their_scores(session):
    """Without the link origins the fit's covariance is the model's too (the corners' and each capture's pose
    noise, variances by REML): the sum of its capture scores, each symmetric and semi-definite, which the
    whole-procedure test's null uses; the cluster sandwich of the same fit is biased low by the 17 unknowns over
    10 captures (its expectation under the model below one on every axis). A fold's refit carries neither."""
    from calib.uncertainty import jackknife_null, leave_out_groups

    cam, caps = session.camera_given, session.captures
    meas = [fit_T_cam_board(cam, c.obj, c.uv) for c in caps]
    d = diagnose(cam, "eye-in-hand", caps, meas)
    f = fit_joint_offsets(cam, "eye-in-hand", d["best"][2], d["best"][3], caps)
    P = 12 + f.directions.shape[1]
    assert f.origin_offsets_m is None and f.scores.H.shape == (len(caps), P, P) and not np.any(f.scores.H_prior)
    for B in f.scores.B:
        assert np.allclose(B, B.T) and np.linalg.eigvalsh(B).min() > -1e-9 * np.abs(B).max()
    M = np.linalg.pinv(f.scores.H.sum(0))
    np.testing.assert_allclose(f.covariance, (M @ f.scores.B.sum(0) @ M)[:6, :6], rtol=1e-6, atol=1e-18)
    # the poses' noise is in it: with the corners' 0.10 px alone (Huber-weighted rows, so M's variance is an upper
    # bound of theirs) every axis of T would be several times tighter (encoder noise of 1e-4 rad moves a capture's
    # corners together by about 0.1-0.2 px)
    assert np.all(np.diag(f.covariance) > 3 * 0.10**2 * np.diag(M)[:6]), np.diag(f.covariance) / np.diag(M)[:6]
    J = np.c_[np.eye(6), np.zeros((6, P - 6))]
    null = jackknife_null(f.scores, leave_out_groups(len(caps), 40), J, reported="cluster")
    np.testing.assert_allclose(null["model_var"], np.diag(f.covariance), rtol=1e-6)
    assert np.all(null["reported_mean"] < 1.0) and np.all(null["excess"] > 1.0)
    fold = fit_joint_offsets(cam, "eye-in-hand", f.T, f.T_nuisance, caps[1:], uncertainty=False)
    assert fold.scores is None and np.all(np.isnan(fold.covariance))


def test_calibrate_handeye_chooses_the_offsets_when_the_arm_has_them(session):
    res = calibrate_handeye(session.camera_given, session.captures, mode="eye-in-hand", config=FAST)
    assert res.estimator == KINEMATIC
    loo = res.selection["leave_one_out_rms_px"]
    assert loo[KINEMATIC] < 0.5 * min(v for k, v in loo.items() if k != KINEMATIC)
    assert any("joints look offset" in w for w in res.warnings)
    jo = res.summary()["joint_offsets"]
    assert jo["used"] and jo["determined"] == 5 and len(jo["deg"]) == 7
    meas = [fit_T_cam_board(session.camera_given, c.obj, c.uv) for c in session.captures]
    fits = diagnose(session.camera_given, "eye-in-hand", session.captures, meas)["fits"]
    best_cf = min(_err_deg_mm(T, session.T_link_cam_identifiable)[1] for T, _ in fits.values())
    assert _err_deg_mm(res.T, session.T_link_cam_identifiable)[1] < best_cf / 2   # every closed form, in hindsight
    # the rms is that of the corrected arm
    assert res.rms_px < 0.3


def test_without_the_jacobian_or_switched_off_there_is_no_such_candidate(session):
    caps = [replace(c, J_link_q=None) for c in session.captures]
    res = calibrate_handeye(session.camera_given, caps, mode="eye-in-hand", config=FAST)
    assert KINEMATIC not in res.selection["leave_one_out_rms_px"] and res.joint_offsets is None
    res = calibrate_handeye(session.camera_given, session.captures, mode="eye-in-hand",
                            config=replace(FAST, joint_offsets=False))
    assert KINEMATIC not in res.selection["leave_one_out_rms_px"] and res.estimator != KINEMATIC


def test_a_fixed_camera_with_the_board_on_an_offset_arm():
    """Eye-to-hand (board on the flange): the same offsets determined, recovered, and the candidate chosen;
    the camera's pose error a fraction of the closed forms'. Joint 1's offset turns the arm about the base's
    z, which the camera's pose absorbs: the truth to compare with is the camera turned with it."""
    from calib.handeye import Capture, T_cam_board
    from calib.synthetic import default_handeye_geometry, sample_handeye_configurations
    from rigtools.robot import load_robot

    robot = load_robot("builtin:franka_panda")
    rng = np.random.default_rng(5)
    T, N = default_handeye_geometry(BOARD, "eye-to-hand")
    q_true, _ = sample_handeye_configurations(BOARD, CAMERA, mode="eye-to-hand", n=11, rng=rng, T=T, T_nuisance=N)
    offset = np.deg2rad([0.2, -0.25, 0.15, 0.3, -0.2, 0.25, -0.1])
    q_logged = q_true - offset
    L_true = robot.fk(q_true, "panda_link8")
    J = robot.body_jacobian(q_logged, "panda_link8")
    caps = []
    for k in range(len(q_true)):
        p = BOARD.object_points()
        uv = CAMERA.project((T_cam_board("eye-to-hand", T, N, L_true[k])[:3, :3] @ p.T).T
                            + T_cam_board("eye-to-hand", T, N, L_true[k])[:3, 3])
        caps.append(Capture(f"{k:02d}", robot.fk(q_logged[k], "panda_link8"), p, uv + rng.normal(0, 0.1, uv.shape),
                            J_link_q=J[k]))
    assert joint_offset_directions(caps).shape == (7, 5)
    res = calibrate_handeye(CAMERA, caps, mode="eye-to-hand", config=FAST)
    assert res.estimator == KINEMATIC
    got = np.array(res.joint_offsets["deg"])
    assert np.abs(got[1:6] - np.rad2deg(offset[1:6])).max() < 0.03, got
    # the truth the session determines: the camera turned about the base's z by joint 1's offset
    # (FK_true(q) = Rz(offset_1) FK(q - offset_1 e_1)) ...
    Rz = make_transform(matrix_from_rotvec([0, 0, offset[0]]), np.zeros(3))
    T_id = invert(Rz) @ T
    meas = [fit_T_cam_board(CAMERA, c.obj, c.uv) for c in caps]
    fits = diagnose(CAMERA, "eye-to-hand", caps, meas)["fits"]
    rot, tr = _err_deg_mm(res.T, T_id)
    assert tr < 0.5 * min(_err_deg_mm(Tc, T_id)[1] for Tc, _ in fits.values()), (rot, tr)


def test_the_tied_mean_never_averages_the_offset_arm_with_the_nominal_one():
    """``KINEMATIC``'s T is for the arm with its joint offsets: never in the mean, and adopted only when it
    predicts better than the nominal arm's choice beyond one paired SE (small exact cases of ``select_with_mean``)."""
    from calib.handeye import TIED_MEAN, select_with_mean

    names = [f"{k:02d}" for k in range(8)]
    base = np.array([1.0, 1.2, 0.9, 1.1, 1.0, 0.95, 1.05, 1.0])

    wiggle = np.array([1, -1, 1, -1, 1, -1, 1, -1.0])

    def loo(a):      # the same errors, moved capture by capture: tied with each other (paired mean ~ 0 +- SE)
        return {"per_capture": {n: {"px": float(v)} for n, v in zip(names, base + a * wiggle + 0.001 * abs(a))}}
    loos = {KINEMATIC: loo(0.0), "reprojection": loo(0.05), "closed-form tsai": loo(-0.05)}
    spreads = {KINEMATIC: 0.1, "reprojection": 0.2, "closed-form tsai": 0.3}
    seen = []

    def mean_loo(members):
        seen.append(list(members))
        return loo(0.0)
    chosen, info = select_with_mean(loos, spreads, mean_loo)
    assert seen == [["reprojection", "closed-form tsai"]] and info["tied_mean"]["members"] == seen[0]
    assert chosen == TIED_MEAN
    # tied with the nominal choice the joint offsets are not adopted, even with the smaller spread ...
    seen.clear()
    chosen, info = select_with_mean({k: loos[k] for k in (KINEMATIC, "reprojection")}, spreads, mean_loo)
    assert seen == [] and chosen == "reprojection" and info["joint_offsets_vs_choice"]["against"] == "reprojection"
    # ... only beyond one paired standard error of the difference from it
    better = {"per_capture": {n: {"px": float(v)} for n, v in zip(names, 0.8 * base + 0.01 * wiggle)}}
    chosen, info = select_with_mean({KINEMATIC: better, "reprojection": loos["reprojection"]}, spreads, mean_loo)
    assert chosen == KINEMATIC and info["nominal_choice"] == "reprojection"


def test_cli_an_offset_arm_the_rig_keeps_its_offsets_and_places_the_camera_with_them(tmp_path, capsys):
    """Rendered AprilGrid captures of an arm whose encoders read 0.2-0.3 deg off on joints 2-6: ``calib handeye``
    chooses the joint offsets, writes them as ``robot.joint_offsets_rad``, and the written rig's camera poses at
    the logged joints are the true ones (its FK adds the offsets)."""
    import yaml

    from calib.synthetic import synthetic_handeye_session, write_handeye_session
    from calib.targets import AprilGrid, target_to_dict
    from rigtools.rig import Rig, RigCamera, load_rig, save_rig
    from rigtools.robot import load_robot

    grid = AprilGrid(6, 6, 0.04, 0.3)
    session = synthetic_handeye_session(grid, CAMERA, mode="eye-in-hand", n_captures=12, seed=4)
    images, csv = write_handeye_session(session, tmp_path / "s")
    offset = np.deg2rad([0.0, 0.25, -0.2, 0.3, -0.25, 0.2, 0.0])      # joints 1 and 7: no session can tell
    lines = csv.read_text().splitlines()
    rows = [lines[0]] + [v.name + "," + ",".join(f"{x:.9f}" for x in q - offset)
                         for v, q in zip(session.views, session.q_true)]
    csv.write_text("\n".join(rows) + "\n")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(grid)))
    save_rig(Rig({"wrist": RigCamera("wrist", CAMERA)}), tmp_path / "rig.yaml")
    code, out, err = run_cli(
        ["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode", "eye-in-hand",
         "--target", str(tmp_path / "t.yaml"), "--captures", str(csv), "--images", str(images),
         "--out", str(tmp_path / "he.yaml"), "--quiet", "--whole-procedure-folds", "0"], capsys)
    assert code == 0, err
    assert "joint offsets estimated and used" in out and "warning: the arm's joints look offset" in err
    rig = load_rig(tmp_path / "he.yaml")
    assert rig.cameras["wrist"].calibration["handeye"]["estimator"] == KINEMATIC
    got = np.array([rig.joint_offsets_rad[f"panda_joint{k}"] for k in range(1, 8)])
    assert np.abs(np.rad2deg(got - offset)[1:6]).max() < 0.03, np.rad2deg(got)
    # the camera where it really was, from the logged joints through the rig's FK
    nominal = load_robot("builtin:franka_panda")
    q_logged = session.q_true - offset
    worst_mm = max(1e3 * np.linalg.norm(rig.T_world_cam("wrist", q)[:3, 3]
                                        - (nominal.fk(qt, "panda_link8") @ session.T_true)[:3, 3])
                   for q, qt in zip(q_logged, session.q_true))
    assert worst_mm < 0.5, worst_mm
    # with the joint origins freed too (--link-origins): the same choice, origin errors within their small prior
    # kept beside the offsets, and the rig (drawn in the report from the base link up) places the camera within
    # 1 mm (21 more unknowns on an arm without link errors cost some precision: 0.56 mm at worst here)
    code, out, err = run_cli(
        ["calib", "handeye", "--rig", str(tmp_path / "rig.yaml"), "--camera", "wrist", "--mode", "eye-in-hand",
         "--target", str(tmp_path / "t.yaml"), "--captures", str(csv), "--images", str(images),
         "--out", str(tmp_path / "he_o.yaml"), "--quiet", "--whole-procedure-folds", "0", "--link-origins"], capsys)
    assert code == 0, err
    assert "joint origins' errors estimated" in out and "robot.origin_offsets_m" in out
    rig = load_rig(tmp_path / "he_o.yaml")
    jo = rig.cameras["wrist"].calibration["handeye"]["joint_offsets"]
    assert rig.cameras["wrist"].calibration["handeye"]["estimator"] == KINEMATIC and jo["used"]
    assert set(rig.origin_offsets_m) == {f"panda_joint{k}" for k in range(1, 8)}
    assert max(np.abs(v).max() for v in rig.origin_offsets_m.values()) < 1e-3     # an arm without link errors
    assert len(jo["origin_offsets_mm"]) == 21 and jo["origin_prior_std_mm"] < 0.5
    worst_mm = max(1e3 * np.linalg.norm(rig.T_world_cam("wrist", q)[:3, 3]
                                        - (nominal.fk(qt, "panda_link8") @ session.T_true)[:3, 3])
                   for q, qt in zip(q_logged, session.q_true))
    assert worst_mm < 1.0, worst_mm


def _start(s):
    meas = [fit_T_cam_board(s.camera_given, c.obj, c.uv) for c in s.captures]
    d = diagnose(s.camera_given, "eye-in-hand", s.captures, meas)
    return d["best"][2], d["best"][3]


def test_link_origin_errors_are_fitted_under_a_prior_the_session_estimates():
    """Joint origins 0.5 mm off (0.29 mm per component): at the nominal arm even noise-free corners put T
    0.2-1.4 mm from the identifiable truth (mostly tz, the direction the wrist's motion leaves weak,
    bench/RESULTS.md session 15); with the origins freed under the prior the session estimates, T is
    within 0.05 mm of it, and the prior's std within a factor 1.6 of the true 0.29 mm. On a session
    without link errors (encoder noise only) the prior is about a third of that and T within 0.15 mm of
    the joint-offset fit's."""
    e = SessionErrors(link_length_mm=0.5, corner_noise_px=0.0, encoder_noise_rad=0.0, captures=(12, 12))
    s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=91)
    T0, N0 = _start(s)
    nominal = fit_joint_offsets(s.camera_given, "eye-in-hand", T0, N0, s.captures)
    f = fit_joint_offsets(s.camera_given, "eye-in-hand", T0, N0, s.captures, link_origins=True)
    assert _err_deg_mm(nominal.T, s.T_link_cam_identifiable)[1] > 0.2
    assert _err_deg_mm(f.T, s.T_link_cam_identifiable)[1] < 0.05
    assert f.origin_offsets_m.shape == (21,) and 0.29e-3 / 1.6 < f.origin_prior_std_m < 0.29e-3 * 1.6
    # the corrected captures are what the fit saw: the corners fit to the (zero) noise
    from calib.handeye import reprojection
    r = np.concatenate(reprojection(s.camera_given, "eye-in-hand", f.T, f.T_nuisance, f.captures))
    assert np.sqrt(np.mean(r ** 2)) < 0.02
    clean = franka_session_with_errors(BOARD, CAMERA, errors=SessionErrors(captures=(12, 12)), seed=91)
    T0, N0 = _start(clean)
    g = fit_joint_offsets(clean.camera_given, "eye-in-hand", T0, N0, clean.captures, link_origins=True)
    h = fit_joint_offsets(clean.camera_given, "eye-in-hand", T0, N0, clean.captures)
    assert g.origin_prior_std_m < 0.15e-3          # the encoder noise (1e-4 rad a joint) reads as about 0.1 mm
    assert _err_deg_mm(g.T, h.T)[1] < 0.15
    assert h.origin_offsets_m is None and h.origin_prior_std_m is None


def test_link_errors_are_told_from_each_captures_pose_noise_and_fitted_only_where_shown():
    """``link_origins="auto"`` (the default): the joint origins are freed only where the corners show link
    errors, by ``fit_joint_offsets``'s likelihood ratio (each capture's pose noise in the null too). An arm
    0.5 mm off (with the default corner and encoder noise) is detected and the rig's transform is then within
    3 reported std of the identifiable truth on every axis; of four arms without link errors at most one is
    "detected" (a 5 % test: two or more in four has probability 1.4 %), and one that is not keeps the nominal
    origins; ``False`` runs no test."""
    from calib.handeye import AXES, _theta
    from calib.uncertainty import variance_component_bound

    bound = variance_component_bound()
    lr = []
    for seed in range(85, 89):
        s = franka_session_with_errors(BOARD, CAMERA, errors=SessionErrors(captures=(12, 12)), seed=seed)
        lr.append(fit_joint_offsets(s.camera_given, "eye-in-hand", *_start(s), s.captures, link_origins=True).origin_lr)
    assert sum(x > bound for x in lr) <= 1, lr
    for link_mm, seed, shown in ((0.5, 91, True), (0.0, 92, False)):
        s = franka_session_with_errors(BOARD, CAMERA, errors=SessionErrors(link_length_mm=link_mm, captures=(12, 12)),
                                       seed=seed)
        res = calibrate_handeye(s.camera_given, s.captures, mode="eye-in-hand", config=FAST)
        test = res.joint_offsets["link_error_test"]
        assert test["rejected"] is shown and test["bound"] == bound, test
        assert ("origin_offsets_mm" in res.joint_offsets) is shown
        if shown:
            err = np.abs(_theta(s.T_link_cam_identifiable, res.T))   # deg about the camera's axes, mm
            assert np.all(err < 3 * np.array([res.std_deg_mm[a] for a in AXES])), (res.estimator, err, res.std_deg_mm)
    off = calibrate_handeye(s.camera_given, s.captures, mode="eye-in-hand", config=replace(FAST, link_origins=False))
    assert "link_error_test" not in off.joint_offsets


def test_the_lens_test_frees_the_link_origins_of_a_fit_that_freed_them():
    """``intrinsics_bias`` for the joint-offset fit with the link origins: its lens fits free the origins too,
    under that fit's prior (the lens and the origins trade off there as in the fit). On an arm with 0.5 mm
    link errors, a lens given right is not rejected; the same corners with K given without distortion are,
    and the k1 and k2 the refit would use are the true lens's within 0.01 and 0.02 (with the origins held at
    the fit's, which absorbed part of the missing distortion: -0.022 and -0.011 for the true -0.04 and 0.02)."""
    from calib.handeye import intrinsics_bias

    for given, rejected in (("true", False), ("none", True)):
        e = SessionErrors(link_length_mm=0.5, given_distortion=given, captures=(12, 12))
        s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=91)
        T0, N0 = _start(s)
        f = fit_joint_offsets(s.camera_given, "eye-in-hand", T0, N0, s.captures, link_origins=True)
        bias = intrinsics_bias(s.camera_given, "eye-in-hand", f.captures, f.T, f.T_nuisance,
                               joint_directions=f.directions, origins=(f.origin_offsets_m, f.origin_prior_std_m))
        assert bias["rejected"] is rejected, (given, bias["statistic"], bias["bound"])
        if rejected:
            k_true = np.asarray(CAMERA.dist, float)
            k1, k2 = bias["radial"]["shift"]
            assert abs(k1 - k_true[0]) < 0.01 and abs(k2 - k_true[1]) < 0.02, (k1, k2)
