import cv2
import numpy as np
import pytest
import torch
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from rigtools.camera import Camera
from rigtools.rays import camera_token_rays, plucker_rays, reciprocal_product, token_directions_cam, token_grid_uv
from rigtools.rig import load_rig
from rigtools.se3 import make_transform, matrix_from_rotvec

K = np.array([[615.0, 0, 321.5], [0, 612.0, 238.2], [0, 0, 1]])
DIST = np.array([-0.12, 0.05, 0.0007, -0.0004, 0.01])


def test_token_grid_matches_contract():
    uv = token_grid_uv(256, 256)
    assert uv.shape == (64, 2)
    assert np.allclose(uv[0], [15.5, 15.5]) and np.allclose(uv[1], [47.5, 15.5]) and np.allclose(uv[8], [15.5, 47.5])
    assert np.allclose(uv[-1], [(7 + 0.5) * 32 - 0.5] * 2)
    assert token_grid_uv(256, 320).shape == (80, 2)
    with pytest.raises(ValueError):
        token_grid_uv(250, 256)


def independent_rays(K, dist, T_world_cam, size=256, native=(640, 480)):
    """Rays by another route: map token centres back to native pixels, undistort with OpenCV."""
    W, H = native
    sx, sy = size / W, size / H
    s = 32
    out = []
    for i in range(size // s):
        for j in range(size // s):
            u_r, v_r = (j + 0.5) * s - 0.5, (i + 0.5) * s - 0.5
            u, v = (u_r + 0.5) / sx - 0.5, (v_r + 0.5) / sy - 0.5    # inverse of the resize map
            xy = cv2.undistortPointsIter(np.array([[[u, v]]]), K, dist, None, None,
                                         (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 500, 1e-16))[0, 0]
            d_cam = np.array([xy[0], xy[1], 1.0])
            d = T_world_cam[:3, :3] @ (d_cam / np.linalg.norm(d_cam))
            c = T_world_cam[:3, 3]
            out.append(np.r_[d, np.cross(c, d)])
    return np.array(out)


def test_rays_match_independent_computation_with_distortion_and_resize():
    T = make_transform(matrix_from_rotvec([0.3, -1.2, 0.4]), [1.1, -0.4, 0.7])
    cam = Camera(640, 480, "opencv", K, DIST)
    rays = camera_token_rays(cam, T, dtype=torch.float64).numpy()
    assert rays.shape == (64, 6)
    assert np.abs(rays - independent_rays(K, DIST, T)).max() < 1e-8
    # distortion matters: the pinhole shortcut K^-1 differs visibly
    pin = camera_token_rays(Camera(640, 480, "pinhole", K), T, dtype=torch.float64).numpy()
    assert np.abs(pin[:, :3] - rays[:, :3]).max() > 1e-3


def test_rays_batched_over_views_and_frames():
    cams = [Camera(640, 480, "opencv", K, DIST), Camera(320, 240, "pinhole", K * [[0.5], [0.5], [1]])]
    d_cam = torch.stack([torch.from_numpy(token_directions_cam(c)) for c in cams])[:, None]  # (V, 1, N, 3)
    rng = np.random.default_rng(0)
    T = np.stack([[make_transform(matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3)) for _ in range(5)]
                  for _ in cams])  # (V, T, 4, 4)
    rays = plucker_rays(d_cam, T)
    assert rays.shape == (2, 5, 64, 6) and rays.dtype == torch.float64
    for v, c in enumerate(cams):
        for t in range(5):
            assert torch.allclose(rays[v, t], camera_token_rays(c, T[v, t], dtype=torch.float64))
    d = rays[..., :3]
    assert torch.allclose(d.norm(dim=-1), torch.ones(()).double())
    # moment is perpendicular to direction and its norm is the line's distance from the origin
    assert torch.allclose((d * rays[..., 3:]).sum(-1), torch.zeros(()).double(), atol=1e-12)


def test_rig_rays_for_a_mounted_camera_follow_fk():
    rig = load_rig("examples/franka_rig.yaml")
    q = np.array([[0.1, -0.6, 0.1, -2.2, 0.05, 1.6, 0.8], [0.3, -0.4, 0.0, -2.0, 0.1, 1.7, 0.5]])
    T = rig.T_world_cam("wrist", q)
    robot = rig.robot()
    for k in range(2):
        assert np.allclose(T[k], robot.fk_reference(q[k], "panda_hand") @ rig.cameras["wrist"].T_link_cam, atol=1e-12)
    rays = camera_token_rays(rig.cameras["wrist"].camera, T)
    assert rays.shape == (2, 64, 6) and rays.dtype == torch.float32
    assert torch.allclose(rays[:, :, 3:] , torch.linalg.cross(torch.from_numpy(T[:, None, :3, 3]).float().expand(2, 64, 3),
                                                              rays[:, :, :3], dim=-1), atol=1e-6)


def unit(v):
    return v / np.linalg.norm(v)


def line(c, d):
    d = unit(np.asarray(d, float))
    return torch.from_numpy(np.r_[d, np.cross(c, d)])


vec = arrays(np.float64, 3, elements=st.floats(-2, 2, allow_nan=False))
dirs = vec.filter(lambda v: np.linalg.norm(v) > 0.1)


@settings(max_examples=200, deadline=None)
@given(vec, dirs, dirs)
def test_reciprocal_zero_through_a_common_centre(c, d1, d2):
    assert abs(float(reciprocal_product(line(c, d1), line(c, d2)))) < 1e-12


@settings(max_examples=200, deadline=None)
@given(vec, vec, vec)
def test_reciprocal_zero_for_intersecting_lines(p, c1, c2):
    """Rays from two camera centres that see the same point intersect there."""
    if np.linalg.norm(p - c1) < 0.1 or np.linalg.norm(p - c2) < 0.1:
        return
    assert abs(float(reciprocal_product(line(c1, p - c1), line(c2, p - c2)))) < 1e-12


@settings(max_examples=200, deadline=None)
@given(vec, dirs, dirs, st.floats(0.05, 3.0))
def test_reciprocal_of_skew_lines_is_sin_times_distance(c, d1, d2, gap):
    d1, d2 = unit(d1), unit(d2)
    n = np.cross(d1, d2)
    sin = np.linalg.norm(n)
    if sin < 0.05:
        return
    n /= sin
    r = float(reciprocal_product(line(c, d1), line(c + gap * n, d2)))
    assert abs(r) > 0
    assert np.isclose(abs(r), sin * gap, rtol=1e-9)


def test_reciprocal_zero_for_parallel_lines():
    assert abs(float(reciprocal_product(line(np.zeros(3), [0, 0, 1]), line(np.array([1.0, 2, 0]), [0, 0, 1])))) < 1e-15
