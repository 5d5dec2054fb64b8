"""Intrinsics calibration with outlier rejection, distortion-model selection and uncertainty.

Pipeline (``calibrate_intrinsics``):

1. OpenCV initialisation (``cv2.initCameraMatrix2D`` and one planar PnP per view, then k1 k2)
   for focal lengths, principal point and board poses.
2. A joint Levenberg-Marquardt refinement of the intrinsics and every board pose with OpenCV's
   analytic Jacobians (``cv2.projectPoints`` / ``cv2.fisheye.projectPoints``, the same models as
   ``rigtools.camera``), the board poses eliminated in each step by a Schur complement, so
   pinhole, opencv and fisheye share one path and one covariance. Warm starts (every
   cross-validation fold starts from the fit on all views) keep each fit to a few iterations.
3. Outlier rejection with a reason each: corners beyond ``corner_outlier_sigma`` robust standard
   deviations, views whose rms exceeds ``view_outlier_factor`` times the median view rms, views
   with too few corners.
4. Distortion-model selection by k-fold cross-validation over views: each candidate term set is
   fitted on the other folds and scored by the reprojection rms of the held-out views (their
   board poses refitted with the intrinsics fixed); the simplest set whose held-out error is
   within one standard error (paired over held-out views) of the best, or within
   ``selection_tolerance``, wins. Terms the data cannot support (k3 on boards that never reach
   the image corners) do not predict better than the simpler set and are left out. The opencv
   candidates run from k1 k2 to OpenCV's rational (k4 k5 k6, 8 coefficients) and thin-prism
   (s1..s4, 12 coefficients) models, which wide lenses need; they compete only when they predict
   held-out views 3 % better than every smaller set (``rich_selection_tolerance``), the thin-prism
   set is fitted only where the rational one does so and predicts best, and a fit writes the shortest of OpenCV's 5 / 8 / 12
   vectors that holds its terms.
5. Uncertainty: parameter covariance ``sigma^2 (J^T J)^-1`` (sigma from the residuals), marginal
   over the board poses; a projection-uncertainty map (worst-direction 1-sigma of the projection
   of a fixed camera-frame direction, from the intrinsics covariance alone; like mrcal's naive
   estimate it is pessimistic where a camera rotation could absorb the change); an mrcal-style
   cross-validation difference between two models fitted to disjoint halves of the views, after
   the best-fitting relative rotation.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares

from rigtools.camera import Camera, CameraModelName
from rigtools.se3 import make_transform, matrix_from_rotvec

from .detect import Detection
from .uncertainty import jackknife_cov, larger_where_beyond, leave_out_groups

# OpenCV's order: radial k1 k2, tangential p1 p2, k3, the rational denominator k4 k5 k6, thin prism s1..s4
OPENCV_TERMS = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4")
OPENCV_LENGTHS = (5, 8, 12)     # the vectors a fit writes: the shortest of OpenCV's that holds its terms
FISHEYE_TERMS = ("k1", "k2", "k3", "k4")
CANDIDATES: dict[str, tuple[tuple[str, ...], ...]] = {
    "pinhole": ((),),
    # at least two radial terms: on boards that stay near the image centre every set fits the
    # held-out views equally well, and k1 alone then extrapolates worst at the corners. The
    # rational (cv2.CALIB_RATIONAL_MODEL) and thin-prism (+ cv2.CALIB_THIN_PRISM_MODEL) sets come
    # last: they are chosen only when they predict held-out views better beyond the noise (wide lenses)
    "opencv": (("k1", "k2"), ("k1", "k2", "p1", "p2"), ("k1", "k2", "p1", "p2", "k3"),
               OPENCV_TERMS[:8], OPENCV_TERMS),
    "fisheye": (("k1", "k2"), ("k1", "k2", "k3"), ("k1", "k2", "k3", "k4")),
}
MIN_VIEWS = 3
# convergence of fits with rational or thin-prism terms: relative cost drop per iteration. On a
# lens these terms do not fit (any narrow lens), the cost keeps falling by ~1e-5 per step for
# hundreds of steps along a curved valley the corners cannot resolve (held-out error decides there)
RATIONAL_FTOL = 1e-5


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
        selection_tolerance: relative held-out rms within which the simpler model is preferred even
            when the difference exceeds its standard error.
        rich_selection_tolerance: a set beyond five terms (rational k4 k5 k6, thin prism s1..s4)
            is a candidate only when its held-out rms is this fraction below every smaller set's.
        uncertainty_grid: (columns, rows) of the uncertainty and diff maps.
        diagnostics: compute the uncertainty map, the cross-validation diff (two extra fits) and
            the warnings built on them.
        warn_uncertainty_px: an image region without corners whose 1-sigma projection
            uncertainty exceeds this is named in a warning ...
        warn_cv_diff_px: ... and so is one whose cross-validation diff exceeds this; the whole
            calibration is called poorly constrained when the medians over the image exceed them.
        uncovered_fraction: a map cell counts as "without corners" when its nearest observed
            corner is farther than this fraction of the image diagonal.
        whole_procedure_folds: with ``diagnostics``, the calibration is rerun from scratch
            (initialisation, outlier rejection, distortion selection) without each of at most this
            many groups of views; where the spread of fx, fy, cx, cy exceeds the model's std beyond
            what the folds explain (``calib.uncertainty.larger_where_beyond``) the larger is
            reported, with a warning. 0: off.
    """

    model: CameraModelName = "opencv"
    distortion: tuple[str, ...] | None = None
    corner_outlier_sigma: float = 5.0
    view_outlier_factor: float = 3.0
    min_view_rms_px: float = 0.5
    min_view_points: int = 8
    cv_folds: int = 4
    selection_tolerance: float = 0.005
    rich_selection_tolerance: float = 0.03
    uncertainty_grid: tuple[int, int] = (32, 24)
    diagnostics: bool = True
    warn_uncertainty_px: float = 1.0
    warn_cv_diff_px: float = 2.0
    uncovered_fraction: float = 0.05
    whole_procedure_folds: int = 10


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
    poorly_constrained: list[dict] = field(default_factory=list)
    detection_methods: dict[str, str] = field(default_factory=dict)    # image -> detector (calibrate_folder)
    warnings: list[str] = field(default_factory=list)
    whole_procedure: dict | None = None     # whole-procedure jackknife of fx fy cx cy and the test

    @property
    def std_source(self) -> str:
        """``model``, or the whole-procedure jackknife on the parameters it raised."""
        w = self.whole_procedure
        if w is None or not w["inflated"]:
            return "model"
        return "model, raised to the whole-procedure jackknife on " + ", ".join(w["inflated"])

    @property
    def std(self) -> dict[str, float]:
        return {n: float(np.sqrt(max(v, 0.0))) for n, v in zip(self.param_names, np.diag(self.covariance))}


