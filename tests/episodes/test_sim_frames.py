"""Where the simulator's frames meet ours (episodes.sim_frames): SAPIEN camera axes, scene frame."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from episodes.sim_frames import R_CV_SAPIEN, T_from_pq_wxyz, T_sim_cam_for_fixed, T_world_cam_from_extrinsic_cv, \
    points_world_from_sim, sapien_camera_pose
from rigtools import se3

finite = st.floats(-3, 3, allow_nan=False, allow_infinity=False)
vec3 = arrays(np.float64, 3, elements=finite)
quat = arrays(np.float64, 4, elements=st.floats(-1, 1, allow_nan=False)).filter(lambda q: np.linalg.norm(q) > 1e-3)
pose = st.builds(lambda q, t: se3.make_transform(se3.matrix_from_qxyzw(q), t), quat, vec3)

# OpenCV camera axes written in SAPIEN camera axes (x forward, y left, z up), by hand:
# x_cv (right) = -y_sapien, y_cv (down) = -z_sapien, z_cv (forward) = +x_sapien.
R_SAPIEN_CV = np.array([[0.0, 0.0, 1.0],
                        [-1.0, 0.0, 0.0],
                        [0.0, -1.0, 0.0]])


def test_R_CV_SAPIEN_is_a_proper_rotation():
    assert np.array_equal(R_CV_SAPIEN.T @ R_CV_SAPIEN, np.eye(3))
    assert np.linalg.det(R_CV_SAPIEN) == 1.0
    assert np.array_equal(R_CV_SAPIEN.T, R_SAPIEN_CV)


@settings(max_examples=100, deadline=None)
@given(pose)
def test_sapien_camera_pose_maps_the_axes(T_parent_cam):
    S = sapien_camera_pose(T_parent_cam)
    np.testing.assert_allclose(S[:3, 3], T_parent_cam[:3, 3], atol=1e-12)     # same optical centre
    np.testing.assert_allclose(S[:3, 0], T_parent_cam[:3, 2], atol=1e-12)     # forward = optical axis +z_cv
    np.testing.assert_allclose(S[:3, 1], -T_parent_cam[:3, 0], atol=1e-12)    # left = -x_cv
    np.testing.assert_allclose(S[:3, 2], -T_parent_cam[:3, 1], atol=1e-12)    # up = -y_cv
    assert se3.transform_problem(S) is None


def test_sapien_camera_pose_hand_value():
    # an OpenCV camera at (1, 2, 3) looking along world -z (down), image right = world +x
    T = se3.make_transform(np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]), np.array([1.0, 2, 3]))
    S = sapien_camera_pose(T)
    assert np.array_equal(S[:3, :3], [[0, -1, 0], [0, 0, 1], [-1, 0, 0]])  # forward -z, left -x, up +y
    assert np.array_equal(S[:3, 3], [1, 2, 3])


def extrinsic_cv_of(T_sim_sapiencam: np.ndarray) -> np.ndarray:
    """What ManiSkill reports for a camera at a SAPIEN pose: ``T_cam_sim`` with OpenCV axes (3x4)."""
    T_sim_cv = T_sim_sapiencam.copy()
    T_sim_cv[:3, :3] = T_sim_sapiencam[:3, :3] @ R_SAPIEN_CV
    return se3.invert(T_sim_cv)[:3, :]


@settings(max_examples=100, deadline=None)
@given(pose, pose)
def test_extrinsic_cv_round_trip(T_sim_world, T_world_cam):
    S = T_sim_cam_for_fixed(T_sim_world, T_world_cam)
    E = extrinsic_cv_of(S)
    np.testing.assert_allclose(T_world_cam_from_extrinsic_cv(E, T_sim_world), T_world_cam, atol=1e-9)
    E44 = np.vstack([E, [0, 0, 0, 1]])
    np.testing.assert_allclose(T_world_cam_from_extrinsic_cv(E44, T_sim_world), T_world_cam, atol=1e-9)


def test_extrinsic_cv_batched():
    rng = np.random.default_rng(0)
    T_sim_world = se3.make_transform(se3.matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3))
    Ts = np.stack([se3.make_transform(se3.matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3))
                   for _ in range(5)])
    E = np.stack([extrinsic_cv_of(T_sim_cam_for_fixed(T_sim_world, T)) for T in Ts])  # (5, 3, 4)
    got = T_world_cam_from_extrinsic_cv(E, T_sim_world)
    assert got.shape == (5, 4, 4)
    np.testing.assert_allclose(got, Ts, atol=1e-9)


def test_T_sim_cam_for_fixed_uses_the_robot_base_pose():
    # tabletop tasks: the Panda's base at x = -0.615 m in the scene; a camera at the world origin
    T_sim_world = se3.make_transform(np.eye(3), np.array([-0.615, 0.0, 0.0]))
    S = T_sim_cam_for_fixed(T_sim_world, np.eye(4))
    np.testing.assert_allclose(S[:3, 3], [-0.615, 0, 0], atol=1e-15)
    # an OpenCV camera with the world's axes: SAPIEN forward = world +z, left = -x, up = -y
    assert np.array_equal(S[:3, :3], [[0, -1, 0], [0, 0, -1], [1, 0, 0]])


def test_T_from_pq_wxyz_hand_quaternion():
    h = np.sqrt(0.5)
    T = T_from_pq_wxyz(np.array([1.0, 2.0, 3.0, h, 0.0, 0.0, h]))  # 90 deg about z, scalar first
    np.testing.assert_allclose(T[:3, :3], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert np.array_equal(T[:3, 3], [1, 2, 3]) and np.array_equal(T[3], [0, 0, 0, 1])
    # batched, and an unnormalised quaternion is the same rotation
    Tb = T_from_pq_wxyz(np.array([[1.0, 2.0, 3.0, 2 * h, 0, 0, 2 * h], [0, 0, 0, 1.0, 0, 0, 0]]))
    assert Tb.shape == (2, 4, 4)
    np.testing.assert_allclose(Tb[0], T, atol=1e-15)
    np.testing.assert_allclose(Tb[1], np.eye(4), atol=1e-15)


def test_points_world_from_sim_hand_values():
    T_sim_world = se3.make_transform(np.eye(3), np.array([-0.615, 0.0, 0.0]))
    np.testing.assert_allclose(points_world_from_sim(np.zeros(3), T_sim_world), [0.615, 0, 0], atol=1e-15)
    # base rotated 90 deg about z and at (1, 0, 0): the scene point (1, 1, 0) is 1 m along the base's +x
    Rz = np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    T = se3.make_transform(Rz, np.array([1.0, 0, 0]))
    np.testing.assert_allclose(points_world_from_sim(np.array([[1.0, 1, 0], [1, 0, 2]]), T), [[1, 0, 0], [0, 0, 2]],
                               atol=1e-15)
    # any leading shape, one point included
    p = np.arange(24, dtype=float).reshape(2, 4, 3)
    got = points_world_from_sim(p, T)
    assert got.shape == (2, 4, 3)
    np.testing.assert_allclose(got, (p - [1.0, 0, 0]) @ Rz, atol=1e-12)  # row vectors: R^T p = p R
    np.testing.assert_allclose(points_world_from_sim(p[1, 2], T), got[1, 2], atol=1e-12)


def test_a_float32_pose_with_rounding_past_the_rig_tolerance_comes_back_orthonormal():
    from rigtools.se3 import matrix_from_rotvec, transform_problem

    E = np.eye(4)
    E[:3, :3] = matrix_from_rotvec(np.array([0.3, -1.2, 2.0]))
    E[:3, 3] = [0.1, -0.4, 0.9]
    E[:3, :3] += 2e-6 * np.array([[1, -1, 0], [0, 1, 1], [-1, 0, 1]])   # what float32 + the simulator left
    assert transform_problem(E) is not None
    T = T_world_cam_from_extrinsic_cv(E.astype(np.float32)[:3], np.eye(4))
    assert transform_problem(T) is None
    np.testing.assert_allclose(se3.invert(T), E, atol=1e-5)


_SPHERE_CENTRES = """
import json, sys
import numpy as np, sapien
from episodes.sim_frames import R_CV_SAPIEN, sapien_intrinsic
from rigtools import se3
scene = sapien.Scene()
scene.set_ambient_light([1, 1, 1])
b = scene.create_actor_builder()
b.add_sphere_visual(radius=0.15, material=sapien.render.RenderMaterial(base_color=[1, 1, 1, 1]))
ball = b.build_kinematic(name="ball")
cam = scene.add_camera("c", 200, 160, 1.0, 0.01, 10)
cam.entity.set_pose(sapien.Pose(se3.make_transform(R_CV_SAPIEN, np.zeros(3))))   # at the origin, OpenCV axes
ball.set_pose(sapien.Pose(p=[0.0, 0.0, 1.0]))
v, u = np.mgrid[0:160, 0:200]
out = []
for cx, cy in json.loads(sys.argv[1]):
    K = sapien_intrinsic(np.array([[150.0, 0, cx], [0, 150.0, cy], [0, 0, 1]]))
    cam.set_focal_lengths(K[0, 0], K[1, 1])
    cam.set_principal_point(K[0, 2], K[1, 2])
    scene.update_render()
    cam.take_picture()
    mask = (cam.get_picture("Segmentation")[..., 1] > 0).astype(float)
    out.append([(mask * u).sum() / mask.sum(), (mask * v).sum() / mask.sum()])
