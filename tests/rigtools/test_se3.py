import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from rigtools import se3

finite = st.floats(-10, 10, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)
quat = arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False)).filter(lambda q: np.linalg.norm(q) > 1e-3)


def transform_from(q, t):
    return se3.make_transform(se3.matrix_from_qxyzw(q), t)


@settings(max_examples=200, deadline=None)
@given(quat, vec3)
def test_invert_round_trip(q, t):
    T = transform_from(q, t)
    assert np.allclose(se3.compose(T, se3.invert(T)), np.eye(4), atol=1e-12)
    assert np.allclose(se3.invert(se3.invert(T)), T, atol=1e-12)
    assert se3.transform_problem(T) is None


@settings(max_examples=100, deadline=None)
@given(quat, vec3, quat, vec3, arrays(np.float64, (5, 3), elements=finite))
def test_compose_maps_points_in_order(q1, t1, q2, t2, p_c):
    T_a_b, T_b_c = transform_from(q1, t1), transform_from(q2, t2)
    p_a = se3.transform_points(T_a_b, se3.transform_points(T_b_c, p_c))
    assert np.allclose(se3.transform_points(se3.compose(T_a_b, T_b_c), p_c), p_a, atol=1e-10)


@settings(max_examples=200, deadline=None)
@given(quat)
def test_quaternion_round_trip_and_order(q):
    R = se3.matrix_from_qxyzw(q)
    q2 = se3.qxyzw_from_matrix(R)
    assert q2[3] >= 0
    assert np.isclose(np.linalg.norm(q2), 1.0)
    # same rotation, up to the sign of the quaternion
    qn = q / np.linalg.norm(q)
    assert min(np.abs(q2 - qn).max(), np.abs(q2 + qn).max()) < 1e-9
    assert np.allclose(se3.qxyzw_from_qwxyz(se3.qwxyz_from_qxyzw(q2)), q2)


def test_quaternion_order_is_scalar_last():
    # 90 degrees about z: (x, y, z, w) = (0, 0, sin 45, cos 45)
    R = se3.matrix_from_qxyzw([0, 0, np.sqrt(0.5), np.sqrt(0.5)])
    assert np.allclose(R, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert np.allclose(se3.qwxyz_from_qxyzw([0, 0, np.sqrt(0.5), np.sqrt(0.5)]), [np.sqrt(0.5), 0, 0, np.sqrt(0.5)])


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, 3, elements=st.floats(-3, 3, allow_nan=False)))
def test_rotvec_round_trip_and_angle(rv):
    if np.linalg.norm(rv) >= np.pi - 1e-6:
        rv = rv / np.linalg.norm(rv) * (np.pi - 1e-3)
    R = se3.matrix_from_rotvec(rv)
    assert np.allclose(se3.rotvec_from_matrix(R), rv, atol=1e-9)
    assert np.isclose(se3.rotation_angle(R), np.linalg.norm(rv), atol=1e-12)


def test_rotation_angle_small_is_accurate():
    R = se3.matrix_from_rotvec([1e-9, 0, 0])
    assert np.isclose(se3.rotation_angle(R), 1e-9, rtol=1e-6)


@pytest.mark.parametrize("bad, words", [
    (np.diag([1.0, 1.0, -1.0, 1.0]), "reflection"),
    (np.diag([1.0, 1.0, 1.001, 1.0]), "orthonormal"),
    (np.array([[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 1, 1.0]]), "last row"),
    (np.full((4, 4), np.nan), "NaN"),
    (np.eye(3), "4x4"),
])
def test_transform_problem_names_the_problem(bad, words):
    assert words in se3.transform_problem(bad)
    with pytest.raises(ValueError, match=words):
        se3.check_transform(bad)


def test_rpy_matches_scipy_xyz_extrinsic():
    from scipy.spatial.transform import Rotation
    rpy = np.array([0.3, -0.7, 1.9])
    assert np.allclose(se3.matrix_from_rpy(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), atol=1e-15)


@settings(max_examples=100, deadline=None)
@given(quat, vec3, quat, vec3, st.floats(0, 1))
def test_interpolation_slerp_and_linear(q0, t0, q1, t1, s):
    T0, T1 = transform_from(q0, t0), transform_from(q1, t1)
    out = se3.interpolate_transforms([0.0, 2.0 * s, 2.0], [0.0, 2.0], np.stack([T0, T1]))
    assert np.array_equal(out[0], T0) and np.array_equal(out[2], T1)  # exact at samples
    Tm = out[1]
    assert se3.transform_problem(Tm) is None
    assert np.allclose(Tm[:3, 3], (1 - s) * t0 + s * t1, atol=1e-9)
    # slerp: constant angular speed along the geodesic
    total = se3.rotation_angle(T0[:3, :3].T @ T1[:3, :3])
    a0 = se3.rotation_angle(T0[:3, :3].T @ Tm[:3, :3])
    a1 = se3.rotation_angle(Tm[:3, :3].T @ T1[:3, :3])
    assert np.isclose(a0 + a1, total, atol=1e-7)
    if total < np.pi - 1e-3:  # geodesic is unique away from 180 degrees
        assert np.isclose(a0, s * total, atol=1e-7)


def test_interpolation_many_samples_and_errors():
    t = np.array([0.0, 1.0, 3.0])
    Ts = np.stack([se3.make_transform(se3.matrix_from_rotvec([0, 0, a]), [a, 0, 0]) for a in (0.0, 0.5, 1.5)])
    out = se3.interpolate_transforms([0.5, 2.0], t, Ts)
    assert np.allclose(se3.rotvec_from_matrix(out[:, :3, :3])[:, 2], [0.25, 1.0])
    assert np.allclose(out[:, 0, 3], [0.25, 1.0])
    with pytest.raises(ValueError, match="within"):
        se3.interpolate_transforms([3.5], t, Ts)
    with pytest.raises(ValueError, match="increasing"):
        se3.interpolate_transforms([0.5], np.array([0.0, 0.0, 1.0]), Ts)


@settings(max_examples=100, deadline=None)
@given(quat, vec3)
def test_tum_round_trip(q, t):
    T = transform_from(q, t)
    assert np.allclose(se3.transform_from_tum_row(se3.tum_row_from_transform(T)), T, atol=1e-12)


def test_se3_exp_matches_closed_forms():
    # pure translation, pure rotation, and the screw motion's fixed point
    assert np.allclose(se3.se3_exp([0, 0, 0, 1, 2, 3]), se3.make_transform(np.eye(3), [1, 2, 3]))
    assert np.allclose(se3.se3_exp([0, 0, 0.4, 0, 0, 0])[:3, :3], se3.matrix_from_rotvec([0, 0, 0.4]))
    from scipy.linalg import expm
    xi = np.array([0.3, -0.2, 0.5, 0.1, 0.4, -0.3])
    W = np.array([[0, -xi[2], xi[1]], [xi[2], 0, -xi[0]], [-xi[1], xi[0], 0]])
    A = np.zeros((4, 4))
    A[:3, :3], A[:3, 3] = W, xi[3:]
    assert np.allclose(se3.se3_exp(xi), expm(A), atol=1e-12)