# ---- parameter packing -------------------------------------------------------------------------

def _dist_layout(model: str) -> tuple[str, ...]:
    """Every distortion term of a model in its coefficient order (opencv: OpenCV's first 12)."""
    return {"pinhole": (), "opencv": OPENCV_TERMS, "fisheye": FISHEYE_TERMS}[model]


def _dist_length(model: str, terms: tuple[str, ...]) -> int:
    """Length of the coefficient vector that holds ``terms``: fisheye 4, pinhole 0, opencv the
    shortest of OpenCV's 5 / 8 / 12 that reaches the last of them (k1 k2 p1 p2 k3 | k4 k5 k6 | s1..s4)."""
    layout = _dist_layout(model)
    if model != "opencv":
        return len(layout)
    last = max((layout.index(t) for t in terms), default=0)
    return next(n for n in OPENCV_LENGTHS if last < n)


def _camera_from(theta: np.ndarray, base: Camera, terms: tuple[str, ...]) -> Camera:
    layout = _dist_layout(base.model)
    dist = np.zeros(_dist_length(base.model, terms))
    for name, v in zip(terms, theta[4:]):
        dist[layout.index(name)] = v
    K = np.array([[theta[0], 0.0, theta[2]], [0.0, theta[1], theta[3]], [0.0, 0.0, 1.0]])
    return Camera(base.width, base.height, base.model, K, dist)


def _theta_from(camera: Camera, terms: tuple[str, ...]) -> np.ndarray:
    layout = _dist_layout(camera.model)
    d = np.zeros(len(layout))
    d[: min(len(layout), len(camera.dist))] = camera.dist[: len(layout)]
    return np.r_[camera.fx, camera.fy, camera.cx, camera.cy, [d[layout.index(t)] for t in terms]]


def _project(camera: Camera, rvec: np.ndarray, tvec: np.ndarray, obj: np.ndarray) -> np.ndarray:
    p_cam = obj @ matrix_from_rotvec(rvec).T + tvec
    return camera.project(p_cam)


# ---- the joint refinement ---------------------------------------------------------------------

def _jacobian_columns(model: str, terms: tuple[str, ...]) -> tuple[list[int], list[int]]:
    """Columns of OpenCV's projectPoints Jacobian for (fx fy cx cy terms...) and (rvec tvec)."""
    layout = _dist_layout(model)
    if model == "fisheye":      # cv2.fisheye: f(2) c(2) k(4) rvec(3) tvec(3) alpha
        return [0, 1, 2, 3] + [4 + layout.index(t) for t in terms], list(range(8, 14))
    return [6, 7, 8, 9] + [10 + layout.index(t) for t in terms], list(range(6))   # r t f c dist


