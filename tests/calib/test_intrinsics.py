import numpy as np
import pytest

from calib.detect import Detection, detect
from calib.intrinsics import (IntrinsicsConfig, View, calibrate_intrinsics, projection_difference,
                              views_from_detections)
from calib.render import RenderSettings, project_points, render_target
from calib.synthetic import sample_board_poses
from rigtools.camera import Camera

from conftest import TARGETS, TRUE_OPENCV


def views_of(kind, session):
    target = TARGETS[kind]
    dets = {v.name: detect(target, v.image) for v in session}
    return views_from_detections({k: d for k, d in dets.items() if isinstance(d, Detection)}, target.object_points())


def check_accuracy(res, truth):
    c = res.camera
    assert abs(c.fx / truth.fx - 1) < 1e-3 and abs(c.fy / truth.fy - 1) < 1e-3, c
    assert abs(c.cx - truth.cx) < 0.5 and abs(c.cy - truth.cy) < 0.5, c
    # and the reported uncertainty covers the error
    for name, true in zip(("fx", "fy", "cx", "cy"), (truth.fx, truth.fy, truth.cx, truth.cy)):
        err = getattr(c, name) - true
        assert abs(err) < 4 * res.std[name], (name, err, res.std[name])


# ChArUco corners are the noisiest here (the window must stay between corner and markers): its
# fx std is ~0.05 %, so the 0.1 % target is a 2-sigma claim and it gets a larger session
SESSION = {"checkerboard": {}, "aprilgrid": {}, "charuco": dict(n=24, seed=2)}


@pytest.mark.parametrize("kind", ["checkerboard", "aprilgrid", "charuco"])
def test_opencv_model_on_rendered_ground_truth(sessions, kind):
    res = calibrate_intrinsics(views_of(kind, sessions(kind, **SESSION[kind])), width=640, height=480)
    check_accuracy(res, TRUE_OPENCV)
    assert "k3" not in res.distortion_terms          # the truth has none and the data cannot support it
    assert res.rms_px < 0.3
    # the whole image projects like the true camera (rotation between frames fitted, as mrcal does)
    assert np.nanpercentile(projection_difference(res.camera, TRUE_OPENCV), 95) < 0.6
    assert res.cross_validation["p95_px"] > 0 and np.isfinite(res.uncertainty_px).all()
    assert res.warnings == [] and res.poorly_constrained == []       # boards all over the image: no false alarm


@pytest.mark.parametrize("model, dist", [("pinhole", []), ("fisheye", [0.08, -0.02, 0.005, -0.001])])
def test_pinhole_and_fisheye(sessions, model, dist):
    truth = Camera(640, 480, model, [[400.0, 0, 320.5], [0, 401.0, 239.5], [0, 0, 1]], dist)
    res = calibrate_intrinsics(views_of("aprilgrid", sessions("aprilgrid", camera=truth, n=16, seed=3)),
                               width=640, height=480, config=IntrinsicsConfig(model=model))
    assert res.camera.model == model
    check_accuracy(res, truth)
    assert np.nanpercentile(projection_difference(res.camera, truth), 95) < 0.5


def test_reported_std_matches_monte_carlo():
    """Same poses, fresh sensor noise each trial: the spread of the estimates matches the
    reported standard deviations (mrcal's style of uncertainty check)."""
    target = TARGETS["checkerboard"]
    rng = np.random.default_rng(5)
    poses = sample_board_poses(target, TRUE_OPENCV, 10, rng)
    clean = [render_target(target, TRUE_OPENCV, T, settings=RenderSettings(supersample=2, blur_sigma_px=0.8,
                                                                           noise_sigma=0.0)) for T in poses]
    cfg = IntrinsicsConfig(distortion=("k1", "k2", "p1", "p2"), diagnostics=False)
    est, std = [], []
    for trial in range(14):
        noise = np.random.default_rng(100 + trial)
        views = []
        for k, img in enumerate(clean):
            noisy = np.clip(np.round(img + noise.normal(0, 6.0, img.shape)), 0, 255).astype(np.uint8)
            d = detect(target, noisy)
            if isinstance(d, Detection):
                views.append(View(str(k), d.ids, target.object_points()[d.ids], d.uv))
        res = calibrate_intrinsics(views, width=640, height=480, config=cfg)
        est.append([res.camera.fx, res.camera.fy, res.camera.cx, res.camera.cy])
        std.append([res.std[n] for n in ("fx", "fy", "cx", "cy")])
    ratio = np.array(est).std(axis=0, ddof=1) / np.array(std).mean(axis=0)
    # 14 trials: the sample std is within ~+-40 % of the truth with high probability
    assert np.all(ratio > 0.5) and np.all(ratio < 1.8), ratio


def exact_views(n=12, seed=0, noise_px=0.05):
    target = TARGETS["aprilgrid"]
    rng = np.random.default_rng(seed)
    views = []
    for k, T in enumerate(sample_board_poses(target, TRUE_OPENCV, n, rng)):
        uv = project_points(target, TRUE_OPENCV, T)
        ok = np.all(np.isfinite(uv), axis=1)
        views.append(View(f"{k:02d}.png", np.nonzero(ok)[0], target.object_points()[ok],
                          uv[ok] + rng.normal(0, noise_px, (ok.sum(), 2))))
    return views


