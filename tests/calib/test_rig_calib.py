"""anyview calib rig on simulated whole-rig sessions (a wrist camera on panda_hand, two fixed
cameras, a fixed checkerboard; exact renders): static captures, and a streaming session with the
camera clock 40 ms ahead of the robot's; bad sessions refused in one line with nothing written."""

from pathlib import Path

import numpy as np
import pytest
import yaml
from clitools import assert_one_line_error, run_cli
from session_folders import write_session

from calib.synthetic import write_rig_session
from rigtools.rig import load_rig
from rigtools.se3 import rotvec_from_matrix

LIMITS = {"wrist": (0.5, 0.05), "left": (2.0, 0.1), "right": (2.0, 0.1)}   # mm, deg


@pytest.fixture(scope="module")
def static_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("static") / "session"
    return root, write_rig_session(root, streaming=False, n_captures=12, seed=3)


@pytest.fixture(scope="module")
def streaming_session(tmp_path_factory):
    root = tmp_path_factory.mktemp("streaming") / "session"
    return root, write_rig_session(root, streaming=True, time_offset_s=0.04, n_captures=12, seed=4)


@pytest.fixture(scope="module")
def hand_session(tmp_path_factory):
    """The board on panda_hand, seen by the two fixed cameras only."""
    root = tmp_path_factory.mktemp("hand") / "session"
    return root, write_rig_session(root, streaming=False, n_captures=8, board="panda_hand", seed=1)


def _without_intrinsics(root: Path, dest: Path, *cameras: str) -> Path:
    """A copy of the session at ``dest`` whose rig gives ``cameras`` no intrinsics (no K, dist, size or model)."""
    import shutil

    shutil.copytree(root, dest)
    rig = yaml.safe_load((dest / "rig.yaml").read_text())
    for c in cameras:
        for key in ("K", "dist", "width", "height", "model"):
            del rig["cameras"][c][key]
    (dest / "rig.yaml").write_text(yaml.safe_dump(rig))
    return dest


def _check_intrinsics(cam, K_true: list, dist_true: list) -> dict:
    """A camera calibrated from the session: fx, fy, cx, cy and the distortion within 3 std (its
    ``calibration.intrinsics`` std, as calib intrinsics records it) of the truth. Returns that block."""
    intr = cam.calibration["intrinsics"]
    std = intr["std"]
    got = {"fx": cam.camera.fx, "fy": cam.camera.fy, "cx": cam.camera.cx, "cy": cam.camera.cy,
           **{f"dist{i}": d for i, d in enumerate(cam.camera.dist)}}
    true = {"fx": K_true[0][0], "fy": K_true[1][1], "cx": K_true[0][2], "cy": K_true[1][2],
            **{f"dist{i}": d for i, d in enumerate(dist_true)}}
    for k, s in std.items():
        assert abs(got[k] - true[k]) <= 3 * s, (k, got[k], true[k], s)
    assert cam.calibration["handeye"]["intrinsics_source"].startswith("calibrated from the session's images")
    assert set(std) <= set(cam.calibration["covariance"]["names"])
    return intr


def _errors(T_est, T_true):
    """Rotation error (deg, about the camera's axes: gtsam local coordinates) and translation error (mm, parent)."""
    return (np.rad2deg(rotvec_from_matrix(T_true[:3, :3].T @ T_est[:3, :3])), 1e3 * (T_est[:3, 3] - T_true[:3, 3]))