class _Problem:
    """Residuals and analytic Jacobians (OpenCV's ``projectPoints``) of many views of one camera.

    Rows follow ``uv.reshape(-1)`` of each view in turn (u, v of point 0, then point 1, ...).
    """

    def __init__(self, views: Sequence[View], camera0: Camera, terms: tuple[str, ...], *, fixed: bool = False):
        self.views = list(views)
        self.base = camera0
        self.fixed = fixed                     # intrinsics held at camera0 exactly (any OpenCV dist length)
        self.terms = () if fixed else tuple(terms)
        self.model = camera0.model
        self.cols_theta, self.cols_pose = _jacobian_columns(self.model, self.terms)
        self.obj = [np.ascontiguousarray(v.obj, dtype=np.float64) for v in self.views]
        self.uv = [np.asarray(v.uv, dtype=np.float64) for v in self.views]
        self.offsets = np.cumsum([0] + [len(o) for o in self.obj])

    def camera(self, theta: np.ndarray) -> Camera | None:
        if self.fixed:
            return self.base
        try:
            return _camera_from(theta, self.base, self.terms)
        except ValueError:
            return None

    def evaluate(self, theta: np.ndarray, poses: np.ndarray):
        """(residuals (2P,), J_theta (2P, ni), J_pose (2P, 6)) or None where the model is invalid."""
        cam = self.camera(theta)
        if cam is None:
            return None
        K = cam.K
        dist = cam.dist if len(cam.dist) else np.zeros(4)
        res, jt, jp = [], [], []
        for k, (obj, uv) in enumerate(zip(self.obj, self.uv)):
            rvec, tvec = poses[k, :3], poses[k, 3:]
            R = cv2.Rodrigues(rvec)[0]
            if np.any(obj @ R[2] + tvec[2] <= 1e-9):       # a point behind the camera
                return None
            if self.model == "fisheye":
                proj, J = cv2.fisheye.projectPoints(obj.reshape(1, -1, 3), rvec, tvec, K, dist)
            else:
                proj, J = cv2.projectPoints(obj, rvec, tvec, K, dist)
            res.append(proj.reshape(-1) - uv.reshape(-1))
            jt.append(J[:, self.cols_theta])
            jp.append(J[:, self.cols_pose])
        r = np.concatenate(res)
        if not np.all(np.isfinite(r)):
            return None
        return r, np.concatenate(jt), np.concatenate(jp)

    def normal_equations(self, Jt: np.ndarray, Jp: np.ndarray, r: np.ndarray):
        """Blocks of J^T J and J^T r: U (ni, ni), W (V, ni, 6), Vb (V, 6, 6), gt (ni,), gp (V, 6)."""
        n = len(self.views)
        Vb, W, gp = np.empty((n, 6, 6)), np.empty((n, Jt.shape[1], 6)), np.empty((n, 6))
        for k in range(n):
            rows = slice(2 * self.offsets[k], 2 * self.offsets[k + 1])
            jp = Jp[rows]
            Vb[k] = jp.T @ jp
            W[k] = Jt[rows].T @ jp
            gp[k] = r[rows] @ jp
        return Jt.T @ Jt, W, Vb, Jt.T @ r, gp


def _damped_step(U, W, Vb, gt, gp, lam: float, fix_intrinsics: bool):
    """Levenberg-Marquardt step (Marquardt's diagonal scaling), poses eliminated by Schur complement."""
    eye6 = np.eye(6)
    Vd = Vb + lam * np.diagonal(Vb, axis1=1, axis2=2)[:, :, None] * eye6 + 1e-12 * eye6
    Vinv = np.linalg.inv(Vd)
    if fix_intrinsics:
        return np.zeros(0), -np.einsum("vij,vj->vi", Vinv, gp)
    ni = len(gt)
    Ud = U + lam * np.diag(np.diag(U)) + 1e-12 * np.eye(ni)
    WV = np.einsum("vij,vjk->vik", W, Vinv)                    # (V, ni, 6)
    S = Ud - np.einsum("vik,vjk->ij", WV, W)
    rhs = -gt + np.einsum("vik,vk->i", WV, gp)
    dt = np.linalg.solve(S, rhs)
    dp = -np.einsum("vij,vj->vi", Vinv, gp + np.einsum("vij,i->vj", W, dt))
    return dt, dp


def _marginal_information(U, W, Vb) -> np.ndarray:
    """J^T J of the intrinsics with the board poses eliminated (the Schur complement), (ni, ni)."""
    Vinv = np.linalg.pinv(Vb)
    return U - np.einsum("vik,vkl,vjl->ij", W, Vinv, W)


@dataclass(eq=False)
class _Fit:
    camera: Camera
    poses: list[np.ndarray]
    resid: list[np.ndarray]            # (M, 2) per view
    information: np.ndarray            # (ni, ni) J^T J of the intrinsics, poses marginalised
    n_params: int                      # intrinsics + 6 per view
    iterations: int


