import shutil
from dataclasses import replace

import cv2
import numpy as np
import pytest
import yaml

from calib.render import RenderSettings
from calib.synthetic import synthetic_intrinsics_session, write_session
from calib.targets import Charuco, target_to_dict
from rigtools.cli import main
from rigtools.rig import load_rig

from conftest import TARGETS, TRUE_OPENCV

APRIL = TARGETS["aprilgrid"]


@pytest.fixture(scope="module")
def shots(tmp_path_factory):
    folder = tmp_path_factory.mktemp("shots")
    write_session(synthetic_intrinsics_session(APRIL, TRUE_OPENCV, 10, seed=4,
                                               settings=RenderSettings(supersample=2, noise_sigma=2.0)), folder)
    (folder / "notes.txt").write_text("not an image, ignored")
    return folder


@pytest.fixture()
def target_file(tmp_path):
    p = tmp_path / "april.yaml"
    p.write_text(yaml.safe_dump(target_to_dict(APRIL)))
    return p


def run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    return code, [l for l in err if not l.startswith(("detecting", "calibrating"))]


def test_calibrates_into_a_rig_and_keeps_the_pose(shots, target_file, tmp_path, capsys):
    """The camera's pose is kept and its K replaced, even a K of another resolution (principal point
    outside the image: refused by every other reader of the rig, but it is what this run replaces)."""
    out = tmp_path / "rig.yaml"
    data = yaml.safe_load(open("examples/franka_rig.yaml").read())
    data["cameras"]["fixed"]["K"] = [[1200.0, 0.0, 641.0], [0.0, 1204.0, 479.0], [0.0, 0.0, 1.0]]    # 1280x960's
    given = tmp_path / "stale.yaml"
    given.write_text(yaml.safe_dump(data))
    before = given.read_bytes()
    code, err = run(["rig", "rays", "--rig", str(given), "--camera", "fixed", "--out", str(tmp_path / "r.npy")],
                    capsys)
    assert code == 2 and "a K for another resolution" in err[0], err
    code, err = run(["calib", "intrinsics", "--target", str(target_file), "--images", str(shots), "--camera", "fixed",
                     "--rig", str(given), "--out", str(out), "--quiet"], capsys)
    assert code == 0, err
    assert given.read_bytes() == before
    rig = load_rig(out)
    cam = rig.cameras["fixed"]
    assert abs(cam.camera.fx / 600 - 1) < 2e-3 and abs(cam.camera.cx - 320.5) < 1.0
    assert np.array_equal(cam.T_world_cam, load_rig("examples/franka_rig.yaml").cameras["fixed"].T_world_cam)
    assert load_rig(out, replacing=None).cameras["fixed"].camera.principal_point_problem() is None
    block = cam.calibration["intrinsics"]
    for key in ("rms_px", "per_view_rms_px", "std", "views_used", "views_rejected", "coverage_fraction",
                "cross_validation_diff_px", "images_without_target", "detection_methods", "warnings",
                "poorly_constrained_regions"):
        assert key in block
    assert set(block["detection_methods"].values()) == {"aprilgrid"} and len(block["detection_methods"]) == 10
    # issue 22: the whole-procedure jackknife beside the model's std, and which one is reported
    wp = block["whole_procedure_jackknife"]
    assert wp["folds"] == 10 and set(wp["std"]) == {"fx", "fy", "cx", "cy"} and block["std_source"].startswith("model")
    assert all(block["std"][k] >= wp["model_std"][k] * (1 - 1e-9) for k in wp["std"])
    assert cam.calibration["covariance"]["names"][:4] == ["fx", "fy", "cx", "cy"]
    report = tmp_path / "rig_fixed_intrinsics_report"
    assert (report / "index.html").is_file() and (report / "uncertainty.png").is_file()
    # a new camera without a rig: intrinsics only, no pose
    out2 = tmp_path / "only.yaml"
    code, _ = run(["calib", "intrinsics", "--target", str(target_file), "--images", str(shots), "--camera", "side",
                   "--out", str(out2), "--model", "pinhole", "--quiet"], capsys)
    assert code == 0 and not load_rig(out2).cameras["side"].has_pose