def _check_rig(out, truth):
    rig = load_rig(out)
    data = yaml.safe_load(out.read_text())
    for name, (lim_mm, lim_deg) in LIMITS.items():
        rc = rig.cameras[name]
        T = rc.T_link_cam if name == "wrist" else rc.T_world_cam
        assert (rc.mount == "panda_hand") == (name == "wrist")
        e_deg, e_mm = _errors(T, truth.T_parent_cam[name])
        assert np.linalg.norm(e_mm) < lim_mm and np.linalg.norm(e_deg) < lim_deg, (name, e_mm, e_deg)
        block = rc.calibration["handeye"]
        assert block["through"] == ("fk" if name == "wrist" else "board")
        std = block["std"]
        s_deg = np.array([std["rx_deg"], std["ry_deg"], std["rz_deg"]])
        s_mm = np.array([std["tx_mm"], std["ty_mm"], std["tz_mm"]])
        assert np.all(np.abs(e_deg) <= 3 * s_deg) and np.all(np.abs(e_mm) <= 3 * s_mm), (name, e_deg, s_deg, e_mm, s_mm)
        if name == "wrist":
            n_loo = len(block["leave_one_out"]["per_capture_px"])
            assert block["leave_one_out"]["rms_px"] < 1.0 and n_loo >= 9
            assert n_loo + len(block["captures_rejected"]) + len(block["images_without_target"]) == 12
        else:       # one fixed board: one view, however many images
            assert block["views"] == {**block["views"], "images": 12, "counted": 1}
            assert block["noise_model"]["sigma_px"] >= 0.05
        assert rc.calibration["covariance"]["names"][:6] == ["rx", "ry", "rz", "tx", "ty", "tz"]
    sess = data["calibration"]["session"]
    B = np.array(sess["T_world_board"])
    assert 1e3 * np.linalg.norm(B[:3, 3] - truth.T_world_board[:3, 3]) < 1.0
    assert set(sess["residuals_px"]) == set(LIMITS) and all(v["rms"] < 0.5 for v in sess["residuals_px"].values())
    assert {"left->wrist", "wrist->left", "right->wrist", "wrist->right"} <= set(sess["cross_camera"])
    return sess


def test_static_session(static_session, tmp_path, capsys):
    root, truth = static_session
    out = tmp_path / "rig.yaml"
    rc, stdout, err = run_cli(["calib", "rig", "--session", root, "--out", out, "--quiet"], capsys)
    assert rc == 0, err
    sess = _check_rig(out, truth)
    # the robot stands still at the images: no offset to estimate, 0 by default
    assert sess["time_offset_s"] == 0.0 and sess["time_offset_source"].startswith("static")
    assert "clock offset" in stdout and "wrote" in stdout


def test_streaming_session_estimates_the_offset(streaming_session, tmp_path, capsys):
    root, truth = streaming_session
    out = tmp_path / "rig.yaml"
    rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", out, "--quiet"], capsys)
    assert rc == 0, err
    sess = _check_rig(out, truth)
    off, std = sess["time_offset_s"], sess["time_offset_std_s"]
    assert sess["time_offset_source"] == "estimate"
    assert abs(off - 0.04) < 0.003 and abs(off - 0.04) <= 3 * std and std < 0.003
    # ignoring the offset while the arm moves puts the wrist camera off
    ignored = tmp_path / "ignored.yaml"
    rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", ignored, "--time-offset", "0", "--quiet"], capsys)
    assert rc == 0, err
    T = load_rig(ignored).cameras["wrist"].T_link_cam
    e_deg, e_mm = _errors(T, truth.T_parent_cam["wrist"])
    assert np.linalg.norm(e_mm) > 1.0 or np.linalg.norm(e_deg) > 0.1
    sess = yaml.safe_load(ignored.read_text())["calibration"]["session"]
    assert sess["time_offset_source"] == "given" and sess["time_offset_s"] == 0.0      # kept: the user decides
    # ... but not silently: checked against the session's motion, one warning line (even with --quiet)
    check = sess["time_offset_check"]
    assert check["consistent"] is False and check["given_s"] == 0.0
    assert abs(check["estimated_s"] - 0.04) < 0.003 and 0 < check["std_s"] < 0.003
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert len(warnings) == 1 and "--time-offset +0.00 ms given" in warnings[0] and "+39." in warnings[0], err


def test_a_right_given_offset_is_checked_and_a_still_robot_is_not(streaming_session, static_session, tmp_path,
                                                                   capsys):
    """The true offset given on the moving arm: checked, consistent, no warning. A given offset on a
    robot still at the images: nothing to check (no ``time_offset_check``)."""
    from calib.rig_calib import RigCalibConfig, calibrate_rig, detect_views
    from calib.session import load_session

    root, _ = streaming_session
    out = tmp_path / "rig.yaml"
    rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", out, "--time-offset", "0.04", "--quiet"], capsys)
    assert rc == 0, err
    assert "warning" not in err, err
    check = yaml.safe_load(out.read_text())["calibration"]["session"]["time_offset_check"]
    assert check["consistent"] is True and check["given_s"] == 0.04 and abs(check["estimated_s"] - 0.04) < 0.003
    # the still robot in the library (no leave-one-out: only the session block is read)
    session = load_session(static_session[0])
    views, _ = detect_views(session)
    sol = calibrate_rig(session, views, config=RigCalibConfig(time_offset=0.02, leave_one_out=False))
    assert sol.time_offset_source == "given" and sol.time_offset_s == 0.02
    assert "time_offset_check" not in sol.session


