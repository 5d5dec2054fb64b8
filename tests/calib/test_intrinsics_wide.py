"""Wide lenses (110-120 degrees horizontal field of view): OpenCV's rational and thin-prism terms
in the distortion selection, on exact projections of full-image sessions (synthetic ground truth)."""

import numpy as np
import pytest

from calib.intrinsics import (CANDIDATES, IntrinsicsConfig, View, calibrate_intrinsics, projection_difference,
                              projection_uncertainty)
from calib.render import project_points
from calib.synthetic import WIDE_LENSES, sample_board_poses
from calib.targets import Charuco
from rigtools.rig import Rig, RigCamera, load_rig, save_rig

BOARD = Charuco(11, 8, 0.04, 0.03, "DICT_5X5_100")
RATIONAL, THIN_PRISM = CANDIDATES["opencv"][-2], CANDIDATES["opencv"][-1]


def wide_views(camera, *, n=14, seed=0, noise_px=0.15):
    """Board corners of ``n`` poses spread over the whole image (up to its corners), seen exactly
    through ``camera`` plus Gaussian pixel noise; a view keeps the corners the lens images."""
    rng = np.random.default_rng(seed)
    poses = sample_board_poses(BOARD, camera, n, rng, fill=(0.3, 0.6), centre_box=(0.03, 0.97), face="ray",
                               max_tilt_deg=40)
    views = []
    for k, T in enumerate(poses):
        uv = project_points(BOARD, camera, T)
        ok = np.all(np.isfinite(uv), axis=1)
        views.append(View(f"{k:02d}", np.nonzero(ok)[0], BOARD.object_points()[ok],
                          uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2))))
    return views


def whole_image_p95(camera, truth):
    d = projection_difference(camera, truth, grid=(32, 24))
    return float(np.percentile(d[np.isfinite(d)], 95))


def test_rational_lens_selects_the_rational_terms_and_writes_eight():
    truth = WIDE_LENSES["equidistant_110deg"]
    views = wide_views(truth)
    corners = np.concatenate([v.uv for v in views])
    assert corners[:, 0].min() < 40 and corners[:, 0].max() > 600 and corners[:, 1].min() < 40 \
        and corners[:, 1].max() > 440                                     # full-image coverage
    res = calibrate_intrinsics(views, width=640, height=480, config=IntrinsicsConfig(diagnostics=False))
    assert res.distortion_terms == RATIONAL, res.selection
    assert len(res.camera.dist) == 8                                      # OpenCV's rational vector
    rows = {len(r["distortion"]): r for r in res.selection}
    assert rows[5]["heldout_rms_px"] > 3 * rows[8]["heldout_rms_px"]      # five terms cannot fit this lens
    assert whole_image_p95(res.camera, truth) < 0.5
    assert abs(res.camera.fx - truth.fx) < 4 * res.std["fx"] + 0.05
    # the covariance spans the longer vector, by OpenCV's indices, and the uncertainty map uses it
    assert res.param_names == ["fx", "fy", "cx", "cy"] + [f"dist{i}" for i in range(8)]
    assert res.covariance.shape == (12, 12) and np.all(np.isfinite(res.covariance))
    u = projection_uncertainty(res.camera, res.distortion_terms, res.covariance, grid=(8, 6))
    assert np.all(np.isfinite(u)) and np.median(u) < 0.5


def test_thin_prism_lens_selects_twelve_terms(tmp_path):
    truth = WIDE_LENSES["equisolid_120deg"]
    res = calibrate_intrinsics(wide_views(truth, n=24, seed=1), width=640, height=480,
                               config=IntrinsicsConfig(diagnostics=False))
    assert res.distortion_terms == THIN_PRISM, res.selection
    assert whole_image_p95(res.camera, truth) < 0.3
    # the rig file holds OpenCV's 12-coefficient vector exactly, and reads back the same camera
    save_rig(Rig(cameras={"wide": RigCamera("wide", res.camera)}), tmp_path / "rig.yaml")
    back = load_rig(tmp_path / "rig.yaml").cameras["wide"].camera
    assert len(back.dist) == 12 and np.array_equal(back.dist, res.camera.dist)


@pytest.mark.parametrize("terms", [RATIONAL, THIN_PRISM])
def test_fixed_rational_terms_recover_the_truth_without_noise(terms):
    """Exact corners, terms given: the joint refinement (OpenCV's analytic Jacobians of the
    rational and thin-prism coefficients) reaches the true lens."""
    truth = WIDE_LENSES["equisolid_120deg"] if terms == THIN_PRISM else WIDE_LENSES["equidistant_110deg"]
    res = calibrate_intrinsics(wide_views(truth, n=8, noise_px=0.0), width=640, height=480,
                               config=IntrinsicsConfig(distortion=terms, diagnostics=False))
    assert whole_image_p95(res.camera, truth) < 1e-3
    assert abs(res.camera.fx - truth.fx) < 1e-3 and abs(res.camera.cy - truth.cy) < 1e-3


def test_recalibrated_intrinsics_replace_every_old_distortion_variance():
    """A rig camera calibrated with 8 terms, recalibrated with 5: its covariance keeps the pose
    block but no dist5..dist7 (they would name coefficients the camera no longer has)."""
    from calib.commands import _merge_covariance
    old_names = ["rx", "ry", "rz", "tx", "ty", "tz", "fx", "fy", "cx", "cy"] + [f"dist{i}" for i in range(8)]
    old = {"names": old_names, "matrix": np.diag(np.arange(1.0, len(old_names) + 1)).tolist()}
    new_names = ["fx", "fy", "cx", "cy", "dist0", "dist1"]
    merged = _merge_covariance(old, new_names, 0.5 * np.eye(6), replaces_dist=True)
    assert merged["names"] == new_names + ["rx", "ry", "rz", "tx", "ty", "tz"]
    M = np.asarray(merged["matrix"])
    assert np.allclose(np.diag(M), [0.5] * 6 + [1, 2, 3, 4, 5, 6])
    # a pose recalibration keeps every intrinsic entry, distortion included
    kept = _merge_covariance(old, ["rx", "ry", "rz", "tx", "ty", "tz"], np.eye(6))
    assert kept["names"][6:] == old_names[6:]
