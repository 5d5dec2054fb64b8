"""Issue 22 item 3: a small Monte Carlo of the reported std on simulated Franka sessions with real
sessions' errors (the long one: bench/bench_handeye_coverage.py, bench/RESULTS.md)."""

from dataclasses import replace

import numpy as np
import pytest

from calib.handeye import AXES, HandEyeConfig, _deg_mm_jacobian, calibrate_handeye
from calib.synthetic import SessionErrors, franka_session_with_errors
from calib.targets import Checkerboard
from rigtools.camera import Camera
from rigtools.se3 import invert, rotvec_from_matrix

CAMERA = Camera(640, 480, "opencv", [[615.0, 0, 321.3], [0, 615.5, 238.2], [0, 0, 1]], [-0.04, 0.02, 0.0, 0.0, 0.0])
BOARD = Checkerboard(9, 6, 0.03, 0.03)
FAST = HandEyeConfig(whole_procedure_folds=0)        # the whole-procedure jackknife is the bench's


def _z(res, s, std):
    D = invert(s.T_link_cam_identifiable) @ res.T
    err = np.r_[np.rad2deg(rotvec_from_matrix(D[:3, :3])), 1e3 * (res.T[:3, 3] - s.T_link_cam_identifiable[:3, 3])]
    return np.abs(err) / np.array([std[a] for a in AXES])


def _shift_deg_mm(b: dict, T) -> dict:
    """The lens test's shift of T per reported axis (deg / mm), as ``intrinsics_bias`` judges it."""
    return dict(zip(AXES, _deg_mm_jacobian(T) @ np.asarray(b["d_local"])))


def test_a_lens_given_without_distortion_is_caught_and_its_bias_reported():
    """A K without distortion for a lens with k1 = -0.04 (one real session's rig), ``rejected_lens="inflate"``:
    the hand-eye's depth is biased by several of the model's std in every session; the lens test
    rejects it and the reported std covers the error."""
    e = SessionErrors(given_distortion="none", captures=(8, 9))
    z_before, z_after = [], []
    for seed in (1, 2):
        s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=seed)
        res = calibrate_handeye(s.camera_given, s.captures, mode="eye-in-hand",
                                config=replace(FAST, rejected_lens="inflate"))
        b = res.intrinsics_bias
        assert b["rejected"] and b["statistic"] > 3 * b["bound"]
        assert any("reject the given lens distortion" in w for w in res.warnings)
        assert "given intrinsics' bias" in res.std_source and res.summary()["intrinsics_bias"] is b
        # per axis, d_a^2 less its variance at the positive part: a bias this far beyond its noise is
        # added almost whole on the axes it moves (the largest shift's axis)
        sh, var, shift = b["shrink"], b["shift_var"], _shift_deg_mm(b, res.T)
        big = max(AXES, key=lambda a: abs(shift[a]) / np.sqrt(var[a]))
        for a in AXES:
            assert sh[a] == pytest.approx(max(0.0, 1 - var[a] / shift[a] ** 2), abs=1e-9)
        assert sh[big] > 0.8
        z_before.append(_z(res, s, b["std_before"]))
        z_after.append(_z(res, s, res.std_deg_mm))
    z_before, z_after = np.array(z_before), np.array(z_after)
    assert z_before.max() > 4                              # the bias the model's std does not see
    # (the bias added less its own noise per axis: an axis whose shift is within its noise gets little,
    # so one of the 12 may stand beyond 3; the 360-session Monte Carlo, bench/RESULTS.md, is the check
    # of the rate)
    assert np.mean(z_after < 2) >= 0.75 and np.mean(z_after < 3) >= 11 / 12, z_after


def test_a_rejected_lens_is_refitted_and_the_transform_centred_on_the_truth():
    """The default, ``rejected_lens="refit-radial"``: the same lens given without distortion is rejected and the
    calibration redone with k1, k2 where the corners put them. The transform then lies within its std of the
    truth (the inflated std of the given lens's transform, centred on the biased estimate, sits at the
    error's own size: about half its 1-std intervals miss), the depth error is a fraction of the given
    lens's, and the result's camera carries the refitted k1 within 3 of its std of the true -0.04; the
    k1, k2 covariance (a jackknife over captures) is propagated into the reported std."""
    e = SessionErrors(given_distortion="none", captures=(9, 10))
    z, tz_ratio = [], []
    for seed in (1, 2):
        s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=seed)
        res = calibrate_handeye(s.camera_given, s.captures, mode="eye-in-hand", config=FAST)
        b = res.intrinsics_bias
        assert b["rejected"] and b["radial"]["cov_from"] == "jackknife over captures"
        refit = b["refit"]
        assert res.camera.dist[0] == pytest.approx(refit["k1"]) and res.camera.dist[1] == pytest.approx(refit["k2"])
        assert refit["k1_given"] == 0.0 and abs(refit["k1"] + 0.04) < 3 * refit["k1_std"], refit
        assert "dist0" in res.noise["intrinsics_uncertainty_included"]
        assert "refitted" in res.std_source and any("so it was redone with k1" in w for w in res.warnings)
        assert b["after_refit"] is not None and not b["after_refit"]["rejected"]
        assert "link_error_test" in res.joint_offsets        # the refit's own test, under the refitted lens
        # the given lens's transform is off by about the shift that freeing k1 makes (its bias estimate)
        tz_ratio.append(1e3 * abs(res.T[2, 3] - s.T_link_cam_identifiable[2, 3]) / abs(b["shift"]["tz_mm"]))
        z.append(_z(res, s, res.std_deg_mm))
    z = np.array(z)
    assert max(tz_ratio) < 0.5, tz_ratio
    assert z.max() < 3 and np.mean(z < 2) >= 10 / 12, z