def test_a_clock_offset_far_from_zero_is_found_and_one_beyond_the_search_is_refused(tmp_path, capsys):
    """The closed forms start at the offset whose link motions match the board's in rotation angle
    (``rig_calib.start_offset``): at 0, a true 0.15 s on a moving arm read as a session that does not fit a
    wrist camera. An offset beyond the +-0.2 s searched is refused with --time-offset named, not
    returned at the bound."""
    for true_s, seed in ((0.15, 6), (0.28, 7)):
        root = tmp_path / f"s{seed}"
        write_rig_session(root, streaming=True, time_offset_s=true_s, n_captures=8, seed=seed, size=(320, 240))
        out = tmp_path / f"rig{seed}.yaml"
        rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", out, "--quiet"], capsys)
        if true_s < 0.2:
            assert rc == 0, err
            sess = yaml.safe_load(out.read_text())["calibration"]["session"]
            assert abs(sess["time_offset_s"] - true_s) < 0.003, sess["time_offset_s"]
            # given 110 ms off, the closed forms do not fit: the refusal says where the motion fits
            rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", tmp_path / "given.yaml", "--time-offset",
                                  "0.04", "--quiet"], capsys)
            line = assert_one_line_error(rc, err, "--time-offset +40 ms", "--time-offset estimate")
            best_ms = float(line.split("matches the board's best at ")[1].split(" ms")[0])
            assert abs(best_ms - 1e3 * true_s) < 10, line
        else:
            assert_one_line_error(rc, err, "--time-offset")
            assert not out.exists()


def _missing_folder(root):
    for p in (root / "fixed").iterdir():
        p.unlink()
    (root / "fixed").rmdir()
    return root / "fixed", "camera folder missing"


def _not_a_timestamp(root):
    first = sorted((root / "wrist").iterdir())[0]
    bad = first.with_name("capture_01.png")
    first.rename(bad)
    return bad, "not a timestamp"


@pytest.mark.parametrize("spoil", [_missing_folder, _not_a_timestamp])
def test_bad_session_exits_2_and_writes_nothing(tmp_path, capsys, spoil):
    root = write_session(tmp_path / "s")
    named, what = spoil(root)
    out = tmp_path / "rig.yaml"
    rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", out], capsys)
    assert_one_line_error(rc, err, named, what)
    assert not out.exists() and not list(tmp_path.glob(".rig.yaml*"))


def test_a_charuco_target_of_the_other_layout_is_refused_by_calib_rigs_detection(tmp_path):
    """calib rig's detection runs the target checks calib intrinsics / handeye run (TargetChecks):
    images of a legacy-layout ChArUco board with legacyPattern false are refused naming the key, not
    calibrated on the few images whose corners come out under wrong ids."""
    from dataclasses import replace

    from calib.render import RenderSettings
    from calib.rig_calib import detect_views
    from calib.session import Session, SessionImage
    from calib.synthetic import synthetic_intrinsics_session, write_session as write_images
    from calib.targets import Charuco
    from rigtools.errors import InputError
    from rigtools.camera import Camera
    from rigtools.rig import Rig, RigCamera

    # conftest's camera, written out: imported at run time, 'conftest' may be another folder's in a whole-suite run
    camera = Camera(640, 480, "opencv", [[600.0, 0, 320.5], [0, 602.0, 239.5], [0, 0, 1]], [-0.1, 0.05, 0.001, -0.0005, 0.0])
    legacy = Charuco(11, 8, 0.028, 0.018, "DICT_5X5_100", legacy=True)    # an even row count: the layouts differ
    shots = write_images(synthetic_intrinsics_session(legacy, camera, 6, seed=2,
                                                      settings=RenderSettings(supersample=2, noise_sigma=2.0)),
                         tmp_path / "wrist")
    rig = Rig({"wrist": RigCamera("wrist", camera, mount="panda_hand")})
    images = {"wrist": [SessionImage("wrist", p, float(k)) for k, p in enumerate(sorted(shots.glob("*.png")))]}
    session = Session(tmp_path, rig, replace(legacy, legacy=False), "fixed", ("wrist",), None, images, 0,
                      {"wrist": 0.0}, target_file=tmp_path / "target.yaml")
    with pytest.raises(InputError, match=r"target\.yaml, key 'legacyPattern': images show the legacy ChArUco "
                                         r"layout: set legacyPattern: true"):
        detect_views(session)
    views, _ = detect_views(replace(session, target=legacy))            # the right layout: every image a view
    assert len(views) == 6