print(json.dumps(out))
"""


def test_sapien_intrinsic_renders_the_optical_axis_at_the_opencv_principal_point():
    """A sphere on the optical axis must image as a disc centred on OpenCV's (cx, cy) (pixel centres at
    integers). SAPIEN given K unchanged centres it on (cx - 0.5, cy - 0.5): its pixel origin is the
    image's corner. Rendered by SAPIEN itself (a lit sphere, a 200 x 160 camera) in a fresh process: a
    ManiSkill environment made earlier in this one changes the renderer's shader."""
    import json
    import subprocess
    import sys

    import pytest

    pytest.importorskip("sapien")
    from episodes.sim_frames import sapien_intrinsic

    K = np.array([[150.0, 0, 100.0], [0, 150.0, 80.0], [0, 0, 1]])
    K_s = sapien_intrinsic(K)
    assert K_s[0, 2] == 100.5 and K_s[1, 2] == 80.5 and np.array_equal(K_s[:2, :2], K[:2, :2])
    assert K[0, 2] == 100.0                                                            # K itself unchanged
    points = [[100.0, 80.0], [110.6, 75.1]]
    run = subprocess.run([sys.executable, "-c", _SPHERE_CENTRES, json.dumps(points)], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    centres = json.loads(run.stdout.strip().splitlines()[-1])
    for (cx, cy), centre in zip(points, centres):
        assert centre == pytest.approx((cx, cy), abs=0.05), (cx, cy, centre)
