"""``anyview rig show`` and the rig picture of the hand-eye report (calib.show, rigtools.draw)."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from calib.show import handeye_scene, neutral_q, rig_scene
from calib.synthetic import synthetic_handeye_session, write_handeye_session
from calib.targets import AprilGrid, target_to_dict
from clitools import assert_one_line_error, run_cli
from rigtools.draw import frustum_corners
from rigtools.rig import Rig, RigCamera, load_rig, save_rig
from rigtools.robot import load_robot
from rigtools.se3 import invert, make_transform

from rigtools.camera import Camera

REPO = Path(__file__).resolve().parents[2]
EXAMPLE_RIG = REPO / "examples" / "franka_rig.yaml"
EXAMPLE_LOG = REPO / "examples" / "joint_log.csv"
GRID = AprilGrid(6, 6, 0.04, 0.3)
TRUE_OPENCV = Camera(640, 480, "opencv", [[600.0, 0, 320.5], [0, 602.0, 239.5], [0, 0, 1]],
                     [-0.1, 0.05, 0.001, -0.0005, 0.0])


def test_rig_show_draws_the_example_rig_at_the_joint_log(tmp_path, capsys):
    out = tmp_path / "show"
    rc, stdout, err = run_cli(["rig", "show", "--rig", EXAMPLE_RIG, "--joints", EXAMPLE_LOG, "--out", out], capsys)
    assert rc == 0, err
    assert "11 pose(s)" in stdout and "fixed, wrist" in stdout
    assert (out / "rig.png").stat().st_size > 20_000
    page = (out / "index.html").read_text()
    assert 'src="rig.png"' in page and page.count("<tr>") == 3          # header + two cameras
    rc, stdout, _ = run_cli(["rig", "show", "--rig", EXAMPLE_RIG, "--joints", EXAMPLE_LOG, "--max-poses", "3",
                             "--out", out], capsys)
    assert rc == 0 and "3 pose(s)" in stdout


def test_rig_show_bad_input_is_one_line(tmp_path, capsys):
    a_file = tmp_path / "taken"
    a_file.write_text("x")
    rc, _, err = run_cli(["rig", "show", "--rig", EXAMPLE_RIG, "--out", a_file], capsys)
    assert_one_line_error(rc, err, str(a_file))
    log = tmp_path / "log.csv"
    log.write_text(EXAMPLE_LOG.read_text().replace("panda_joint4", "joint_four"))
    rc, _, err = run_cli(["rig", "show", "--rig", EXAMPLE_RIG, "--joints", log, "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, str(log), "panda_joint4")
    rc, _, err = run_cli(["rig", "show", "--rig", EXAMPLE_RIG, "--max-poses", "0", "--out", tmp_path / "o"], capsys)
    assert_one_line_error(rc, err, "--max-poses")
    assert not (tmp_path / "o" / "rig.png").exists()


def test_rig_scene_places_mounted_cameras_through_fk_and_lists_what_it_leaves_out():
    rig = load_rig(EXAMPLE_RIG)
    rig = rig.with_camera(RigCamera("new", TRUE_OPENCV))                    # intrinsics only
    robot = rig.robot()
    q = np.array([[0.1, -0.6, 0.2, -2.1, 0.1, 1.7, 0.6], [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]])
    scene = rig_scene(rig, q=q, depth_m=0.2)
    assert [c.name for c in scene.cameras] == ["fixed", "wrist"]
    assert any("new" in n and "no pose" in n for n in scene.notes)
    wrist = scene.cameras[1]
    assert wrist.mounted and wrist.corners.shape == (2, 5, 3)
    T_world_cam = robot.fk(q, "panda_hand") @ rig.cameras["wrist"].T_link_cam
    np.testing.assert_allclose(wrist.corners, frustum_corners(rig.cameras["wrist"].camera, T_world_cam, depth_m=0.2),
                               atol=1e-12)
    np.testing.assert_allclose(scene.cameras[0].corners[0, 0], rig.cameras["fixed"].T_world_cam[:3, 3])
    np.testing.assert_allclose(scene.chains[:, -1], robot.fk(q, "panda_hand_tcp")[:, :3, 3], atol=1e-12)
    assert scene.boards is None
    assert rig_scene(rig).chains.shape[0] == 1                              # the neutral pose
    fixed_only = Rig({"fixed": rig.cameras["fixed"]})                       # no robot named, nothing mounted
    assert rig_scene(fixed_only).chains is None and len(rig_scene(fixed_only).cameras) == 1
    np.testing.assert_allclose(neutral_q(robot, "panda_hand_tcp")[3], -2.356194)


def test_handeye_scene_without_joints_draws_the_link_poses():
    robot = load_robot()
    q = np.array([[0.1, -0.6, 0.2, -2.1, 0.1, 1.7, 0.6], [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]])
    L = robot.fk(q, "panda_link8")
    T_link_board = np.eye(4)
    scene = handeye_scene(mode="eye-to-hand", camera=TRUE_OPENCV, camera_name="fixed",
                          T=load_rig(EXAMPLE_RIG).cameras["fixed"].T_world_cam, T_nuisance=T_link_board,
                          T_world_link=L, extent=GRID.extent())
    assert scene.chains is None and scene.link_frames.shape == (2, 4, 4)
    assert scene.boards.shape == (2, 4, 3)                                   # the board rides on the link
    np.testing.assert_allclose(scene.boards[:, 0], L[:, :3, 3] + np.einsum("bij,j->bi", L[:, :3, :3],
                                                                           [GRID.extent()[0], GRID.extent()[2], 0]))
    with_chain = handeye_scene(mode="eye-in-hand", camera=TRUE_OPENCV, camera_name="wrist", T=np.eye(4),
                               T_nuisance=np.eye(4), T_world_link=L, extent=None, robot=robot, q=q,
                               link="panda_link8")
    np.testing.assert_allclose(with_chain.chains[:, -1], L[:, :3, 3], atol=1e-12)
    assert with_chain.cameras[0].mounted and with_chain.boards is None and with_chain.cameras[0].axis_ends is None
    # a board 0.5 m straight ahead of each camera: the dashed axes end at it, the pyramids at 0.3 of it
    x0, x1, y0, y1 = GRID.extent()
    T_cam_board = make_transform(np.eye(3), [-(x0 + x1) / 2, -(y0 + y1) / 2, 0.5])
    board = handeye_scene(mode="eye-in-hand", camera=TRUE_OPENCV, camera_name="wrist", T=np.eye(4),
                          T_nuisance=L[0] @ T_cam_board, T_world_link=L[:1], extent=GRID.extent())
    cam = board.cameras[0]
    np.testing.assert_allclose(cam.axis_ends[0], (L[0] @ T_cam_board)[:3, :] @ [(x0 + x1) / 2, (y0 + y1) / 2, 0, 1],
                               atol=1e-12)
    np.testing.assert_allclose((invert(L[0]) @ np.r_[cam.corners[0, 1], 1])[2], 0.3 * 0.5, atol=1e-12)


def test_handeye_report_and_rig_show_draw_the_board_and_the_captures(tmp_path, capsys):
    session = synthetic_handeye_session(GRID, TRUE_OPENCV, mode="eye-to-hand", n_captures=10, seed=7)
    images, csv = write_handeye_session(session, tmp_path / "s")
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(target_to_dict(GRID)))
    save_rig(Rig({"fixed": RigCamera("fixed", TRUE_OPENCV)}), tmp_path / "rig.yaml")
    rc, _, err = run_cli(["calib", "handeye", "--rig", tmp_path / "rig.yaml", "--camera", "fixed", "--mode",
                          "eye-to-hand", "--target", tmp_path / "t.yaml", "--captures", csv, "--images", images,
                          "--out", tmp_path / "he.yaml", "--quiet"], capsys)
    assert rc == 0, err
    report = tmp_path / "he_fixed_handeye_report"
    assert (report / "rig.png").stat().st_size > 20_000
    page = (report / "index.html").read_text()
    assert 'src="rig.png"' in page and "<pre>" not in page and "id='rig-view'" in page   # picture + interactive
    assert len(re.findall(r'<td class="num">-?\d+\.\d{6}</td>', page)) >= 16   # T_world_cam as a 4x4 table

    rc, stdout, err = run_cli(["rig", "show", "--rig", tmp_path / "he.yaml", "--out", tmp_path / "show"], capsys)
    assert rc == 0, err
    assert "hand-eye captures of camera fixed" in (tmp_path / "show" / "index.html").read_text()
    assert re.search(r"robot \(\d+ poses\)", (tmp_path / "show" / "index.html").read_text())   # the robot is drawn
    scene = rig_scene(load_rig(tmp_path / "he.yaml"), q=session.q_logged, carried_board_of="fixed")
    assert scene.boards.shape == (10, 4, 3)
    other = rig_scene(load_rig(tmp_path / "he.yaml"), q=session.q_logged[:2])     # e.g. a task's joint log
    assert other.boards is None and any("rode on panda_link8" in n for n in other.notes)
    # the board the calibration found sits where the simulated one was (within a few mm)
    robot = load_robot()
    x0, _, y0, _ = GRID.extent()
    corner_true = (robot.fk(session.q_true, "panda_link8") @ session.T_nuisance_true)[:, :3, :] @ [x0, y0, 0, 1]
    assert np.max(np.linalg.norm(scene.boards[:, 0] - corner_true, axis=1)) < 5e-3


def test_interactive_view_draws_every_stroke_inside_the_canvas_and_turns(tmp_path, capsys):
    """The page's script, run by node on a recording canvas: every polyline drawn, inside the
    canvas, projected as an orthographic camera at the first view's azimuth and elevation would
    (right-handed: not mirrored), and a drag turns the view."""
    import json
    import shutil
    import subprocess

    from rigtools.draw import VIEWS_DEG

    node = shutil.which("node")
    if node is None:
        pytest.skip("node (a JavaScript runtime) is not installed: the viewer script cannot be run here")
    out = tmp_path / "show"
    rc, _, err = run_cli(["rig", "show", "--rig", EXAMPLE_RIG, "--joints", EXAMPLE_LOG, "--out", out], capsys)
    assert rc == 0, err
    page = (out / "index.html").read_text()
    proc = subprocess.run([node, str(Path(__file__).with_name("rig_view_harness.js")), str(out / "index.html")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout)
    first, turned = result["frames"][0], result["frames"][-1]
    data = json.loads(re.search(r"<script type='application/json' id='rig-data'>(.*?)</script>", page, re.S)[1])
    n_paths = sum(len(st["points"]) for st in data["strokes"] if st["kind"] in ("lines", "polygons"))
    assert sum(op[0] == "stroke" for op in first) == n_paths
    xy = np.array([op[1:3] for op in first if op[0] in ("M", "L")])
    assert np.all(np.isfinite(xy)) and np.all((xy >= 0) & (xy <= [900, 640]))
    # the robot's first chain, projected here with an explicit right-handed view frame
    el, az = np.radians(VIEWS_DEG[0])
    v = np.array([np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), np.sin(el)])   # towards the viewer
    right = np.cross([0, 0, 1.0], v)
    right /= np.linalg.norm(right)
    up = np.cross(v, right)
    chain = np.array(next(st for st in data["strokes"] if st["legend"].startswith("robot"))["points"][0])
    k = min(900, 640) / (2.1 * data["radius"])
    p = chain - data["centre"]
    expected = np.stack([450 + k * p @ right, 320 - k * p @ up], axis=1)
    starts = [i for i, op in enumerate(first) if op[0] == "M"]
    chain_ops = [op for op in first[starts[3]:] if op[0] in ("M", "L")][:len(chain)]  # after the 3 world axes
    np.testing.assert_allclose(np.array([op[1:3] for op in chain_ops]), expected, atol=1e-6)
    assert result["angles"][0] == f"elevation {VIEWS_DEG[0][0]:g} deg, azimuth {VIEWS_DEG[0][1]:g} deg"
    assert result["angles"][1] != result["angles"][0] and turned != first