def test_bad_options_one_line(tmp_path, capsys):
    root = write_session(tmp_path / "s")
    out = tmp_path / "rig.yaml"
    rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", out, "--time-offset", "soon"], capsys)
    assert_one_line_error(rc, err, "--time-offset", "soon")
    assert not out.exists()


def test_the_output_never_overwrites_or_lands_in_what_the_session_reads(tmp_path, capsys):
    """--out inside the session folder (its joints.csv, target, rig, an image folder) or on a rig the
    session.yaml names outside it (as session-from-bag writes) is refused before anything is read
    (before: the joint log or the target was replaced by the rig YAML, exit 0)."""
    import yaml

    root = write_session(tmp_path / "s")
    spec = yaml.safe_load((root / "session.yaml").read_text())
    outside = tmp_path / "shared_rig.yaml"
    outside.write_text((root / spec["rig"]).read_text())
    spec["rig"] = "../shared_rig.yaml"
    (root / "session.yaml").write_text(yaml.safe_dump(spec))
    before = {p: p.read_bytes() for p in [*root.rglob("*"), outside] if p.is_file()}
    cam = next(p for p in root.iterdir() if p.is_dir())
    for out in (root / "joints.csv", root / spec["target"], cam / "r.yaml", root / "new.yaml", outside):
        rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", out, "--quiet"], capsys)
        assert_one_line_error(rc, err, "choose another --out")
    assert {p: p.read_bytes() for p in [*root.rglob("*"), outside] if p.is_file()} == before


def test_help_has_an_example(capsys):
    rc, out, _ = run_cli(["calib", "rig", "--help"], capsys)
    assert rc == 0 and "anyview calib rig --session" in out


def test_board_on_the_hand_locates_fixed_cameras_through_fk(hand_session, tmp_path, capsys):
    """board: panda_hand (eye-to-hand): both fixed cameras through FK of the board's link, one graph."""
    root, truth = hand_session
    out = tmp_path / "rig.yaml"
    rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", out, "--quiet"], capsys)
    assert rc == 0, err
    rig = load_rig(out)
    sess = yaml.safe_load(out.read_text())["calibration"]["session"]
    assert sess["time_offset_source"].startswith("static") and "T_panda_hand_board" in sess
    for name in ("left", "right"):
        rc_ = rig.cameras[name]
        e_deg, e_mm = _errors(rc_.T_world_cam, truth.T_parent_cam[name])
        assert np.linalg.norm(e_mm) < 2.0 and np.linalg.norm(e_deg) < 0.1, (name, e_mm, e_deg)
        block = rc_.calibration["handeye"]
        assert block["through"] == "fk" and block["views"]["counted"] >= 6
        s_mm = np.array([block["std"][k] for k in ("tx_mm", "ty_mm", "tz_mm")])
        assert np.all(np.abs(e_mm) <= 3 * s_mm), (name, e_mm, s_mm)