def _refine(views: Sequence[View], camera0: Camera, poses0: Sequence[np.ndarray], terms: tuple[str, ...],
            *, fix_intrinsics: bool = False, max_iter: int = 100, ftol: float = 1e-10) -> _Fit:
    """Levenberg-Marquardt over the intrinsics (unless fixed) and all board poses.

    Residuals and Jacobians are OpenCV's (``cv2.projectPoints`` / ``cv2.fisheye.projectPoints``,
    analytic); the board poses are eliminated in every step (Schur complement), so one iteration
    costs a projection of every corner and a small dense solve.
    """
    prob = _Problem(views, camera0, terms, fixed=fix_intrinsics)
    if any(t in OPENCV_TERMS[5:] for t in prob.terms) and camera0.model == "opencv":
        ftol = max(ftol, RATIONAL_FTOL)
    theta = _theta_from(camera0, prob.terms)
    poses = np.array(poses0, dtype=np.float64).reshape(len(prob.views), 6)
    ev = prob.evaluate(theta, poses)
    if ev is None:
        raise ValueError("the starting model projects a board point behind the camera")
    r, Jt, Jp = ev
    cost = float(r @ r)
    lam = 1e-4
    it = 0
    for it in range(1, max_iter + 1):
        U, W, Vb, gt, gp = prob.normal_equations(Jt, Jp, r)
        improved = False
        while lam < 1e12:
            dt, dp = _damped_step(U, W, Vb, gt, gp, lam, fix_intrinsics)
            theta_new = theta if fix_intrinsics else theta + dt
            poses_new = poses + dp
            ev = prob.evaluate(theta_new, poses_new)
            new_cost = float(ev[0] @ ev[0]) if ev is not None else np.inf
            if new_cost < cost:
                improved = True
                break
            lam *= 10.0
        if not improved:
            break
        drop = cost - new_cost
        theta, poses, (r, Jt, Jp), cost = theta_new, poses_new, ev, new_cost
        lam = max(lam / 10.0, 1e-9)
        if drop <= ftol * cost:
            break
    U, W, Vb, _, _ = prob.normal_equations(Jt, Jp, r)
    info = np.zeros((0, 0)) if fix_intrinsics else _marginal_information(U, W, Vb)
    rr = r.reshape(-1, 2)
    resid = [rr[prob.offsets[k]:prob.offsets[k + 1]] for k in range(len(prob.views))]
    ni = 0 if fix_intrinsics else len(theta)
    return _Fit(prob.camera(theta), [p.copy() for p in poses], resid, info, ni + 6 * len(prob.views), it)


def _init(views: Sequence[View], width: int, height: int, model: str) -> tuple[Camera, list[np.ndarray]]:
    """A start for the joint refinement: OpenCV's closed-form camera matrix from the views'
    homographies (``cv2.initCameraMatrix2D``), one planar PnP per view, then a refinement with
    the two leading radial terms (none for pinhole).

    ``cv2.calibrateCamera`` would give the same start at several times the cost (its own
    numerical Levenberg-Marquardt); it remains the fallback when this start fails.
    """
    obj = [v.obj.astype(np.float32) for v in views]
    img = [v.uv.astype(np.float32) for v in views]
    terms = () if model == "pinhole" else ("k1", "k2")
    try:
        K = cv2.initCameraMatrix2D(obj, img, (width, height))
        base = Camera(width, height, model, K, np.zeros(_dist_length(model, terms)))
        poses = []
        for v in views:
            _, rvec, tvec = cv2.solvePnP(v.obj.astype(np.float64), v.uv.astype(np.float64), K, None,
                                         flags=cv2.SOLVEPNP_IPPE)
            poses.append(np.r_[rvec.reshape(3), tvec.reshape(3)])
        fit = _refine(views, base, poses, terms)
        return fit.camera, fit.poses
    except (ValueError, cv2.error, np.linalg.LinAlgError):
        flags = cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST
        _, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, (width, height), None, None, flags=flags)
        d = np.zeros(_dist_length(model, terms))
        if model == "opencv":
            d[:2] = dist.reshape(-1)[:2]
        return (Camera(width, height, model, K, d),
                [np.r_[r.reshape(3), t.reshape(3)] for r, t in zip(rvecs, tvecs)])


_PNP_LM = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-12)


def fit_pose(camera: Camera, obj: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Board pose (rvec, tvec) for fixed intrinsics: planar PnP (IPPE), then Levenberg-Marquardt.

    Pinhole and opencv cameras use OpenCV's own ``solvePnP`` + ``solvePnPRefineLM`` on the
    pixels (with 8 or more coefficients the PnP start is taken on the exactly undistorted
    points); fisheye cameras undistort first and refine through ``_refine``.

    Args:
        camera: intrinsics.
        obj: (M, 3) board points, z = 0.
        uv: (M, 2) pixels.

    Returns:
        (6,) rotation vector and translation of ``T_cam_board``.
    """
    obj = np.ascontiguousarray(obj, dtype=np.float64)
    uv = np.ascontiguousarray(uv, dtype=np.float64)
    flag = cv2.SOLVEPNP_IPPE if np.allclose(obj[:, 2], 0) else cv2.SOLVEPNP_ITERATIVE

    def pnp_undistorted():
        """PnP on the exactly undistorted points (``Camera.undistort``: Newton to ~1e-13)."""
        xy = camera.undistort(camera.pixels_to_normalized(uv))
        ok = np.all(np.isfinite(xy), axis=1)
        return cv2.solvePnP(obj[ok], xy[ok], np.eye(3), None, flags=flag)[1:]

    if camera.model != "fisheye":
        dist = camera.dist if len(camera.dist) else np.zeros(4)
        if len(camera.dist) > 5:
            # OpenCV's PnP undistorts its input by a few fixed-point steps, too few for a wide lens's
            # rational model (a start pixels off, then a wrong minimum): start from the exact inverse
            rvec, tvec = pnp_undistorted()
        else:
            _, rvec, tvec = cv2.solvePnP(obj, uv, camera.K, dist, flags=flag)
        rvec, tvec = cv2.solvePnPRefineLM(obj, uv, camera.K, dist, rvec, tvec, criteria=_PNP_LM)
        return np.r_[rvec.reshape(3), tvec.reshape(3)]
    rvec, tvec = pnp_undistorted()
    x0 = np.r_[rvec.reshape(3), tvec.reshape(3)]
    view = View("", np.arange(len(obj)), obj, uv)
    try:
        return _refine([view], camera, [x0], (), fix_intrinsics=True, ftol=1e-14).poses[0]
    except ValueError:      # the PnP start puts a point behind the camera: keep it as it is
        return x0


def fit_T_cam_board(camera: Camera, obj: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(4, 4) ``T_cam_board`` of one view: ``fit_pose`` as a transform.

    Args:
        camera: intrinsics (the full lens model).
        obj: (M, 3) board points.
        uv: (M, 2) pixels.
    """
    p = fit_pose(camera, obj, uv)
    return make_transform(matrix_from_rotvec(p[:3]), p[3:])


def _rms(resid: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(resid**2, axis=-1)))) if len(resid) else float("nan")


