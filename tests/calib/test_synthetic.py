"""Simulated Franka sessions with real sessions' errors (issue 22 item 3): each error source does
what its name says, and nothing else."""

import numpy as np
import pytest

from calib.synthetic import SessionErrors, fk_with_errors, franka_session_with_errors, sagged_board_points
from calib.targets import Checkerboard
from rigtools.camera import Camera
from rigtools.robot import load_robot
from rigtools.se3 import compose, invert, transform_points

ROBOT = load_robot()
CAMERA = Camera(640, 480, "opencv", [[615.0, 0, 321.3], [0, 615.5, 238.2], [0, 0, 1]], [-0.04, 0.02, 0.0, 0.0, 0.0])
BOARD = Checkerboard(9, 6, 0.03, 0.03)


def _nominal_residuals(s, camera, p_board=None):
    """(M, 2) per capture: the corners against their projection through nominal FK of the logged joints."""
    out = []
    for c in s.captures:
        p = BOARD.object_points() if p_board is None else p_board
        keep = [np.nonzero(np.all(p[:, :2] == o[:2], axis=1))[0][0] for o in c.obj]
        uv = camera.project(transform_points(compose(invert(s.T_link_cam), invert(c.T_world_link), s.T_world_board),
                                             p[keep]))
        out.append(uv - c.uv)
    return np.concatenate(out)


def test_fk_with_errors_is_the_robot_fk_without_errors_and_moves_with_them():
    q = np.random.default_rng(0).uniform(-1.5, 1.5, (6, 7))
    chain = ROBOT.chain("panda_link8")
    exact = fk_with_errors(ROBOT, q, "panda_link8", origin_offsets_m=np.zeros((len(chain), 3)))
    np.testing.assert_allclose(exact, ROBOT.fk(q, "panda_link8"), atol=1e-12)
    off = np.zeros((len(chain), 3))
    off[0, 2] = 0.001                                   # the first origin 1 mm up: the flange 1 mm up
    moved = fk_with_errors(ROBOT, q, "panda_link8", origin_offsets_m=off)
    np.testing.assert_allclose(moved[:, :3, 3] - exact[:, :3, 3], np.tile([0, 0, 0.001], (6, 1)), atol=1e-12)


def test_sagged_board_sags_at_the_centre_only():
    p = sagged_board_points(BOARD, 3e-4)
    flat = BOARD.object_points()
    np.testing.assert_array_equal(p[:, :2], flat[:, :2])
    assert p[:, 2].max() == pytest.approx(3e-4, rel=0.05) and p[:, 2].min() == pytest.approx(0.0, abs=1e-12)


def test_clean_session_fits_the_nominal_model_at_the_corner_noise():
    e = SessionErrors(corner_noise_px=0.1, encoder_noise_rad=0.0, captures=(8, 8))
    s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=3)
    assert len(s.captures) == 8
    np.testing.assert_array_equal(s.camera_given.dist, CAMERA.dist)
    r = _nominal_residuals(s, CAMERA)
    assert 0.08 < np.std(r) < 0.12                      # only the corner noise
    np.testing.assert_allclose(s.q_true, s.q_logged, atol=1e-15)
    # the same seed: the same session
    again = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=3)
    np.testing.assert_array_equal(again.captures[4].uv, s.captures[4].uv)