def test_calibrate_intrinsics_of_a_wrist_camera_from_the_session(static_session, tmp_path, capsys):
    """The rig gives the wrist camera no intrinsics (no K, dist, size or model): --intrinsics calibrate
    calibrates them from its own views of the session (calib intrinsics' calibration: distortion
    selection, rejection, std), the graph then refines fx, fy, cx, cy: K and dist within 3 std of the
    truth, every pose within the bars of the runs given the true intrinsics. The fixed cameras see
    the fixed board from one pose: they keep the rig's intrinsics, held."""
    root, truth = static_session
    session = _without_intrinsics(root, tmp_path / "session", "wrist")
    given = yaml.safe_load((root / "rig.yaml").read_text())["cameras"]
    out = tmp_path / "rig.yaml"
    rc, stdout, err = run_cli(["calib", "rig", "--session", session, "--out", out, "--intrinsics", "calibrate",
                               "--quiet"], capsys)
    assert rc == 0, err
    _check_rig(out, truth)
    rig = load_rig(out)
    wrist = rig.cameras["wrist"]
    assert (wrist.camera.width, wrist.camera.height, wrist.camera.model) == (400, 300, "opencv")   # from the images
    intr = _check_intrinsics(wrist, given["wrist"]["K"], given["wrist"]["dist"])
    assert intr["model"] == "opencv" and intr["distortion_estimated"] == ["k1", "k2"]      # the true lens's terms
    assert len(intr["views_used"]) >= 9 and intr["rms_px"] < 0.2
    assert intr["images"] == str((session / "wrist").resolve())
    assert "calibrated from the session's images" in stdout
    for name in ("left", "right"):
        cam = rig.cameras[name]
        assert np.array_equal(cam.camera.K, given[name]["K"]) and "intrinsics" not in cam.calibration
        assert cam.calibration["handeye"]["intrinsics_source"].startswith("the rig's, kept (a fixed camera")
        assert "intrinsics_std" not in cam.calibration["handeye"]


def test_calibrate_intrinsics_of_fixed_cameras_with_the_board_on_the_hand(hand_session, tmp_path, capsys):
    """The board on the hand: each fixed camera sees it in many poses, so both are calibrated from the session
    (left given no intrinsics at all, ``left:`` alone; right's given ones recalibrated) and located through FK."""
    root, truth = hand_session
    import shutil

    session = tmp_path / "session"
    shutil.copytree(root, session)
    rig = yaml.safe_load((session / "rig.yaml").read_text())
    given = dict(rig["cameras"])
    rig["cameras"]["left"] = None
    (session / "rig.yaml").write_text(yaml.safe_dump(rig))
    out = tmp_path / "rig.yaml"
    rc, _, err = run_cli(["calib", "rig", "--session", session, "--out", out, "--intrinsics", "calibrate", "--quiet"],
                         capsys)
    assert rc == 0, err
    result = load_rig(out)
    for name in ("left", "right"):
        cam = result.cameras[name]
        _check_intrinsics(cam, given[name]["K"], given[name]["dist"])
        e_deg, e_mm = _errors(cam.T_world_cam, truth.T_parent_cam[name])
        std = cam.calibration["handeye"]["std"]
        s_deg = np.array([std[k] for k in ("rx_deg", "ry_deg", "rz_deg")])
        s_mm = np.array([std[k] for k in ("tx_mm", "ty_mm", "tz_mm")])
        assert np.linalg.norm(e_mm) < 2.0 and np.linalg.norm(e_deg) < 0.1, (name, e_mm, e_deg)
        assert np.all(np.abs(e_mm) <= 3 * s_mm) and np.all(np.abs(e_deg) <= 3 * s_deg), (name, e_mm, s_mm, e_deg, s_deg)


def test_missing_intrinsics_refused_in_one_line(static_session, tmp_path, capsys):
    """A camera without intrinsics: refused with keep and refine (the default too), naming the camera and the way
    out; with calibrate a fixed camera looking at the fixed board is refused (one pose of the board: no lens
    from it). Nothing written, before any image is decoded."""
    root, _ = static_session
    session = _without_intrinsics(root, tmp_path / "wrist", "wrist")
    out = tmp_path / "rig.yaml"
    for mode in ([], ["--intrinsics", "keep"], ["--intrinsics", "refine"]):
        rc, _, err = run_cli(["calib", "rig", "--session", session, "--out", out, *mode, "--quiet"], capsys)
        assert_one_line_error(rc, err, session / "rig.yaml",
                              "camera 'wrist' has no intrinsics: give them, or use --intrinsics calibrate")
    session = _without_intrinsics(root, tmp_path / "left", "left")
    rc, _, err = run_cli(["calib", "rig", "--session", session, "--out", out, "--intrinsics", "calibrate", "--quiet"],
                         capsys)
    assert_one_line_error(rc, err, session / "rig.yaml", "camera 'left' sees the fixed board from one pose only: its "
                          "intrinsics cannot be calibrated from this session; give them in the rig or calibrate it "
                          "first with anyview calib intrinsics")
    assert not out.exists()