def _fit(views, width, height, model, terms, *, init=None) -> _Fit:
    """Initialise (unless ``init``: a camera and one pose per view) and refine one model on ``views``."""
    cam0, poses0 = _init(views, width, height, model) if init is None else init
    cam0 = _camera_from(_theta_from(cam0, terms), cam0, terms)  # drop terms not estimated
    return _refine(views, cam0, poses0, terms)


def _heldout_sse(camera: Camera, view: View) -> float:
    """Sum of squared reprojection errors (px^2) of a view not used in the fit, its pose refitted."""
    r = _project(camera, *np.split(fit_pose(camera, view.obj, view.uv), 2), view.obj) - view.uv
    return float(np.sum(r**2))


def select_distortion(views: Sequence[View], width: int, height: int, model: str, *, folds: int = 4,
                      tolerance: float = 0.005, rich_tolerance: float = 0.03,
                      init: tuple[Camera, list[np.ndarray]] | None = None) -> tuple[tuple[str, ...], list[dict]]:
    """Pick the distortion terms by k-fold cross-validation over views (see module docstring).

    Every candidate term set is fitted on all folds but one and scored by the squared
    reprojection error of the held-out views (their board poses refitted, intrinsics fixed). The
    simplest set whose held-out mean squared error exceeds the best one's by no more than one
    standard error of that difference (paired over held-out views: the views' own noise cancels),
    or by no more than ``tolerance`` in rms, wins: a term the views cannot constrain predicts no
    better than the simpler set within its noise, and is left out.

    A set with more than five terms (OpenCV's rational and thin-prism models) competes only when
    its held-out rms is at least ``rich_tolerance`` below that of every smaller set.

    ``init`` (a camera and one pose per view, e.g. the fit on all views) starts every fold's
    refinement, which then converges in a few iterations.

    Returns:
        the chosen terms and one row per candidate (``distortion``, ``heldout_rms_px``,
        ``excess_px``: held-out rms above the best candidate's, ``excess_se_px``: its standard
        error, ``chosen``; ``not_eligible`` with the reason for a set beyond five terms that did not
        predict enough better; None values for a set whose folds could not predict every view;
        candidates not fitted, the thin-prism set where the rational one does not qualify, have no row).
    """
    candidates = CANDIDATES[model]
    if len(candidates) == 1:
        return candidates[0], []
    if len(views) < 2 * MIN_VIEWS:  # too few views to hold any out: the two-term radial model
        return candidates[0], []
    folds = max(2, min(folds, len(views) // MIN_VIEWS))
    fold_of = np.arange(len(views)) % folds
    sse = np.zeros((len(candidates), len(views)))      # held-out squared error per candidate and view
    for c, terms in enumerate(candidates):
        if c and _extends_rational(terms):
            # thin prism (12 terms, the costliest fits) only where the rational set predicts best,
            # by the margin that makes it eligible (below): it includes the rational terms
            m = sse[:c].sum(axis=1)
            if int(np.argmin(m)) != c - 1 or not np.sqrt(m[c - 1]) <= (1 - rich_tolerance) * np.sqrt(m[:c - 1].min()):
                candidates, sse = candidates[:c], sse[:c]
                break
        for f in range(folds):
            train = [i for i, g in enumerate(fold_of) if g != f]
            start = None if init is None else (init[0], [init[1][i] for i in train])
            cam = _fit([views[i] for i in train], width, height, model, terms, init=start).camera
            for i in np.nonzero(fold_of == f)[0]:
                sse[c, i] = _heldout_sse(cam, views[i])
    n = float(sum(len(v.obj) for v in views))
    # a fold whose model sends a held-out corner nowhere (a rich polynomial folding over) cannot
    # predict that view: its set is scored infinite and never chosen
    sse = np.where(np.isfinite(sse), sse, np.inf)
    mse_all = sse.sum(axis=1) / n                     # what each set scored ...
    mse = mse_all.copy()                               # ... and what it competes with
    # a set beyond OpenCV's five terms must predict better than every smaller set by
    # ``rich_tolerance``: its terms trade off against cx, cy and k1..k3 on lenses they do not fit
    # (a real 85-degree lens: 1.4 % better held-out with thin prism, cx moved by 10 px)
    for c, terms in enumerate(candidates):
        if len(terms) > 5 and not np.sqrt(mse[c]) <= (1 - rich_tolerance) * np.sqrt(mse[:c].min()):
            mse[c] = np.inf
    best = int(np.argmin(mse))
    if not np.isfinite(mse[best]):
        raise ValueError("no distortion model predicts the held-out views (every fit folds over)")
    rms_best = float(np.sqrt(mse[best]))
    table, chosen = [], None
    for c, terms in enumerate(candidates):
        x = sse[c] - sse[best]                         # paired per-view differences
        with np.errstate(invalid="ignore"):            # inf - inf of a set that cannot predict
            se_mse = float(np.sqrt(len(x) * np.var(x, ddof=1)) / n)
        excess = float(np.sqrt(mse_all[c]) - rms_best)
        excess_se = se_mse / (2.0 * rms_best) if rms_best > 0 else 0.0   # d(rms) = d(mse) / (2 rms)
        ok = mse[c] - mse[best] <= se_mse or np.sqrt(mse[c]) <= rms_best * (1 + tolerance)
        if ok and chosen is None:
            chosen = c
        finite = bool(np.isfinite(mse_all[c]))
        table.append({"distortion": list(terms), "heldout_rms_px": float(np.sqrt(mse_all[c])) if finite else None,
                      "excess_px": excess if finite else None, "excess_se_px": excess_se if finite else None,
                      **({} if np.isfinite(mse[c]) or not finite else
                         {"not_eligible": f"predicts less than {rich_tolerance:.0%} better than a smaller set"})})
    for c, row in enumerate(table):
        row["chosen"] = c == chosen
    return candidates[chosen], table


def _extends_rational(terms: tuple[str, ...]) -> bool:
    """Whether ``terms`` go beyond OpenCV's rational set (thin prism s1..s4)."""
    return any(t in OPENCV_TERMS[8:] for t in terms)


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
    given = list(views)
    rejected: dict[str, str] = {}
    for v in list(views):
        if len(v.obj) < config.min_view_points:
            rejected[v.name] = f"only {len(v.obj)} corners (needs {config.min_view_points})"
            views.remove(v)
    if len(views) < MIN_VIEWS:
        raise ValueError(f"{len(views)} usable views; a {config.model} calibration needs at least {MIN_VIEWS}")
    # outliers are judged against the richest candidate short of thin prism: on a wide lens the
    # five-term fit misses the image edges by pixels and would condemn good corners there
    richest = config.distortion if config.distortion is not None else next(
        t for t in reversed(CANDIDATES[config.model]) if not _extends_rational(t))
    fit = _fit(views, width, height, config.model, richest)
    cam, poses = fit.camera, fit.poses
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
        fit = _refine(kept, cam, [pose_of[v.name] for v in kept], richest)
        cam, poses = fit.camera, fit.poses
        pose_of.update({v.name: p for v, p in zip(kept, poses)})
        for v in everything:
            if v.name in rej:  # keep rejected views' poses current, to judge them again
                pose_of[v.name] = fit_pose(cam, v.obj, v.uv)
        views = kept
    selection: list[dict] = []
    terms = richest
    if config.distortion is None:
        terms, selection = select_distortion(views, width, height, config.model, folds=config.cv_folds,
                                             tolerance=config.selection_tolerance,
                                             rich_tolerance=config.rich_selection_tolerance, init=(cam, poses))
    fit = _refine(views, cam, poses, terms)
    cam, poses, resid = fit.camera, fit.poses, fit.resid
    n_res = 2 * sum(len(v.obj) for v in views)
    dof = max(n_res - fit.n_params, 1)
    sigma2 = float(np.sum(np.concatenate(resid) ** 2)) / dof
    # the intrinsics block of sigma^2 (J^T J)^-1 is the inverse of the poses' Schur complement
    cov = sigma2 * np.linalg.pinv(fit.information)
    cov = 0.5 * (cov + cov.T)  # pinv is symmetric only to rounding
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
    if config.whole_procedure_folds >= 3:
        result.covariance, result.whole_procedure = whole_procedure_intrinsics(
            given, cov, width=width, height=height, config=config)
        cov = result.covariance
    result.uncertainty_px = projection_uncertainty(cam, terms, cov, grid=config.uncertainty_grid)
    if len(views) >= 2 * MIN_VIEWS:
        result.cross_validation = cross_validation_diff(views, width, height, config.model, terms,
                                                        grid=config.uncertainty_grid, init=(cam, poses))
    cv_map = None if result.cross_validation is None else result.cross_validation["map_px"]
    result.poorly_constrained = poorly_constrained_regions(
        [v.uv for v in views], width, height, uncertainty_px=result.uncertainty_px, cv_diff_px=cv_map,
        warn_uncertainty_px=config.warn_uncertainty_px, warn_cv_diff_px=config.warn_cv_diff_px,
        uncovered_fraction=config.uncovered_fraction)
    result.warnings = constraint_warnings(result.poorly_constrained, uncertainty_px=result.uncertainty_px,
                                          cv_diff_px=cv_map, warn_uncertainty_px=config.warn_uncertainty_px,
                                          warn_cv_diff_px=config.warn_cv_diff_px)
    w = result.whole_procedure
    if w is not None and w["inflated"]:
        worst = max(w["inflated"], key=lambda k: w["std_ratio"][k])
        result.warnings.append(
            f"the calibration rerun from scratch on {w['folds']} leave-out subsets of the views spreads "
            f"{', '.join(w['inflated'])} beyond the model's std (worst {worst}: {w['std'][worst]:.3g} px, "
            f"{w['std_ratio'][worst]:.1f}x; {w['folds']} folds explain up to {w['bound_std_ratio']:.2f}x): the "
            "views disagree more than the corner noise says (board flatness, lens model, focus), the larger std "
            "is reported")
    return result


INTRINSICS_COMPARED = ("fx", "fy", "cx", "cy")   # the parameters every fold has, whatever its distortion


def whole_procedure_intrinsics(views: Sequence[View], cov: np.ndarray, *, width: int, height: int,
                               config: IntrinsicsConfig) -> tuple[np.ndarray, dict | None]:
    """The whole-procedure jackknife of fx, fy, cx, cy: ``calibrate_intrinsics`` from scratch
    (without diagnostics) on the views minus each of ``leave_out_groups(n, whole_procedure_folds)``,
    and the reported covariance (P, P) from the model's ``cov`` (its first four rows fx fy cx cy):
    scaled to the jackknife where it is larger beyond what the folds explain. Returns the covariance
    and the record (None, and ``cov``, when fewer than three folds could be fitted)."""
    groups = leave_out_groups(len(views), config.whole_procedure_folds)
    fold_cfg = replace(config, diagnostics=False, whole_procedure_folds=0)
    estimates, refused = [], 0
    for g in groups:
        sub = [v for k, v in enumerate(views) if k not in g]
        try:
            cam = calibrate_intrinsics(sub, width=width, height=height, config=fold_cfg).camera
        except ValueError:
            refused += 1
            continue
        estimates.append([cam.fx, cam.fy, cam.cx, cam.cy])
    if len(estimates) < 3:
        return cov, None
    C_jk = jackknife_cov(np.array(estimates))
    C4, ratio, fail, bound = larger_where_beyond(cov[:4, :4], C_jk, len(estimates))
    scale = np.ones(len(cov))
    scale[:4] = np.where(fail, ratio, 1.0)
    names = INTRINSICS_COMPARED
    rec = {"std": dict(zip(names, np.sqrt(np.diag(C_jk)).tolist())),
           "model_std": dict(zip(names, np.sqrt(np.diag(cov[:4, :4])).tolist())),
           "std_ratio": dict(zip(names, ratio.tolist())), "bound_std_ratio": float(bound[0]),
           "inflated": [n for n, f in zip(names, fail) if f], "folds": len(estimates), "folds_refused": refused,
           "test": "per parameter, jackknife / model variance above the chi-square bound with folds - 1 degrees of "
                   "freedom (95 % over fx fy cx cy): the larger std is reported"}
    return (scale[:, None] * cov * scale[None, :] if fail.any() else cov), rec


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


REGION_NAMES = (("top-left corner", "top edge", "top-right corner"),
                ("left edge", "centre", "right edge"),
                ("bottom-left corner", "bottom edge", "bottom-right corner"))


def poorly_constrained_regions(uvs: Sequence[np.ndarray], width: int, height: int, *,
                               uncertainty_px: np.ndarray | None, cv_diff_px: np.ndarray | None,
                               warn_uncertainty_px: float, warn_cv_diff_px: float,
                               uncovered_fraction: float = 0.05) -> list[dict]:
    """Image regions (a 3 x 3 split: corners, edges, centre) where no corner was seen and the
    model is poorly determined.

    A map cell is "without corners" when its nearest observed corner is farther than
    ``uncovered_fraction`` of the image diagonal; a region is reported when, over its cells
    without corners, the projection uncertainty exceeds ``warn_uncertainty_px`` or the
    cross-validation diff exceeds ``warn_cv_diff_px``.

    Args:
        uvs: observed corners per view, each (M, 2) px.
        width, height: image size.
        uncertainty_px, cv_diff_px: (gh, gw) maps over ``grid_pixels`` (either may be None).

    Returns:
        one dict per region, worst first: ``region``, ``uncertainty_px`` and ``cv_diff_px`` (the
        largest value over its cells without corners, None without that map).
    """
    maps = [m for m in (uncertainty_px, cv_diff_px) if m is not None]
    if not maps or not uvs:
        return []
    gh, gw = maps[0].shape
    q = grid_pixels(width, height, (gw, gh)).reshape(-1, 2)
    from scipy.spatial import cKDTree
    dist, _ = cKDTree(np.concatenate([np.asarray(u, dtype=np.float64).reshape(-1, 2) for u in uvs])).query(q)
    bare = dist > uncovered_fraction * np.hypot(width, height)
    row = np.clip((q[:, 1] + 0.5) * 3 // height, 0, 2).astype(int)
    col = np.clip((q[:, 0] + 0.5) * 3 // width, 0, 2).astype(int)
    out = []
    for i in range(3):
        for j in range(3):
            cells = bare & (row == i) & (col == j)
            if not cells.any():
                continue
            worst = {}
            for key, m in (("uncertainty_px", uncertainty_px), ("cv_diff_px", cv_diff_px)):
                vals = None if m is None else m.reshape(-1)[cells]
                worst[key] = None if vals is None or not np.isfinite(vals).any() else float(np.nanmax(vals))
            u, c = worst["uncertainty_px"], worst["cv_diff_px"]
            if (u is not None and u > warn_uncertainty_px) or (c is not None and c > warn_cv_diff_px):
                out.append({"region": REGION_NAMES[i][j], **worst})
    return sorted(out, key=lambda r: -max(r["uncertainty_px"] or 0.0, r["cv_diff_px"] or 0.0))


def constraint_warnings(regions: list[dict], *, uncertainty_px: np.ndarray | None, cv_diff_px: np.ndarray | None,
                        warn_uncertainty_px: float, warn_cv_diff_px: float) -> list[str]:
    """Plain-language warnings from ``poorly_constrained_regions`` and the maps' medians."""
    out = []
    med_u = float(np.nanmedian(uncertainty_px)) if uncertainty_px is not None else 0.0
    med_c = float(np.nanmedian(cv_diff_px)) if cv_diff_px is not None else 0.0
    if med_u > warn_uncertainty_px or med_c > warn_cv_diff_px:
        out.append(f"the model is poorly constrained over most of the image (median projection uncertainty "
                   f"{med_u:.2f} px, median cross-validation diff {med_c:.2f} px): add views with the board tilted "
                   "(30-45 degrees) and closer, so that it fills more of the image")
    if regions:
        def value(r):
            parts = []
            if r["uncertainty_px"] is not None:
                parts.append(f"uncertainty up to {r['uncertainty_px']:.1f} px")
            if r["cv_diff_px"] is not None:
                parts.append(f"cross-validation diff up to {r['cv_diff_px']:.1f} px")
            return f"{r['region']} ({', '.join(parts)})"
        names = [r["region"] for r in regions]
        where = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
        out.append("poorly constrained where no corners were seen: " + "; ".join(value(r) for r in regions)
                   + f": add views with the board in the {where}")
    return out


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
    return ray_projection_difference(cam_a.unproject(q), q, cam_b, fit_rotation=fit_rotation).reshape(grid[1], grid[0])


def ray_projection_difference(d_cam: np.ndarray, uv: np.ndarray, camera: Camera, *,
                              fit_rotation: bool = True) -> np.ndarray:
    """``projection_difference`` for rays of any model (e.g. another tool's lens model): the
    pixel distance (N,) between ``uv`` (N, 2) and ``camera``'s projection of the directions
    ``d_cam`` (N, 3) that model gives them, after the best-fitting rotation; NaN where ``d_cam`` is."""
    d = np.asarray(d_cam, dtype=np.float64)
    q = np.asarray(uv, dtype=np.float64)
    ok = np.all(np.isfinite(d), axis=1)

    def err(rv):
        return (camera.project(d[ok] @ matrix_from_rotvec(rv).T) - q[ok]).reshape(-1)

    rv = np.zeros(3)
    if fit_rotation:
        rv = least_squares(lambda x: np.nan_to_num(err(x), nan=1e3), rv, method="lm").x
    diff = np.full(len(q), np.nan)
    diff[ok] = np.linalg.norm(camera.project(d[ok] @ matrix_from_rotvec(rv).T) - q[ok], axis=1)
    return diff


def cross_validation_diff(views: Sequence[View], width: int, height: int, model: str, terms: tuple[str, ...], *,
                          grid: tuple[int, int] = (32, 24), init=None) -> dict:
    """mrcal-style cross-validation: fit disjoint halves of the views, compare the two models."""
    halves = []
    for parity in (0, 1):
        idx = [i for i in range(len(views)) if i % 2 == parity]
        start = None if init is None else (init[0], [init[1][i] for i in idx])
        halves.append(_fit([views[i] for i in idx], width, height, model, terms, init=start).camera)
    cam_a, cam_b = halves
    diff = projection_difference(cam_a, cam_b, grid=grid)
    finite = diff[np.isfinite(diff)]
    return {"median_px": float(np.median(finite)), "p95_px": float(np.percentile(finite, 95)),
            "max_px": float(finite.max()), "map_px": diff}


def views_from_detections(detections: dict[str, Detection], object_points: np.ndarray) -> list[View]:
    """Views (board points + pixels) from detections, keyed by image name, in name order."""
    return [View(name, d.ids, object_points[d.ids], d.uv) for name, d in sorted(detections.items())]