@pytest.mark.parametrize("errors, lo_px", [
    (SessionErrors(joint_offset_deg=(0.1, 0.3), corner_noise_px=0.0, encoder_noise_rad=0.0), 1.0),
    (SessionErrors(link_length_mm=0.5, corner_noise_px=0.0, encoder_noise_rad=0.0), 0.1),
    (SessionErrors(given_distortion="none", corner_noise_px=0.0, encoder_noise_rad=0.0), None),
    (SessionErrors(board_sag_mm=0.3, corner_noise_px=0.0, encoder_noise_rad=0.0), 0.05),
])
def test_each_error_source_moves_the_corners_off_the_nominal_model(errors, lo_px):
    s = franka_session_with_errors(BOARD, CAMERA, errors=errors, seed=5)
    assert 8 <= len(s.captures) <= 15
    if errors.given_distortion == "none":
        # the corners are the true lens's; the calibration is told there is no distortion
        assert np.all(s.camera_given.dist == 0) and np.abs(_nominal_residuals(s, CAMERA)).max() < 1e-9
        assert np.sqrt(np.mean(_nominal_residuals(s, s.camera_given) ** 2)) > 0.5
        return
    off = np.abs(np.rad2deg(s.joint_offset_rad))
    if errors.joint_offset_deg[1] > 0:
        assert np.all((off >= 0.1 - 1e-12) & (off <= 0.3 + 1e-12))
    else:
        assert np.all(off == 0)
    r = _nominal_residuals(s, CAMERA)
    assert np.sqrt(np.mean(r ** 2)) > lo_px
    if errors.board_sag_mm:                             # the true (bent) board explains the corners exactly
        assert np.abs(_nominal_residuals(s, CAMERA, sagged_board_points(BOARD, 3e-4))).max() < 1e-9


def test_the_identifiable_hand_eye_predicts_every_capture_through_the_nominal_arm():
    """Only the last joint's offset and the fixed origins after it: the real arm is the nominal one
    times a constant transform of the flange, which ``T_link_cam_identifiable`` absorbs exactly."""
    e = SessionErrors(joint_offset_deg=(0.2, 0.3), corner_noise_px=0.0, encoder_noise_rad=0.0, captures=(8, 8))
    s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=2)
    assert np.rad2deg(abs(s.joint_offset_rad[-1])) >= 0.2
    # with only joint 7 wrong (the others' offsets undone) the identifiable transform predicts exactly
    q_only7 = s.q_logged.copy()
    q_only7[:, -1] += s.joint_offset_rad[-1]
    L_real = ROBOT.fk(q_only7, "panda_link8")
    for k, c in enumerate(s.captures):
        np.testing.assert_allclose(compose(c.T_world_link, s.T_link_cam_identifiable), compose(L_real[k], s.T_link_cam),
                                   atol=1e-12)


def test_the_identifiable_hand_eye_absorbs_the_last_joint_origin_error_along_its_axis():
    """A translation of the last joint's origin along its axis commutes with the rotation about it: the
    real arm with only that error (and the fixed origins after it) is the nominal arm times a constant
    flange transform, which ``T_link_cam_identifiable`` absorbs exactly (session 15 found the truth
    without it: up to 0.8 mm of tz on the ``links`` sessions, that no estimator could see)."""
    from calib.synthetic import fk_with_errors

    e = SessionErrors(link_length_mm=0.5, corner_noise_px=0.0, encoder_noise_rad=0.0, captures=(8, 8))
    s = franka_session_with_errors(BOARD, CAMERA, errors=e, seed=91)
    chain = ROBOT.chain("panda_link8")
    last = max(j for j, joint in enumerate(chain) if joint.movable)
    R = chain[last].T_parent_child0[:3, :3]
    a = R @ np.asarray(chain[last].axis, dtype=float)                # the axis in the parent's frame
    kept = np.zeros_like(s.origin_offsets_m)
    kept[last] = (s.origin_offsets_m[last] @ a) * a
    kept[last + 1:] = s.origin_offsets_m[last + 1:]
    assert 1e3 * abs(s.origin_offsets_m[last] @ a) > 0.3              # a sizeable error along the axis
    L_real = fk_with_errors(ROBOT, s.q_logged, "panda_link8", origin_offsets_m=kept)
    for k, c in enumerate(s.captures):
        np.testing.assert_allclose(compose(c.T_world_link, s.T_link_cam_identifiable), compose(L_real[k], s.T_link_cam),
                                   atol=1e-12)
