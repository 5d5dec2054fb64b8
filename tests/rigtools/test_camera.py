import cv2
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rigtools.camera import Camera

K = np.array([[600.0, 0, 320.0], [0, 610.0, 240.0], [0, 0, 1]])
DISTS = {
    4: [-0.1, 0.02, 0.001, -0.002],
    5: [-0.1, 0.02, 0.001, -0.002, 0.003],
    8: [-0.1, 0.02, 0.001, -0.002, 0.003, 0.01, 0.002, 0.001],
    12: [-0.1, 0.02, 0.001, -0.002, 0.003, 0.01, 0.002, 0.001, 0.001, -0.002, 0.0015, 0.0005],
    14: [-0.1, 0.02, 0.001, -0.002, 0.003, 0.01, 0.002, 0.001, 0.001, -0.002, 0.0015, 0.0005, 0.01, -0.02],
}
FISHEYE = [0.05, -0.01, 0.002, -0.0005]


def points(n=300, seed=0):
    return np.random.default_rng(seed).uniform([-0.5, -0.4, 0.8], [0.5, 0.4, 2.0], (n, 3))


@pytest.mark.parametrize("n", sorted(DISTS))
def test_opencv_projection_matches_cv2(n):
    cam = Camera(640, 480, "opencv", K, DISTS[n])
    P = points()
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), K, np.array(DISTS[n]))
    assert np.abs(cam.project(P) - ref[:, 0]).max() < 1e-9


def test_fisheye_projection_matches_cv2():
    cam = Camera(640, 480, "fisheye", K, FISHEYE)
    P = points()
    ref, _ = cv2.fisheye.projectPoints(P[:, None], np.zeros(3), np.zeros(3), K, np.array(FISHEYE))
    assert np.abs(cam.project(P) - ref[:, 0]).max() < 1e-9


@pytest.mark.parametrize("model,dist", [("pinhole", []), ("fisheye", FISHEYE)] + [("opencv", d) for d in DISTS.values()])
def test_unproject_inverts_project(model, dist):
    cam = Camera(640, 480, model, K, dist)
    P = points()
    d = cam.unproject(cam.project(P))
    assert np.allclose(np.linalg.norm(d, axis=-1), 1.0)
    assert np.abs(d - P / np.linalg.norm(P, axis=-1, keepdims=True)).max() < 1e-11


def test_undistort_agrees_with_cv2_undistort_points():
    cam = Camera(640, 480, "opencv", K, DISTS[5])
    uv = np.random.default_rng(1).uniform([0, 0], [639, 479], (200, 2))
    ref = cv2.undistortPointsIter(uv[:, None], K, np.array(DISTS[5]), None, None,
                                  (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-15))[:, 0]
    assert np.abs(cam.undistort(cam.pixels_to_normalized(uv)) - ref).max() < 1e-8


def test_undistort_refuses_fold_over():
    # strong barrel distortion folds back beyond its maximum radius: no valid inverse there
    cam = Camera(640, 480, "opencv", K, [-0.6, 0.0, 0.0, 0.0])
    r_max = np.sqrt(1 / (3 * 0.6))               # where d(r(1+k1 r^2))/dr = 0
    rd_max = r_max * (1 - 0.6 * r_max**2)
    xy = cam.undistort(np.array([[rd_max * 1.05, 0.0], [0.1, 0.05]]))
    assert np.isnan(xy[0]).all() and np.isfinite(xy[1]).all()


def test_behind_camera_is_nan():
    cam = Camera(640, 480, "opencv", K, DISTS[5])
    assert np.isnan(cam.project(np.array([[0.1, 0.1, -1.0]]))).all()


@settings(max_examples=50, deadline=None)
@given(st.floats(0.2, 4.0), st.floats(0.2, 4.0))
def test_resize_maps_pixels_by_contract(sx, sy):
    """u' = sx*(u+0.5) - 0.5: projecting with the resized camera equals mapping the pixels."""
    cam = Camera(640, 480, "opencv", K, DISTS[5])
    P = points(50)
    uv = cam.project(P)
    small = cam.scaled(sx, sy)
    expect = np.stack([sx * (uv[:, 0] + 0.5) - 0.5, sy * (uv[:, 1] + 0.5) - 0.5], axis=-1)
    assert np.allclose(small.project(P), expect, atol=1e-9)
    assert np.isclose(small.fx, sx * cam.fx) and np.isclose(small.cx, sx * (cam.cx + 0.5) - 0.5)


