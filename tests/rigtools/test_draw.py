"""Geometry of the rig picture (rigtools.draw): frustums, kinematic chains, boards, the PNG."""

from __future__ import annotations

import numpy as np
import pytest

from rigtools.camera import Camera
from rigtools.draw import (CameraShape, RigScene, board_outline, chain_links, chain_points, default_end_link,
                           draw_scene, frustum_corners, frustum_segments, image_corner_pixels, optical_axis_points,
                           pose_subset)
from rigtools.robot import franka_fk_dh, load_robot
from rigtools.se3 import invert, make_transform, matrix_from_rotvec, transform_points

DISTORTED = Camera(640, 480, "opencv", [[600.0, 0, 318.0], [0, 604.0, 242.0], [0, 0, 1]],
                   [-0.12, 0.06, 0.001, -0.0008, 0.0])
FISHEYE = Camera(320, 240, "fisheye", [[150.0, 0, 160.2], [0, 150.0, 119.7], [0, 0, 1]], [0.05, -0.01, 0.002, 0.0])


def _poses(n, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([make_transform(matrix_from_rotvec(rng.normal(size=3)), rng.normal(size=3)) for _ in range(n)])


@pytest.mark.parametrize("camera", [DISTORTED, FISHEYE], ids=["opencv", "fisheye"])
@pytest.mark.parametrize("depth_m", [0.05, 0.3])
def test_frustum_corners_back_project_to_the_image_corners_at_the_depth(camera, depth_m):
    T_world_cam = _poses(3)
    c = frustum_corners(camera, T_world_cam, depth_m=depth_m)
    assert c.shape == (3, 5, 3)
    np.testing.assert_allclose(c[:, 0], T_world_cam[:, :3, 3], atol=1e-12)       # apex = camera centre
    p_cam = transform_points(invert(T_world_cam), c)                               # back in the camera frame
    np.testing.assert_allclose(p_cam[:, 1:, 2], depth_m, atol=1e-12)              # on the plane z = depth
    uv = camera.project(p_cam[:, 1:])
    np.testing.assert_allclose(uv, np.broadcast_to(image_corner_pixels(camera), uv.shape), atol=1e-6)
    # OpenCV frame: the first corner (top-left pixel) is left (x < 0) and up (y < 0) of the axis
    assert np.all(p_cam[:, 1, 0] < 0) and np.all(p_cam[:, 1, 1] < 0)
    assert np.all(p_cam[:, 3, 0] > 0) and np.all(p_cam[:, 3, 1] > 0)


def test_optical_axis_points_are_on_the_camera_z_axis():
    T = _poses(3, seed=5)
    p = transform_points(invert(T), optical_axis_points(T, depth_m=0.7)[:, None])[:, 0]
    np.testing.assert_allclose(p, np.broadcast_to([0, 0, 0.7], p.shape), atol=1e-12)


def test_frustum_of_a_single_pose_and_bad_depth():
    c = frustum_corners(DISTORTED, np.eye(4), depth_m=0.1)
    assert c.shape == (5, 3)
    with pytest.raises(ValueError):
        frustum_corners(DISTORTED, np.eye(4), depth_m=0.0)


def test_frustum_segments_join_apex_to_corners_then_the_border():
    c = frustum_corners(DISTORTED, _poses(2), depth_m=0.2)
    s = frustum_segments(c)
    assert s.shape == (2, 8, 2, 3)
    np.testing.assert_array_equal(s[:, :4, 0], np.broadcast_to(c[:, :1], (2, 4, 3)))
    np.testing.assert_array_equal(s[:, :4, 1], c[:, 1:])
    np.testing.assert_array_equal(s[:, 4, 0], c[:, 1])          # the top edge: top-left -> top-right
    np.testing.assert_array_equal(s[:, 4, 1], c[:, 2])
    np.testing.assert_array_equal(s[:, 7, 1], c[:, 1])          # the border closes


def test_chain_ends_at_fk_and_passes_through_the_flange():
    robot = load_robot("builtin:franka_panda")
    end = default_end_link(robot)
    assert end == "panda_hand_tcp"
    links = chain_links(robot, end)
    assert links[0] == robot.base_link and links[-1] == end and "panda_link8" in links
    rng = np.random.default_rng(1)
    lim = robot.joint_limits(end)
    q = rng.uniform(lim[:, 0], lim[:, 1], (4, 7))
    pts = chain_points(robot, q, end_link=end)
    assert pts.shape == (4, len(links), 3)
    np.testing.assert_allclose(pts[:, -1], robot.fk(q, end)[:, :3, 3], atol=1e-12)
    np.testing.assert_allclose(pts[:, 0], 0.0, atol=1e-12)                           # the base at the origin
    k8 = links.index("panda_link8")
    for b in range(4):                                                                # independent DH reference
        np.testing.assert_allclose(pts[b, k8], franka_fk_dh(q[b])[:3, 3], atol=1e-9)
    with pytest.raises(ValueError):
        chain_points(robot, q[:, :6], end_link=end)


def test_board_outline_and_pose_subset():
    T = _poses(2, seed=3)
    b = board_outline((-0.03, 0.27, -0.03, 0.18), T)
    assert b.shape == (2, 4, 3)
    local = transform_points(invert(T), b)
    np.testing.assert_allclose(local[..., 2], 0, atol=1e-12)
    np.testing.assert_allclose(local[0, 2, :2], [0.27, 0.18], atol=1e-12)
    assert pose_subset(5, 12).tolist() == [0, 1, 2, 3, 4]
    idx = pose_subset(100, 12)
    assert len(idx) == 12 and idx[0] == 0 and idx[-1] == 99


def test_draw_scene_writes_a_two_view_png(tmp_path):
    import matplotlib.image

    robot = load_robot("builtin:franka_panda")
    q = np.array([[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785], [0.3, -0.5, 0.1, -2.0, 0.0, 1.6, 0.7]])
    T_world_cam = robot.fk(q, "panda_hand") @ make_transform(np.eye(3), [0.05, 0, 0.04])
    scene = RigScene(chains=chain_points(robot, q, end_link="panda_hand_tcp"),
                     cameras=(CameraShape("wrist", frustum_corners(DISTORTED, T_world_cam), True),),
                     boards=board_outline((0, 0.3, 0, 0.2), make_transform(np.eye(3), [0.5, 0, 0]))[None],
                     title="test", notes=("two poses",))
    path = draw_scene(scene, tmp_path / "rig.png")
    assert path.stat().st_size > 20_000
    img = matplotlib.image.imread(path)
    assert img.shape[1] > 1.5 * img.shape[0]                  # two panels side by side
    assert not list(tmp_path.glob(".*"))                      # no temporary file left