def bad(tmp_path, shots, what):
    folder = tmp_path / "imgs"
    if what == "empty":
        folder.mkdir()
    elif what == "unreadable":
        shutil.copytree(shots, folder)
        (folder / "0003.png").write_bytes(b"not a png")
    elif what == "never_found":
        folder.mkdir()
        for k in range(4):
            cv2.imwrite(str(folder / f"{k}.png"), np.full((480, 640), 120, np.uint8))
    elif what == "too_few":
        folder.mkdir()
        for name in sorted(p.name for p in shots.glob("*.png"))[:2]:
            shutil.copy(shots / name, folder / name)
    elif what == "sizes":
        shutil.copytree(shots, folder)
        cv2.imwrite(str(folder / "0009.png"), np.zeros((240, 320), np.uint8))
    return folder


@pytest.mark.parametrize("what, words", [
    ("empty", "no images"), ("unreadable", "0003.png: cannot read the image"),
    ("never_found", "found in none of the 4 images"), ("too_few", "needs at least 3"),
    ("sizes", "0009.png: image is 320x240"),
])
def test_bad_image_folders(shots, target_file, tmp_path, capsys, what, words):
    folder = bad(tmp_path, shots, what)
    out = tmp_path / "out" / "rig.yaml"
    out.parent.mkdir()
    code, err = run(["calib", "intrinsics", "--target", str(target_file), "--images", str(folder), "--camera", "c",
                     "--out", str(out), "--quiet"], capsys)
    assert code == 2 and len(err) == 1 and words in err[0], err
    assert list(out.parent.iterdir()) == []


def test_wrong_target_file(shots, tmp_path, capsys):
    t = tmp_path / "t.yaml"
    t.write_text("target_type: aprilgrid\ntagCols: 6\ntagRows: 5\ntagSize: 0.03\n")
    code, err = run(["calib", "intrinsics", "--target", str(t), "--images", str(shots), "--camera", "c",
                     "--out", str(tmp_path / "r.yaml"), "--quiet"], capsys)
    assert code == 2 and len(err) == 1 and "t.yaml" in err[0] and "tagSpacing" in err[0]
    assert not (tmp_path / "r.yaml").exists()


def test_whole_procedure_folds_below_three_is_one_line(shots, target_file, tmp_path, capsys):
    code, err = run(["calib", "intrinsics", "--target", str(target_file), "--images", str(shots), "--camera", "c",
                     "--out", str(tmp_path / "r.yaml"), "--quiet", "--whole-procedure-folds", "-1"], capsys)
    assert code == 2 and len(err) == 1 and "--whole-procedure-folds -1" in err[0] and "at least 3" in err[0]
    assert not (tmp_path / "r.yaml").exists()


def test_refuses_to_overwrite_the_input_rig(shots, target_file, tmp_path, capsys):
    rig = tmp_path / "rig.yaml"
    shutil.copy("examples/franka_rig.yaml", rig)
    before = rig.read_bytes()
    code, err = run(["calib", "intrinsics", "--target", str(target_file), "--images", str(shots), "--camera", "fixed",
                     "--rig", str(rig), "--out", str(rig), "--quiet"], capsys)
    assert code == 2 and "overwrite" in err[0] and rig.read_bytes() == before


def test_the_report_never_lands_in_the_image_folder_itself_and_the_camera_name_is_one_folder_name(
        shots, target_file, tmp_path, capsys):
    """A report's PNGs written into the image folder would be read as calibration images next time (a
    subfolder is not read); the camera's name names the report folder, so '../x' is refused."""
    before = sorted(p.name for p in shots.iterdir())
    code, err = run(["calib", "intrinsics", "--target", str(target_file), "--images", str(shots), "--camera", "fixed",
                     "--out", str(tmp_path / "rig.yaml"), "--report", str(shots), "--quiet"], capsys)
    assert code == 2 and "into the image folder" in err[0], err
    code, err = run(["calib", "intrinsics", "--target", str(target_file), "--images", str(shots), "--camera", "../x",
                     "--out", str(tmp_path / "rig.yaml"), "--quiet"], capsys)
    assert code == 2 and "one folder name" in err[0], err
    assert sorted(p.name for p in shots.iterdir()) == before and not (tmp_path / "rig.yaml").exists()