def test_resized_to_256_and_crop():
    cam = Camera(640, 480, "pinhole", K)
    r = cam.resized(256, 256)
    assert (r.width, r.height) == (256, 256)
    assert np.isclose(r.fx, 600 * 0.4) and np.isclose(r.cy, (240 + 0.5) * 256 / 480 - 0.5)
    c = cam.cropped(x0=80, y0=0, width=480, height=480)
    P = points(20)
    assert np.allclose(c.project(P), cam.project(P) - [80, 0])
    with pytest.raises(ValueError):
        cam.cropped(x0=200, y0=0, width=480, height=480)


@pytest.mark.parametrize("kwargs, key", [
    (dict(width=0), "width"), (dict(height=-3), "height"), (dict(model="kb8"), "model"),
    (dict(K=np.diag([-1.0, 600, 1])), "K"), (dict(K=np.array([[600, 1.0, 320], [0, 600, 240], [0, 0, 1]])), "K"),
    (dict(dist=[0.1, 0.2, 0.3]), "dist"), (dict(dist=[np.nan, 0, 0, 0, 0]), "dist"),
])
def test_invalid_cameras_name_their_key(kwargs, key):
    args = dict(width=640, height=480, model="opencv", K=K, dist=DISTS[5])
    args.update(kwargs)
    with pytest.raises(ValueError, match=f"^{key}: "):
        Camera(**args)


def test_camera_is_immutable():
    cam = Camera(640, 480, "opencv", K, DISTS[5])
    with pytest.raises(ValueError):
        cam.K[0, 0] = 1.0


@pytest.mark.parametrize("n", sorted(DISTS))
def test_distortion_jacobian_matches_central_differences(n):
    """The analytic Jacobian that Newton's undistortion uses, against central differences."""
    from rigtools.camera import _opencv_distort, _opencv_distort_jacobian

    dist = np.array(DISTS[n])
    xy = np.random.default_rng(n).uniform(-0.6, 0.6, (500, 2))
    h = 1e-6
    J_num = np.stack([(_opencv_distort(xy + [h, 0], dist) - _opencv_distort(xy - [h, 0], dist)) / (2 * h),
                      (_opencv_distort(xy + [0, h], dist) - _opencv_distort(xy - [0, h], dist)) / (2 * h)], axis=-1)
    assert np.abs(_opencv_distort_jacobian(xy, dist) - J_num).max() < 1e-8


@pytest.mark.parametrize("cx, cy, size", [
    (640.0, 360.0, "1280x720"),          # a 1280x720 K given for 640x360
    (959.5, 539.5, "1920x1080"),         # a 1920x1080 K
    (649.372, 362.527, "1280x720"),      # a real, off-centre 1280x720 calibration
    (640.0, 100.0, None),                # no one scale fits both axes: no guess
    (-3.0, 180.0, None),
])
def test_principal_point_outside_the_image_is_a_problem(cx, cy, size):
    cam = Camera(640, 360, "pinhole", [[500.0, 0, cx], [0, 500.0, cy], [0, 0, 1]])
    key, msg = cam.principal_point_problem()
    assert key == "K" and "lies outside the 640x360 image" in msg
    assert (f"({size}?)" in msg) if size else ("cx must be in [-0.5, 639.5], cy in [-0.5, 359.5]" in msg)


@pytest.mark.parametrize("cx, cy", [(-0.5, -0.5), (639.5, 359.5), (100.0, 300.0), (319.5, 179.5)])
def test_principal_point_inside_the_image_even_far_off_centre(cx, cy):
    assert Camera(640, 360, "pinhole", [[500.0, 0, cx], [0, 500.0, cy], [0, 0, 1]]).principal_point_problem() is None


def test_crops_and_resizes_build_cameras_whatever_their_principal_point():
    """Only readers of files refuse an outside principal point: a crop beside the optical centre
    (a tile of a mosaic) is a real camera, and a resize keeps the point inside."""
    cam = Camera(640, 480, "pinhole", K)
    tile = cam.cropped(x0=400, y0=0, width=240, height=240)
    assert tile.cx == -80 and tile.principal_point_problem() is not None
    edge = Camera(641, 479, "pinhole", [[600.0, 0, 640.5], [0, 600.0, 478.5], [0, 0, 1]])
    for w, h in [(256, 256), (100, 37), (1283, 958)]:
        assert edge.resized(w, h).principal_point_problem() is None
