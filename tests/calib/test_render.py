"""Renders through wide lenses (OpenCV's 8- and 12-coefficient models, 110-120 degrees across):
every pixel has a ray, and detected corners land on the exact projections."""

import numpy as np
import pytest

from calib.detect import Detection, detect
from calib.render import RenderSettings, project_points, render_target
from calib.synthetic import WIDE_LENSES, sample_board_poses
from calib.targets import Charuco, Checkerboard
from rigtools.camera import Camera

SETTINGS = RenderSettings(supersample=2, blur_sigma_px=0.6, noise_sigma=1.0)


@pytest.mark.parametrize("lens, target", [
    ("equidistant_110deg", Checkerboard(7, 5, 0.05, 0.05)),
    ("equisolid_120deg", Charuco(9, 7, 0.05, 0.037, "DICT_5X5_100")),
])
def test_wide_lens_render_matches_exact_corners(lens, target):
    camera = WIDE_LENSES[lens]
    assert len(camera.dist) in (8, 12)
    # every sample the renderer takes has a ray (none beyond the model's fold-over), the corner
    # pixels' outermost samples included, and the field of view is wider than 90 degrees
    o = 0.5 / SETTINGS.supersample - 0.5                       # the first sample's offset in a pixel
    W, H = camera.width - 1 - o, camera.height - 1 - o
    corners = camera.unproject(np.array([[o, o], [W, o], [o, H], [W, H]]))
    edge = camera.unproject(np.array([[-0.5, camera.cy], [camera.width - 0.5, camera.cy]]))
    assert np.all(np.isfinite(corners)) and np.all(np.isfinite(edge))
    assert np.degrees(np.arccos(edge[0] @ edge[1])) > 105
    rng = np.random.default_rng(3)
    poses = sample_board_poses(target, camera, 3, rng, fill=(0.45, 0.6), centre_box=(0.15, 0.85), face="ray",
                               max_tilt_deg=30)
    far = 0.0
    for T in poses:
        det = detect(target, render_target(target, camera, T, settings=SETTINGS, rng=rng))
        assert isinstance(det, Detection), det
        truth = project_points(target, camera, T)[det.ids]
        err = np.linalg.norm(det.uv - truth, axis=1)
        assert np.median(err) < 0.2 and err.max() < 0.8, (np.median(err), err.max())
        far = max(far, float(np.max(np.hypot(truth[:, 0] - camera.cx, truth[:, 1] - camera.cy))))
    assert far > 200          # corners far out in the distorted field, not only near the centre


def test_points_beyond_the_fold_over_are_not_imaged():
    """A polynomial lens folds over past some angle: a point out there projects into the image
    through the formula, but no pixel's ray reaches it, so it is not imaged (NaN)."""
    # r_d = r (1 - 0.4 r^2 + 0.02 r^4) peaks at r = 0.95; r = 1.5 comes back to r_d = 0.33
    folding = Camera(640, 480, "opencv", [[300.0, 0, 319.5], [0, 300.0, 239.5], [0, 0, 1]], [-0.4, 0.02, 0, 0, 0])
    board = Checkerboard(3, 2, 0.05, 0.05)
    far, near = np.eye(4), np.eye(4)
    far[:3, 3] = [1.45, -0.025, 1.0]
    near[:3, 3] = [-0.05, -0.025, 1.0]
    uv_formula = folding.project(np.array([[1.5, 0.0, 1.0]]))[0]
    assert 0 <= uv_formula[0] <= 639                                   # the formula puts it in the image
    assert np.isnan(project_points(board, folding, far)).all()
    assert np.isfinite(project_points(board, folding, near)).all()