def test_a_checkerboard_target_one_column_short_is_refused(tmp_path, capsys):
    """OpenCV's 9x6 sample board with a target file saying 8x6: a detector finds the 8x6 part of it in every
    image (a sub-board whose origin can move by a square), so the size is checked on the first images where
    it was found: exit 2, one line naming both sizes; the right target is not flagged."""
    data = "tests/data/realdata/opencv_left"
    t = yaml.safe_load(open(f"{data}/target.yaml"))
    (tmp_path / "t8.yaml").write_text(yaml.safe_dump({**t, "targetCols": 8}))
    code, err = run(["calib", "intrinsics", "--target", str(tmp_path / "t8.yaml"), "--images", f"{data}/images",
                     "--camera", "cam", "--out", str(tmp_path / "i.yaml"), "--whole-procedure-folds", "0", "--quiet"],
                    capsys)
    assert code == 2 and len(err) == 1, err
    assert "of 9x6 inner corners where the target says 8x6" in err[0] and "targetCols" in err[0]
    assert not (tmp_path / "i.yaml").exists()
    from calib.detect import detect, larger_checkerboard
    from calib.targets import load_target
    right = load_target(f"{data}/target.yaml")
    gray = cv2.imread(f"{data}/images/left01.jpg", cv2.IMREAD_GRAYSCALE)
    assert larger_checkerboard(right, gray, method=detect(right, gray).method) is None


# a board with an even number of rows: OpenCV's legacy (< 4.6) layout and today's differ
CHARUCO_LEGACY = Charuco(11, 8, 0.028, 0.018, "DICT_5X5_100", legacy=True)


@pytest.fixture(scope="module")
def charuco_shots(tmp_path_factory):
    """Images of the same board printed in each layout: {legacy: folder}."""
    return {legacy: write_session(synthetic_intrinsics_session(
        replace(CHARUCO_LEGACY, legacy=legacy), TRUE_OPENCV, 8, seed=2,
        settings=RenderSettings(supersample=2, noise_sigma=2.0)), tmp_path_factory.mktemp(f"legacy_{legacy}"))
        for legacy in (True, False)}


@pytest.mark.parametrize("printed, given", [(True, None), (True, False), (False, True)])
def test_a_charuco_target_of_the_other_layout_is_refused(charuco_shots, tmp_path, capsys, printed, given):
    """A legacy board with legacyPattern missing or false (or the reverse): its markers are found, its
    corners mostly not, and in some poses under wrong ids; the other layout finds them all, so exit 2 with one
    line naming the target file, the key and the value that fits, and nothing written."""
    data = target_to_dict(replace(CHARUCO_LEGACY, legacy=bool(given)))
    if given is None:
        del data["legacyPattern"]
    (tmp_path / "t.yaml").write_text(yaml.safe_dump(data))
    code, err = run(["calib", "intrinsics", "--target", str(tmp_path / "t.yaml"), "--images",
                     str(charuco_shots[printed]), "--camera", "c", "--out", str(tmp_path / "r.yaml"), "--quiet"], capsys)
    assert code == 2 and len(err) == 1, err
    layout = "legacy" if printed else "OpenCV >= 4.6"
    assert "t.yaml" in err[0] and "key 'legacyPattern'" in err[0]
    assert f"images show the {layout} ChArUco layout: set legacyPattern: {str(printed).lower()}" in err[0], err
    assert not (tmp_path / "r.yaml").exists()


@pytest.mark.parametrize("printed", [True, False])
def test_a_charuco_target_of_the_right_layout_is_not_refused(charuco_shots, printed):
    from calib.pipeline import detect_images, list_images
    found, missing, _ = detect_images(replace(CHARUCO_LEGACY, legacy=printed), list_images(charuco_shots[printed]),
                                      progress=False, target_file="t.yaml")
    assert len(found) == 8 and not missing