def test_refine_intrinsics_recovers_a_wrong_focal_length(static_session, tmp_path, capsys):
    """The wrist camera's fx, fy 1 % wrong in the rig: --intrinsics keep misses by millimetres,
    --intrinsics refine recovers fx within 3 std and the pose within the bar."""
    import shutil

    root, truth = static_session
    copy = tmp_path / "session"
    shutil.copytree(root, copy)
    rig = yaml.safe_load((copy / "rig.yaml").read_text())
    fx_true = rig["cameras"]["wrist"]["K"][0][0]
    rig["cameras"]["wrist"]["K"][0][0] *= 1.01
    rig["cameras"]["wrist"]["K"][1][1] *= 1.01
    (copy / "rig.yaml").write_text(yaml.safe_dump(rig))
    errs = {}
    for mode in ("keep", "refine"):
        out = tmp_path / f"{mode}.yaml"
        rc, _, err = run_cli(["calib", "rig", "--session", copy, "--out", out, "--intrinsics", mode, "--quiet"], capsys)
        assert rc == 0, err
        cam = load_rig(out).cameras["wrist"]
        errs[mode] = np.linalg.norm(_errors(cam.T_link_cam, truth.T_parent_cam["wrist"])[1])
        if mode == "refine":
            std = cam.calibration["handeye"]["intrinsics_std"]
            assert abs(cam.camera.fx - fx_true) <= 3 * std["fx"] and std["fx"] < 0.01 * fx_true
    assert errs["refine"] < 0.5 < errs["keep"], errs


def _session_to_bag(root: Path, bag: Path) -> dict[str, str]:
    """The session's images (raw rgb8, header stamp = the file's time) and joints.csv as a ROS 1 bag
    written by rosbags itself. Returns topic -> camera."""
    import csv
    from decimal import Decimal

    import cv2
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]

    def header(text: str, frame: str):
        ns = int(Decimal(text) * 10**9)
        return ns, Header(seq=0, stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    messages, topics = [], {}
    with open(root / "joints.csv", newline="") as f:
        for row in csv.DictReader(f):
            ns, h = header(row["t"], "base")
            names = [k for k in row if k != "t"]
            msg = T["sensor_msgs/msg/JointState"](header=h, name=names, position=np.array([float(row[k]) for k in names]),
                                                  velocity=np.zeros(0), effort=np.zeros(0))
            messages.append((ns, "/joint_states", "sensor_msgs/msg/JointState", msg))
    for cam in ("wrist", "left", "right"):
        topics[f"/{cam}/image_raw"] = cam
        for png in sorted((root / cam).glob("*.png")):
            ns, h = header(png.stem, cam)
            rgb = cv2.cvtColor(cv2.imread(str(png), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
            data = np.ascontiguousarray(rgb).reshape(-1)
            msg = T["sensor_msgs/msg/Image"](header=h, height=rgb.shape[0], width=rgb.shape[1], encoding="rgb8",
                                             is_bigendian=0, step=3 * rgb.shape[1], data=data)
            messages.append((ns, f"/{cam}/image_raw", "sensor_msgs/msg/Image", msg))
    messages.sort(key=lambda m: m[0])
    with Writer(bag) as w:
        conns = {}
        for ns, topic, typ, msg in messages:
            if topic not in conns:
                conns[topic] = w.add_connection(topic, typ, typestore=store)
            w.write(conns[topic], ns, store.serialize_ros1(msg, typ))
    return topics


def test_a_bag_calibrates_as_its_session_does(streaming_session, tmp_path, capsys):
    root, truth = streaming_session
    bag = _session_to_bag(Path(root), tmp_path / "capture.bag")
    images = [f"{topic}={cam}" for topic, cam in bag.items()]
    before = sorted(p.name for p in tmp_path.iterdir())
    out = tmp_path / "rig_from_bag.yaml"
    rc, _, err = run_cli(["calib", "rig", "--bag", tmp_path / "capture.bag", "--images", *images, "--joints",
                          "/joint_states", "--rig", Path(root) / "rig.yaml", "--target", Path(root) / "target.yaml",
                          "--board", "fixed", "--out", out, "--quiet"], capsys)
    assert rc == 0, err
    sess = _check_rig(out, truth)
    assert sess["time_offset_source"] == "estimate" and abs(sess["time_offset_s"] - 0.04) < 0.003
    # the temporary session folder is gone; only the rig (and its report, if any) was added
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".bag-session.")]
    assert set(before) <= {p.name for p in tmp_path.iterdir()}
    # the bag, the rig and the target given are never the output (before: the bag became a rig YAML)
    size = (tmp_path / "capture.bag").stat().st_size
    for given in (tmp_path / "capture.bag", Path(root) / "rig.yaml"):
        rc, _, err = run_cli(["calib", "rig", "--bag", tmp_path / "capture.bag", "--images", *images, "--joints",
                              "/joint_states", "--rig", Path(root) / "rig.yaml", "--target",
                              Path(root) / "target.yaml", "--board", "fixed", "--out", given, "--quiet"], capsys)
        assert_one_line_error(rc, err, "choose another --out")
    assert (tmp_path / "capture.bag").stat().st_size == size
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".bag-session.")]