def test_outlier_corners_and_views_are_rejected_with_reasons():
    views = exact_views()
    bad = views[3]
    shifted = bad.uv + np.random.default_rng(1).normal(0, 4.0, bad.uv.shape)   # a mis-paired image
    views[3] = View(bad.name, bad.ids, bad.obj, shifted)
    v5 = views[5]
    uv5 = v5.uv.copy()
    uv5[:3] += [3.0, -2.0]                                                    # three bad corners
    views[5] = View(v5.name, v5.ids, v5.obj, uv5)
    res = calibrate_intrinsics(views, width=640, height=480,
                               config=IntrinsicsConfig(distortion=("k1", "k2", "p1", "p2")))
    assert "03.png" in res.views_rejected and "outliers" in res.views_rejected["03.png"]
    assert res.corners_rejected.get("05.png") == 3
    assert "03.png" not in res.views_used and "05.png" in res.views_used
    assert abs(res.camera.fx - 600) < 0.5


def test_central_boards_do_not_get_k3():
    """Boards that never reach the image corners cannot support k3: selection leaves it out."""
    target = TARGETS["checkerboard"]
    rng = np.random.default_rng(2)
    views = []
    for k, T in enumerate(sample_board_poses(target, TRUE_OPENCV, 40, rng, fill=(0.3, 0.4))):
        uv = project_points(target, TRUE_OPENCV, T)
        central = np.all((np.abs(uv[:, 0] - 320) < 200) & (np.abs(uv[:, 1] - 240) < 150))
        if central and len(views) < 12:
            views.append(View(str(k), np.arange(len(uv)), target.object_points(), uv + rng.normal(0, 0.1, uv.shape)))
    assert len(views) >= 8
    res = calibrate_intrinsics(views, width=640, height=480)
    assert "k3" not in res.distortion_terms
    # the rational set is tried too (and loses); thin prism is fitted only where the rational set predicts best
    assert [len(row["distortion"]) for row in res.selection] == [2, 4, 5, 8]
    assert sum(row["chosen"] for row in res.selection) == 1
    # nothing was seen near the image corners, and the warning says where to put the board
    regions = {r["region"] for r in res.poorly_constrained}
    assert {"top-left corner", "top-right corner", "bottom-left corner", "bottom-right corner"} <= regions
    assert "centre" not in regions
    assert any("add views with the board in the" in w and "top-left corner" in w for w in res.warnings)


def test_selection_prefers_fewer_terms_within_the_noise():
    """Eight views, true camera without k3 or tangential terms: the richer sets fit the held-out
    views no better than k1 k2 within one standard error, so k1 k2 is chosen (the old rule, a
    fixed 0.5 % tolerance, took whichever set happened to score best)."""
    target = TARGETS["checkerboard"]
    truth = Camera(640, 480, "opencv", [[600.0, 0, 320.5], [0, 602.0, 239.5], [0, 0, 1]], [-0.1, 0.05, 0, 0, 0])
    rng = np.random.default_rng(10)
    views = []
    for k, T in enumerate(sample_board_poses(target, truth, 8, rng)):
        uv = project_points(target, truth, T)
        ok = np.all(np.isfinite(uv), axis=1)
        views.append(View(str(k), np.nonzero(ok)[0], target.object_points()[ok],
                          uv[ok] + rng.normal(0, 0.5, (ok.sum(), 2))))
    res = calibrate_intrinsics(views, width=640, height=480, config=IntrinsicsConfig(diagnostics=False))
    simple, tangential, full = res.selection[:3]
    # k1 k2 p1 p2 scores best, by more than the old 0.5 % tolerance, but within one standard error
    assert tangential["excess_px"] == 0 and simple["heldout_rms_px"] > 1.005 * tangential["heldout_rms_px"]
    assert simple["excess_px"] <= simple["excess_se_px"]
    assert res.distortion_terms == ("k1", "k2") and simple["chosen"], res.selection


def test_too_few_views():
    with pytest.raises(ValueError, match="at least 3"):
        calibrate_intrinsics(exact_views(n=2), width=640, height=480)


@pytest.mark.parametrize("kind", ["checkerboard", "aprilgrid"])
def test_fit_T_cam_board_recovers_exact_board_poses(kind):
    """Noise-free corners of known poses through the full lens model: PnP gives T_cam_board back."""
    from calib.intrinsics import fit_T_cam_board

    target = TARGETS[kind]
    for T in sample_board_poses(target, TRUE_OPENCV, 4, np.random.default_rng(3)):
        uv = project_points(target, TRUE_OPENCV, T)
        ok = np.all(np.isfinite(uv), axis=1)
        T_fit = fit_T_cam_board(TRUE_OPENCV, target.object_points()[ok], uv[ok])
        assert T_fit.shape == (4, 4) and np.allclose(T_fit[3], [0, 0, 0, 1])
        assert np.allclose(T_fit[:3, :3], T[:3, :3], atol=1e-8) and np.allclose(T_fit[:3, 3], T[:3, 3], atol=1e-9)