def test_the_lens_test_keeps_quiet_on_a_right_lens():
    e = SessionErrors(captures=(8, 9))
    for seed in (1, 2):
        s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=seed)
        res = calibrate_handeye(s.camera_given, s.captures, mode="eye-in-hand", config=FAST)
        b = res.intrinsics_bias
        assert not b["rejected"] and b["std_before"] == pytest.approx(res.std_deg_mm, rel=1e-9)
        assert abs(b["want"]["k1"]) < 0.005
        # no bias: the shift is its own noise, d_a^2 / its variance of order one per axis
        shift = _shift_deg_mm(b, res.T)
        z2 = [shift[a] ** 2 / b["shift_var"][a] for a in AXES]
        assert np.median(z2) < 4 and max(z2) < 40, z2
        assert np.mean(_z(res, s, res.std_deg_mm) < 3) >= 5 / 6


def test_a_given_k1_with_its_own_std_is_judged_with_it():
    """A lens calibrated from other images is given with its k1's std: a k1 off by that std's
    order is its estimation error, not a wrong lens. The same session is rejected when the given k1
    is taken as exact and kept when its std is passed (the k1 shift judged against both variances)."""
    e = SessionErrors(captures=(12, 12))
    s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=4)
    d = np.array(s.camera_given.dist, dtype=float)
    d[0] += 0.008                                       # a k1 error a 10-image calibration can make
    cam = Camera(CAMERA.width, CAMERA.height, "opencv", s.camera_given.K, d)
    exact = calibrate_handeye(cam, s.captures, mode="eye-in-hand", config=FAST)
    assert exact.intrinsics_bias["rejected"], exact.intrinsics_bias
    names = ["fx", "fy", "cx", "cy", "dist0", "dist1", "dist2", "dist3", "dist4"]
    C = np.diag([0.3, 0.3, 0.3, 0.3, 0.006, 0.01, 1e-4, 1e-4, 0.01]) ** 2
    given = calibrate_handeye(cam, s.captures, mode="eye-in-hand", config=FAST, intrinsics_covariance=(names, C))
    b = given.intrinsics_bias
    assert not b["rejected"] and b["k1_std_given"] == pytest.approx(0.006)
    assert b["statistic"] < exact.intrinsics_bias["statistic"] / 2
    assert not any("reject the given lens distortion" in w for w in given.warnings)


def test_the_lens_shift_variance_is_about_right_on_right_lenses():
    """Monte Carlo of ``intrinsics_bias``'s ``shift_var`` (the cluster-robust variance of the shift that is
    subtracted from the squared shift): 20 sessions of 8-12 captures with the right lens, the test run at
    the true T: per axis the squared shift over its variance is chi-square with one degree of freedom when
    the variance is right (median 0.45). The shift is k1's alone (fx, fy, cx, cy at the given): its
    sandwich is here about 1.6x the variance (median 0.28; with all five freed it was about 2x low,
    median near 0.9), which subtracts a little too much from the squared shift; a variance 4x too small
    (median about 1.8) or 3x too large (0.15) fails."""
    from calib.handeye import _nuisance_guess, intrinsics_bias
    from calib.intrinsics import fit_T_cam_board

    r = []
    for seed in range(20):
        s = franka_session_with_errors(BOARD, CAMERA, errors=SessionErrors(captures=(8, 12)), seed=seed)
        meas = [fit_T_cam_board(s.camera_given, c.obj, c.uv) for c in s.captures]
        N = _nuisance_guess("eye-in-hand", s.T_link_cam, [c.T_world_link for c in s.captures], meas)
        b = intrinsics_bias(s.camera_given, "eye-in-hand", s.captures, s.T_link_cam, N)
        shift = _shift_deg_mm(b, s.T_link_cam)
        r += [shift[a] ** 2 / b["shift_var"][a] for a in AXES]
    assert 0.2 < np.median(r) < 1.5, np.median(r)
