"""Intrinsics calibration with outlier rejection, distortion-model selection and uncertainty.

Pipeline (``calibrate_intrinsics``):

1. OpenCV initialisation (``cv2.calibrateCamera``, k1 k2 only) for focal lengths, principal
   point and board poses.
2. A joint Levenberg-Marquardt refinement (scipy ``least_squares``, sparse Jacobian) of the
   intrinsics and every board pose through the project's own camera models, so pinhole, opencv
   and fisheye share one path and one covariance.
3. Outlier rejection with a reason each: corners beyond ``corner_outlier_sigma`` robust standard
   deviations, views whose rms exceeds ``view_outlier_factor`` times the median view rms, views
   with too few corners.
4. Distortion-model selection by k-fold cross-validation over views: each candidate term set is
   fitted on the other folds and scored by the reprojection rms of the held-out views (their
   board poses refitted with the intrinsics fixed); the simplest set within
   ``selection_tolerance`` of the best wins. Terms the data cannot support (k3 on boards that
   never reach the image corners) lose because they extrapolate badly.
5. Uncertainty: parameter covariance ``sigma^2 (J^T J)^-1`` (sigma from the residuals), marginal
   over the board poses; a projection-uncertainty map (worst-direction 1-sigma of the projection
   of a fixed camera-frame direction, from the intrinsics covariance alone; like mrcal's naive
   estimate it is pessimistic where a camera rotation could absorb the change); an mrcal-style
   cross-validation difference between two models fitted to disjoint halves of the views, after
   the best-fitting relative rotation.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares
from scipy.sparse import lil_matrix

from rigtools.camera import Camera, CameraModelName
from rigtools.se3 import make_transform, matrix_from_rotvec

from .detect import Detection

OPENCV_TERMS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6")
FISHEYE_TERMS = ("k1", "k2", "k3", "k4")
CANDIDATES: dict[str, tuple[tuple[str, ...], ...]] = {
    "pinhole": ((),),
    # at least two radial terms: on boards that stay near the image centre every set fits the
    # held-out views equally well, and k1 alone then extrapolates worst at the corners
    "opencv": (("k1", "k2"), ("k1", "k2", "p1", "p2"), ("k1", "k2", "p1", "p2", "k3")),
    "fisheye": (("k1", "k2"), ("k1", "k2", "k3"), ("k1", "k2", "k3", "k4")),
}
MIN_VIEWS = 3


@dataclass(frozen=True)
class IntrinsicsConfig:
    """Settings of ``calibrate_intrinsics``.

    Attributes:
        model: camera model to fit.
        distortion: distortion terms to estimate; None selects them by cross-validation.
        corner_outlier_sigma: corner rejection threshold in robust standard deviations.
        view_outlier_factor: a view is rejected when its rms exceeds this times the median.
        min_view_rms_px: ... but never below this rms (clean data has tiny, uneven rms).
        min_view_points: views with fewer corners are rejected.
        cv_folds: folds of the model-selection cross-validation.
        selection_tolerance: relative held-out rms within which the simpler model is preferred.
        uncertainty_grid: (columns, rows) of the uncertainty and diff maps.
    """

    model: CameraModelName = "opencv"
    distortion: tuple[str, ...] | None = None
    corner_outlier_sigma: float = 5.0
    view_outlier_factor: float = 3.0
    min_view_rms_px: float = 0.5
    min_view_points: int = 8
    cv_folds: int = 4
    selection_tolerance: float = 0.005
    uncertainty_grid: tuple[int, int] = (32, 24)
    diagnostics: bool = True     # uncertainty map and cross-validation diff (two extra fits)


@dataclass(frozen=True, eq=False)
class View:
    """Observations of one image: board points ``obj`` (M, 3) seen at pixels ``uv`` (M, 2)."""

    name: str
    ids: np.ndarray
    obj: np.ndarray
    uv: np.ndarray


@dataclass(eq=False)
class IntrinsicsResult:
    """Everything a calibration produced (see ``calibration_block`` for the rig-file form)."""

    camera: Camera
    distortion_terms: tuple[str, ...]
    param_names: list[str]
    covariance: np.ndarray
    rms_px: float
    per_view_rms_px: dict[str, float]
    views_used: list[str]
    views_rejected: dict[str, str]
    corners_rejected: dict[str, int]
    T_cam_board: dict[str, np.ndarray]
    residuals_px: dict[str, np.ndarray]
    observed_uv: dict[str, np.ndarray]
    coverage_fraction: float
    selection: list[dict] = field(default_factory=list)
    uncertainty_px: np.ndarray | None = None
    cross_validation: dict | None = None

    @property
    def std(self) -> dict[str, float]:
        return {n: float(np.sqrt(max(v, 0.0))) for n, v in zip(self.param_names, np.diag(self.covariance))}


# ---- parameter packing -------------------------------------------------------------------------

def _dist_layout(model: str) -> tuple[str, ...]:
    return {"pinhole": (), "opencv": ("k1", "k2", "p1", "p2", "k3"), "fisheye": FISHEYE_TERMS}[model]


def _camera_from(theta: np.ndarray, base: Camera, terms: tuple[str, ...]) -> Camera:
    layout = _dist_layout(base.model)
    dist = np.zeros(len(layout))
    for name, v in zip(terms, theta[4:]):
        dist[layout.index(name)] = v
    K = np.array([[theta[0], 0.0, theta[2]], [0.0, theta[1], theta[3]], [0.0, 0.0, 1.0]])
    return Camera(base.width, base.height, base.model, K, dist)


def _theta_from(camera: Camera, terms: tuple[str, ...]) -> np.ndarray:
    layout = _dist_layout(camera.model)
    d = np.zeros(len(layout))
    d[: min(len(layout), len(camera.dist))] = camera.dist[: len(layout)]
    return np.r_[camera.fx, camera.fy, camera.cx, camera.cy, [d[layout.index(t)] for t in terms]]


def _rodrigues(rvec: np.ndarray) -> np.ndarray:
    """(V, 3) rotation vectors to (V, 3, 3), vectorised (scipy's per-call overhead dominates here)."""
    theta = np.linalg.norm(rvec, axis=-1)[:, None, None]
    small = theta < 1e-12
    th = np.where(small, 1.0, theta)
    k = rvec / th[:, :, 0]
    Kx = np.zeros((len(rvec), 3, 3))
    Kx[:, 0, 1], Kx[:, 0, 2], Kx[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    Kx[:, 1, 0], Kx[:, 2, 0], Kx[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    R = np.eye(3) + np.sin(th) * Kx + (1 - np.cos(th)) * (Kx @ Kx)
    return np.where(small, np.eye(3), R)


def _project(camera: Camera, rvec: np.ndarray, tvec: np.ndarray, obj: np.ndarray) -> np.ndarray:
    p_cam = obj @ matrix_from_rotvec(rvec).T + tvec
    return camera.project(p_cam)


# ---- the joint refinement ---------------------------------------------------------------------

def _refine(views: Sequence[View], camera0: Camera, poses0: list[np.ndarray], terms: tuple[str, ...],
            *, fix_intrinsics: bool = False):
    """Least-squares over intrinsics (unless fixed) and all board poses.

    Returns (camera, poses, residuals per view, jacobian, param count of intrinsics).
    """
    ni = 0 if fix_intrinsics else 4 + len(terms)
    theta0 = _theta_from(camera0, terms)
    x0 = np.concatenate(([] if fix_intrinsics else [theta0]) + [p for p in poses0])
    counts = [len(v.obj) for v in views]
    offsets = np.cumsum([0] + counts)

    def unpack(x):
        theta = theta0 if fix_intrinsics else x[:ni]
        return theta, x[ni:].reshape(len(views), 6)

    obj_all = np.concatenate([v.obj for v in views])           # (P, 3)
    uv_all = np.concatenate([v.uv for v in views])             # (P, 2)
    view_of = np.repeat(np.arange(len(views)), counts)         # (P,)

    def fun(x):
        theta, poses = unpack(x)
        try:
            cam = _camera_from(theta, camera0, terms)
        except ValueError:
            return np.full(2 * offsets[-1], 1e6)
        R = _rodrigues(poses[:, :3])                            # (V, 3, 3)
        p_cam = np.einsum("pij,pj->pi", R[view_of], obj_all) + poses[view_of, 3:]
        out = cam.project(p_cam) - uv_all
        out[~np.isfinite(out)] = 1e6
        return out.reshape(-1)

    S = lil_matrix((2 * offsets[-1], len(x0)), dtype=int)
    for k in range(len(views)):
        rows = slice(2 * offsets[k], 2 * offsets[k + 1])
        if ni:
            S[rows, :ni] = 1
        S[rows, ni + 6 * k: ni + 6 * k + 6] = 1
    res = least_squares(fun, x0, jac_sparsity=S, method="trf", x_scale="jac", ftol=1e-9, xtol=1e-9,
                        gtol=1e-9, max_nfev=60)
    theta, poses = unpack(res.x)
    cam = _camera_from(theta, camera0, terms)
    r = res.fun.reshape(-1, 2)
    resid = [r[offsets[k]:offsets[k + 1]] for k in range(len(views))]
    return cam, [p.copy() for p in poses], resid, res.jac, ni


def _init_opencv(views: Sequence[View], width: int, height: int) -> tuple[Camera, list[np.ndarray]]:
    """OpenCV's closed-form start: focal lengths, principal point, k1 k2, board poses."""
    obj = [v.obj.astype(np.float32) for v in views]
    img = [v.uv.astype(np.float32) for v in views]
    flags = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
    _, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (width, height), None, None, flags=flags)
    cam = Camera(width, height, "opencv", K, dist.reshape(-1)[:5])
    return cam, [np.r_[r.reshape(3), t.reshape(3)] for r, t in zip(rvecs, tvecs)]


def fit_pose(camera: Camera, obj: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Board pose (rvec, tvec) for fixed intrinsics: planar PnP on undistorted points, then LM.

    Args:
        camera: intrinsics.
        obj: (M, 3) board points, z = 0.
        uv: (M, 2) pixels.

    Returns:
        (6,) rotation vector and translation of ``T_cam_board``.
    """
    xy = camera.undistort(camera.pixels_to_normalized(uv))
    ok = np.all(np.isfinite(xy), axis=1)
    flag = cv2.SOLVEPNP_IPPE if np.allclose(obj[:, 2], 0) else cv2.SOLVEPNP_ITERATIVE
    _, rvec, tvec = cv2.solvePnP(obj[ok].astype(np.float64), xy[ok].astype(np.float64), np.eye(3), None, flags=flag)
    x0 = np.r_[rvec.reshape(3), tvec.reshape(3)]
    res = least_squares(lambda x: (_project(camera, x[:3], x[3:], obj) - uv).reshape(-1), x0, method="lm",
                        xtol=1e-12, ftol=1e-12)
    return res.x


def _rms(resid: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(resid**2, axis=-1)))) if len(resid) else float("nan")


def _fit(views, width, height, model, terms, *, init=None):
    """Initialise (unless ``init``) and refine one model on ``views``."""
    if init is None:
        cam0, poses0 = _init_opencv(views, width, height)
        K = cam0.K
        if model == "pinhole":
            cam0 = Camera(width, height, "pinhole", K)
        elif model == "fisheye":
            cam0 = Camera(width, height, "fisheye", K, np.zeros(4))
        else:
            cam0 = Camera(width, height, "opencv", K, np.r_[cam0.dist[:2], 0.0, 0.0, 0.0])
    else:
        cam0, poses0 = init
        cam0 = _camera_from(_theta_from(cam0, terms), cam0, terms)  # drop terms not estimated
    return _refine(views, cam0, poses0, terms)


def select_distortion(views: Sequence[View], width: int, height: int, model: str, *, folds: int = 4,
                      tolerance: float = 0.005, init: tuple[Camera, list[np.ndarray]] | None = None
                      ) -> tuple[tuple[str, ...], list[dict]]:
    """Pick the distortion terms by k-fold cross-validation over views (see module docstring).

    ``init`` (a camera and one pose per view, e.g. the fit on all views) starts every fold's
    refinement, which then converges in a few iterations.
    """
    candidates = CANDIDATES[model]
    if len(candidates) == 1:
        return candidates[0], []
    if len(views) < 2 * MIN_VIEWS:  # too few views to hold any out: the two-term radial model
        return candidates[0], []
    folds = max(2, min(folds, len(views) // MIN_VIEWS))
    fold_of = np.arange(len(views)) % folds
    table = []
    for terms in candidates:
        sq, n = 0.0, 0
        for f in range(folds):
            train = [i for i, g in enumerate(fold_of) if g != f]
            start = None if init is None else (init[0], [init[1][i] for i in train])
            cam = _fit([views[i] for i in train], width, height, model, terms, init=start)[0]
            for i in np.nonzero(fold_of == f)[0]:
                v = views[i]
                r = _project(cam, *np.split(fit_pose(cam, v.obj, v.uv), 2), v.obj) - v.uv
                sq += float(np.sum(r**2))
                n += len(r)
        table.append({"distortion": list(terms), "heldout_rms_px": float(np.sqrt(sq / max(n, 1)))})
    best = min(t["heldout_rms_px"] for t in table)
    for terms, row in zip(candidates, table):
        if row["heldout_rms_px"] <= best * (1 + tolerance):
            return terms, table
    return candidates[-1], table


def _reject(views, resid, cfg: IntrinsicsConfig):
    """Split into kept views (outlier corners removed) and reasons for rejected views.

    Corners beyond ``corner_outlier_sigma`` robust standard deviations are outliers. A view loses
    as a whole when most of its corners are outliers (a mis-detection or an image paired with
    the wrong pose), when its inlier rms is far above the median view's, or when too few corners
    remain; otherwise only its outlier corners go.
    """
    allr = np.concatenate(resid)
    sigma = 1.4826 * float(np.median(np.abs(allr))) + 1e-9    # robust per-component std
    limit = cfg.corner_outlier_sigma * sigma * np.sqrt(2.0)
    good = [np.linalg.norm(r, axis=1) <= limit for r in resid]
    inlier_rms = np.array([_rms(r[g]) if g.any() else np.inf for r, g in zip(resid, good)])
    med = float(np.median(inlier_rms[np.isfinite(inlier_rms)])) if np.isfinite(inlier_rms).any() else 0.0
    kept, rejected, dropped = [], {}, {}
    for v, g, rms in zip(views, good, inlier_rms):
        n_bad = int((~g).sum())
        if n_bad > 0.5 * len(g):
            rejected[v.name] = (f"{n_bad} of {len(g)} corners are outliers (beyond {limit:.2f} px): a wrong "
                                "detection or an image of another pose?")
            continue
        if rms > max(cfg.view_outlier_factor * med, cfg.min_view_rms_px):
            rejected[v.name] = (f"rms {rms:.2f} px is more than {cfg.view_outlier_factor:g}x the median view rms "
                                f"({med:.2f} px)")
            continue
        if g.sum() < cfg.min_view_points:
            rejected[v.name] = f"only {int(g.sum())} inlier corners (needs {cfg.min_view_points})"
            continue
        if n_bad:
            dropped[v.name] = n_bad
        kept.append(View(v.name, v.ids[g], v.obj[g], v.uv[g]))
    return kept, rejected, dropped


def calibrate_intrinsics(views: Sequence[View], *, width: int, height: int,
                         config: IntrinsicsConfig = IntrinsicsConfig()) -> IntrinsicsResult:
    """Calibrate a camera from board observations.

    Args:
        views: one View per image with a detected target.
        width, height: image size in pixels.
        config: settings.

    Returns:
        IntrinsicsResult.

    Raises:
        ValueError: fewer usable views than the model needs.
    """
    views = list(views)
    rejected: dict[str, str] = {}
    for v in list(views):
        if len(v.obj) < config.min_view_points:
            rejected[v.name] = f"only {len(v.obj)} corners (needs {config.min_view_points})"
            views.remove(v)
    if len(views) < MIN_VIEWS:
        raise ValueError(f"{len(views)} usable views; a {config.model} calibration needs at least {MIN_VIEWS}")
    richest = config.distortion if config.distortion is not None else CANDIDATES[config.model][-1]
    cam, poses, resid, _, _ = _fit(views, width, height, config.model, richest)
    # reject, refit, until stable; every pass judges ALL corners of ALL views against the current
    # model, so a corner or view condemned by an early, contaminated fit can come back
    everything = views
    pose_of = {v.name: p for v, p in zip(views, poses)}
    state, early = None, dict(rejected)
    for _ in range(5):
        full = [_project(cam, pose_of[v.name][:3], pose_of[v.name][3:], v.obj) - v.uv for v in everything]
        kept, rej, dropped = _reject(everything, full, config)
        new_state = tuple((v.name, len(v.obj)) for v in kept)
        if new_state == state:
            break
        state = new_state
        rejected = {**early, **rej}
        if len(kept) < MIN_VIEWS:
            raise ValueError(f"{len(kept)} usable views after outlier rejection; needs at least {MIN_VIEWS}")
        cam, poses, resid, _, _ = _refine(kept, cam, [pose_of[v.name] for v in kept], richest)
        pose_of.update({v.name: p for v, p in zip(kept, poses)})
        for v in everything:
            if v.name in rej:  # keep rejected views' poses current, to judge them again
                pose_of[v.name] = fit_pose(cam, v.obj, v.uv)
        views = kept
    selection: list[dict] = []
    terms = richest
    if config.distortion is None:
        terms, selection = select_distortion(views, width, height, config.model, folds=config.cv_folds,
                                             tolerance=config.selection_tolerance, init=(cam, poses))
    cam, poses, resid, jac, ni = _refine(views, cam, poses, terms)
    n_res = 2 * sum(len(v.obj) for v in views)
    dof = max(n_res - jac.shape[1], 1)
    sigma2 = float(np.sum(np.concatenate(resid) ** 2)) / dof
    JtJ = (jac.T @ jac).toarray() if hasattr(jac, "toarray") else jac.T @ jac
    cov_all = sigma2 * np.linalg.pinv(JtJ)
    cov = 0.5 * (cov_all[:ni, :ni] + cov_all[:ni, :ni].T)  # pinv is symmetric only to rounding
    names = ["fx", "fy", "cx", "cy"] + [f"dist{_dist_layout(config.model).index(t)}" for t in terms]
    result = IntrinsicsResult(
        camera=cam, distortion_terms=tuple(terms), param_names=names, covariance=cov,
        rms_px=_rms(np.concatenate(resid)), per_view_rms_px={v.name: _rms(r) for v, r in zip(views, resid)},
        views_used=[v.name for v in views], views_rejected=rejected, corners_rejected=dropped,
        T_cam_board={v.name: make_transform(matrix_from_rotvec(p[:3]), p[3:]) for v, p in zip(views, poses)},
        residuals_px={v.name: r for v, r in zip(views, resid)}, observed_uv={v.name: v.uv for v in views},
        coverage_fraction=coverage_fraction([v.uv for v in views], width, height), selection=selection)
    if not config.diagnostics:
        return result
    result.uncertainty_px = projection_uncertainty(cam, terms, cov, grid=config.uncertainty_grid)
    if len(views) >= 2 * MIN_VIEWS:
        result.cross_validation = cross_validation_diff(views, width, height, config.model, terms,
                                                        grid=config.uncertainty_grid, init=(cam, poses))
    return result


# ---- uncertainty and diagnostics ----------------------------------------------------------------

def grid_pixels(width: int, height: int, grid: tuple[int, int]) -> np.ndarray:
    """(gh, gw, 2) pixel centres of a regular grid spanning the whole image (corners included)."""
    gw, gh = grid
    u = np.linspace(0, width - 1, gw)
    v = np.linspace(0, height - 1, gh)
    uu, vv = np.meshgrid(u, v)
    return np.stack([uu, vv], axis=-1)


def coverage_fraction(uvs: Sequence[np.ndarray], width: int, height: int, cells: tuple[int, int] = (8, 6)) -> float:
    """Fraction of image cells (``cells`` = columns, rows) holding at least one observed corner."""
    occupied = coverage_counts(uvs, width, height, cells) > 0
    return float(occupied.mean())


def coverage_counts(uvs: Sequence[np.ndarray], width: int, height: int, cells: tuple[int, int]) -> np.ndarray:
    """(rows, columns) corner counts per image cell."""
    cw, ch = cells
    counts = np.zeros((ch, cw), dtype=int)
    for uv in uvs:
        i = np.clip((uv[:, 1] + 0.5) / height * ch, 0, ch - 1).astype(int)
        j = np.clip((uv[:, 0] + 0.5) / width * cw, 0, cw - 1).astype(int)
        np.add.at(counts, (i, j), 1)
    return counts


def projection_uncertainty(camera: Camera, terms: tuple[str, ...], covariance: np.ndarray, *,
                           grid: tuple[int, int] = (32, 24)) -> np.ndarray:
    """Worst-direction 1-sigma projection uncertainty (px) over an image grid, (gh, gw).

    The direction through each grid pixel is held fixed in the camera frame and re-projected
    under the intrinsics covariance (first order, finite differences).
    """
    q = grid_pixels(camera.width, camera.height, grid).reshape(-1, 2)
    d = camera.unproject(q)
    theta = _theta_from(camera, terms)
    J = np.zeros((len(q), 2, len(theta)))
    for k in range(len(theta)):
        h = 1e-6 * max(1.0, abs(theta[k]))
        tp, tm = theta.copy(), theta.copy()
        tp[k] += h
        tm[k] -= h
        J[:, :, k] = (_camera_from(tp, camera, terms).project(d) - _camera_from(tm, camera, terms).project(d)) / (2 * h)
    C = np.einsum("nik,kl,njl->nij", J, covariance, J)
    worst = np.sqrt(np.clip(np.linalg.eigvalsh(C)[:, -1], 0, None))
    worst[~np.all(np.isfinite(d), axis=1)] = np.nan
    return worst.reshape(grid[1], grid[0])


def projection_difference(cam_a: Camera, cam_b: Camera, *, grid: tuple[int, int] = (32, 24),
                          fit_rotation: bool = True) -> np.ndarray:
    """Pixel distance between where two models send the same direction, (gh, gw).

    Each grid pixel is unprojected with ``cam_a`` and projected with ``cam_b``; with
    ``fit_rotation`` the best relative rotation between the two camera frames is fitted first
    (mrcal's implied transformation for points at infinity), so a shift that a rotation explains
    is not counted.
    """
    q = grid_pixels(cam_a.width, cam_a.height, grid).reshape(-1, 2)
    d = cam_a.unproject(q)
    ok = np.all(np.isfinite(d), axis=1)

    def err(rv):
        return (cam_b.project(d[ok] @ matrix_from_rotvec(rv).T) - q[ok]).reshape(-1)

    rv = np.zeros(3)
    if fit_rotation:
        rv = least_squares(lambda x: np.nan_to_num(err(x), nan=1e3), rv, method="lm").x
    diff = np.full(len(q), np.nan)
    diff[ok] = np.linalg.norm(cam_b.project(d[ok] @ matrix_from_rotvec(rv).T) - q[ok], axis=1)
    return diff.reshape(grid[1], grid[0])


def cross_validation_diff(views: Sequence[View], width: int, height: int, model: str, terms: tuple[str, ...], *,
                          grid: tuple[int, int] = (32, 24), init=None) -> dict:
    """mrcal-style cross-validation: fit disjoint halves of the views, compare the two models."""
    halves = []
    for parity in (0, 1):
        idx = [i for i in range(len(views)) if i % 2 == parity]
        start = None if init is None else (init[0], [init[1][i] for i in idx])
        halves.append(_fit([views[i] for i in idx], width, height, model, terms, init=start)[0])
    cam_a, cam_b = halves
    diff = projection_difference(cam_a, cam_b, grid=grid)
    finite = diff[np.isfinite(diff)]
    return {"median_px": float(np.median(finite)), "p95_px": float(np.percentile(finite, 95)),
            "max_px": float(finite.max()), "map_px": diff}


def views_from_detections(detections: dict[str, Detection], object_points: np.ndarray) -> list[View]:
    """Views (board points + pixels) from detections, keyed by image name, in name order."""
    return [View(name, d.ids, object_points[d.ids], d.uv) for name, d in sorted(detections.items())]
