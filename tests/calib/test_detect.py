import numpy as np
import pytest

from calib.detect import Detection, NotFound, detect
from calib.render import RenderSettings, look_at_board, project_points, render_target
from calib.targets import Charuco

from conftest import REALISTIC, TARGETS, TRUE_OPENCV

POSES = [dict(yaw_deg=20, pitch_deg=-15, roll_deg=5, distance_m=0.45),
         dict(yaw_deg=-30, pitch_deg=10, roll_deg=-20, distance_m=0.5),
         dict(yaw_deg=5, pitch_deg=35, roll_deg=170, distance_m=0.42),
         dict(yaw_deg=0, pitch_deg=-40, roll_deg=90, distance_m=0.5)]


@pytest.mark.parametrize("kind", sorted(TARGETS))
def test_corners_match_ground_truth(kind):
    """Detections against exact projections (never against the detector's own output)."""
    target = TARGETS[kind]
    rng = np.random.default_rng(0)
    for pose in POSES:
        T = look_at_board(target, **pose)
        det = detect(target, render_target(target, TRUE_OPENCV, T, settings=REALISTIC, rng=rng))
        assert isinstance(det, Detection), det
        err = np.linalg.norm(det.uv - project_points(target, TRUE_OPENCV, T)[det.ids], axis=1)
        assert np.median(err) < 0.2 and err.max() < 0.7, (kind, pose, np.median(err), err.max())
        assert np.abs((det.uv - project_points(target, TRUE_OPENCV, T)[det.ids]).mean(0)).max() < 0.05  # unbiased


def test_checkerboard_order_is_canonical_when_board_is_turned():
    target = TARGETS["checkerboard"]
    assert not target.symmetric
    for roll in (0, 90, 180, 270):
        T = look_at_board(target, distance_m=0.45, roll_deg=roll, yaw_deg=10)
        det = detect(target, render_target(target, TRUE_OPENCV, T, settings=RenderSettings(noise_sigma=0)))
        assert det.orientation_known
        assert np.abs(det.uv - project_points(target, TRUE_OPENCV, T)[det.ids]).max() < 0.5


def test_partial_aprilgrid_and_charuco():
    for kind in ("aprilgrid", "charuco"):
        target = TARGETS[kind]
        T = look_at_board(target, distance_m=0.35, offset_m=(0.12, 0.05))
        truth = project_points(target, TRUE_OPENCV, T)
        det = detect(target, render_target(target, TRUE_OPENCV, T, settings=RenderSettings(noise_sigma=0)))
        assert isinstance(det, Detection)
        assert len(det) < target.n_points                      # part of the board is outside
        assert np.all(np.isfinite(truth[det.ids]))
        assert np.abs(det.uv - truth[det.ids]).max() < 0.6


def test_legacy_pattern_mismatch_is_reported():
    new = Charuco(6, 6, 0.03, 0.022, "DICT_4X4_50", legacy=False)
    old = Charuco(6, 6, 0.03, 0.022, "DICT_4X4_50", legacy=True)
    T = look_at_board(old, distance_m=0.4)
    img = render_target(old, TRUE_OPENCV, T, settings=RenderSettings(noise_sigma=0))
    assert isinstance(detect(old, img), Detection)
    miss = detect(new, img)
    assert isinstance(miss, NotFound) and "legacyPattern" in miss.reason
    assert miss.markers > 0                     # what calib.pipeline's layout check counts


def test_a_charuco_miss_without_markers_counts_none():
    miss = detect(TARGETS["charuco"], np.full((480, 640), 128, np.uint8))
    assert isinstance(miss, NotFound) and miss.markers == 0


def test_nothing_found_gives_a_reason():
    blank = np.full((480, 640), 128, np.uint8)
    for target in TARGETS.values():
        out = detect(target, blank)
        assert isinstance(out, NotFound) and out.reason


def test_checkerboard_on_a_dark_sheet_falls_back_to_sb():
    """No white border around the squares (the outer black squares merge with a dark sheet): the
    classic detector fails, the sector-based one finds the board, and after cornerSubPix its
    corners are as accurate as the classic detector's on a bordered board."""
    target = TARGETS["checkerboard"]
    dark = RenderSettings(supersample=2, blur_sigma_px=0.8, noise_sigma=3.0, margin=0.0, background=0.08)
    rng = np.random.default_rng(3)
    for pose in POSES[:3]:
        T = look_at_board(target, **pose)
        det = detect(target, render_target(target, TRUE_OPENCV, T, settings=dark, rng=rng))
        assert isinstance(det, Detection), det
        assert det.method.startswith("sb")
        err = np.linalg.norm(det.uv - project_points(target, TRUE_OPENCV, T)[det.ids], axis=1)
        assert np.median(err) < 0.2 and err.max() < 0.7, (pose, np.median(err), err.max())


def test_checkerboard_miss_names_every_method_tried():
    target = TARGETS["checkerboard"]
    out = detect(target, np.full((480, 640), 128, np.uint8))
    assert isinstance(out, NotFound)
    for method in ("classic", "classic-filter-quads", "sb", "sb-exhaustive"):
        assert method in out.reason
    assert "low contrast" in out.reason