def test_a_bag_session_refused_after_staging_names_the_bag_and_topic(streaming_session, tmp_path, capsys):
    """A refusal of the session made from a bag names the bag and the image topic, not the temporary
    session folder (gone when the user reads the line)."""
    root, _ = streaming_session
    bag = _session_to_bag(Path(root), tmp_path / "capture.bag")
    images = [f"{topic}={cam}" for topic, cam in bag.items()]
    target = yaml.safe_load((Path(root) / "target.yaml").read_text())
    (tmp_path / "target.yaml").write_text(yaml.safe_dump({**target, "targetCols": target["targetCols"] + 4}))
    rc, _, err = run_cli(["calib", "rig", "--bag", tmp_path / "capture.bag", "--images", *images, "--joints",
                          "/joint_states", "--rig", Path(root) / "rig.yaml", "--target", tmp_path / "target.yaml",
                          "--board", "fixed", "--out", tmp_path / "rig.yaml", "--quiet"], capsys)
    wrist_topic = next(t for t, cam in bag.items() if cam == "wrist")
    assert_one_line_error(rc, err, f"{tmp_path / 'capture.bag'}: images of topic {wrist_topic}", "camera 'wrist'",
                          "found in none of its images")
    assert ".bag-session." not in err
    assert not (tmp_path / "rig.yaml").exists()


def test_bag_and_session_together_or_neither_is_one_line(tmp_path, capsys):
    rc, _, err = run_cli(["calib", "rig", "--out", tmp_path / "r.yaml"], capsys)
    assert_one_line_error(rc, err, "--session", "--bag")
    rc, _, err = run_cli(["calib", "rig", "--bag", tmp_path / "x.bag", "--out", tmp_path / "r.yaml"], capsys)
    assert_one_line_error(rc, err, "--images", "--rig")


def test_images_named_by_frame_index_are_named_in_the_refusal(static_session, tmp_path, capsys):
    """Images named 000000.png, 000001.png, ... with a joint log in relative times parse as captures at
    0 s, 1 s, ...: the session does not fit, and the refusal says the names look like frame indices."""
    import shutil
    from decimal import Decimal

    root = tmp_path / "session"
    shutil.copytree(static_session[0], root, ignore=shutil.ignore_patterns("left", "right"))
    spec = yaml.safe_load((root / "session.yaml").read_text())
    (root / "session.yaml").write_text(yaml.safe_dump({**spec, "cameras": ["wrist"]}))
    for k, png in enumerate(sorted((root / "wrist").iterdir(), key=lambda p: Decimal(p.stem))):
        png.rename(png.with_name(f"{k:06d}.png"))
    head, *rows = (root / "joints.csv").read_text().splitlines()
    t0 = Decimal(rows[0].split(",", 1)[0])
    (root / "joints.csv").write_text("\n".join([head] + [f"{Decimal(t) - t0},{q}" for t, q in
                                                         (r.split(",", 1) for r in rows)]) + "\n")
    rc, _, err = run_cli(["calib", "rig", "--session", root, "--out", tmp_path / "rig.yaml", "--quiet"], capsys)
    assert_one_line_error(rc, err, "does not fit a wrist camera", "look like frame indices",
                          "000000.png to 000011.png")
    assert not (tmp_path / "rig.yaml").exists()
