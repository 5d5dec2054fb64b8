"""Hand-eye calibration through the robot's kinematics, refined jointly with gtsam.

Modes and unknowns (``world`` = robot base, ``link`` = the link the camera or board rides on):

- ``eye-in-hand``: camera on the link, board fixed in the world. Unknown ``T_link_cam``
  (and the nuisance ``T_world_board``): ``T_cam_board_i = inv(T_link_cam) inv(T_world_link_i) T_world_board``.
- ``eye-to-hand``: camera fixed, board on the link. Unknown ``T_world_cam`` (and ``T_link_board``):
  ``T_cam_board_i = inv(T_world_cam) T_world_link_i T_link_board``.

Pipeline (``calibrate_handeye``): per-capture board pose by PnP (IPPE + LM through the full lens
model); every OpenCV closed form (``calibrateHandEye``: Tsai, Park, Horaud, Andreff, Daniilidis;
``calibrateRobotWorldHandEye``: Shah, Li), each checked for det(R) = +1 and scored by the
corner reprojection rms it leaves after fitting the nuisance pose (never by a truth we do not
have); the best one starts a gtsam Levenberg-Marquardt refinement of corner reprojection error
over the hand-eye transform, the nuisance pose and one pose prior per capture (from FK, with the
joint-encoder noise), optionally fx, fy, cx, cy; marginal covariances give the reported standard
deviations. Guards: too few captures, degenerate motion, outlier captures, convention errors
(wrong mode or link: no closed form fits), intrinsics inconsistent with the residuals.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import cv2
import numpy as np
from scipy.optimize import least_squares

from rigtools.camera import Camera
from rigtools.se3 import (compose, invert, make_transform, matrix_from_rotvec, rotation_angle,
                          rotvec_from_matrix, se3_exp, transform_points)

from .intrinsics import fit_pose

HandEyeMode = Literal["eye-in-hand", "eye-to-hand"]
HAND_EYE_METHODS = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
                    "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
                    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
ROBOT_WORLD_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
MIN_CAPTURES = 5


class HandEyeError(ValueError):
    """A hand-eye session that cannot give a trustworthy answer; the message says what to do."""


@dataclass(frozen=True)
class HandEyeConfig:
    """Settings of ``calibrate_handeye``.

    Attributes:
        prior_rot_rad, prior_trans_m: 1-sigma of each capture's link pose from FK (joint-encoder
            noise of ~1e-4 rad propagated to the Panda's flange: ~1.5e-4 rad, ~5e-5 m per axis).
        refine_intrinsics: also estimate fx, fy, cx, cy (distortion stays fixed).
        capture_outlier_factor: a capture whose rms exceeds this times the median is dropped.
        max_rms_px: above this final rms the session is refused as a convention/pairing error.
        min_rotation_deg: smallest useful rotation range and second-axis tilt.
    """

    prior_rot_rad: float = 1.5e-4
    prior_trans_m: float = 5e-5
    refine_intrinsics: bool = False
    capture_outlier_factor: float = 4.0
    max_rms_px: float = 3.0
    min_rotation_deg: float = 10.0


@dataclass(frozen=True, eq=False)
class Capture:
    """One capture: the link pose from FK and the target corners seen in its image."""

    name: str
    T_world_link: np.ndarray     # (4, 4)
    obj: np.ndarray              # (M, 3) board points
    uv: np.ndarray               # (M, 2) pixels


@dataclass(eq=False)
class HandEyeResult:
    mode: HandEyeMode
    T: np.ndarray                       # T_link_cam (eye-in-hand) or T_world_cam (eye-to-hand)
    T_nuisance: np.ndarray              # T_world_board (eye-in-hand) or T_link_board (eye-to-hand)
    camera: Camera                      # intrinsics used (refined if asked)
    covariance: np.ndarray              # (6, 6) over (rx ry rz tx ty tz), gtsam local coordinates of T
    method: str
    closed_forms: dict[str, dict]       # method -> {rms_px, ...} or {rejected: reason}
    rms_px: float
    per_capture_rms_px: dict[str, float]
    captures_used: list[str]
    captures_rejected: dict[str, str]
    warnings: list[str] = field(default_factory=list)
    intrinsics_std: dict[str, float] | None = None

    @property
    def std_deg_mm(self) -> dict[str, float]:
        """1-sigma per axis: rotation (deg, about the camera's axes), translation (mm, parent frame)."""
        s = np.sqrt(np.clip(np.diag(self.covariance), 0, None))
        R = self.T[:3, :3]
        cov_t_parent = R @ self.covariance[3:, 3:] @ R.T
        st = np.sqrt(np.clip(np.diag(cov_t_parent), 0, None))
        return {"rx_deg": float(np.rad2deg(s[0])), "ry_deg": float(np.rad2deg(s[1])), "rz_deg": float(np.rad2deg(s[2])),
                "tx_mm": float(st[0] * 1e3), "ty_mm": float(st[1] * 1e3), "tz_mm": float(st[2] * 1e3)}


# ---- the measurement model -------------------------------------------------------------------

def T_cam_board(mode: HandEyeMode, T: np.ndarray, T_nuisance: np.ndarray, T_world_link: np.ndarray) -> np.ndarray:
    """Board pose in the camera predicted by a hand-eye solution for one link pose."""
    if mode == "eye-in-hand":
        return compose(invert(T), invert(T_world_link), T_nuisance)
    return compose(invert(T), T_world_link, T_nuisance)


def reprojection(camera: Camera, mode, T, T_nuisance, captures) -> list[np.ndarray]:
    """Residuals (projected - observed, px) per capture."""
    return [camera.project(transform_points(T_cam_board(mode, T, T_nuisance, c.T_world_link), c.obj)) - c.uv
            for c in captures]


def _rms(r) -> float:
    r = np.concatenate(r) if isinstance(r, list) else r
    return float(np.sqrt(np.mean(np.sum(r**2, axis=-1))))


def fit_nuisance(camera, mode, T, captures, T0: np.ndarray) -> np.ndarray:
    """The board pose (world or link) that best fits the corners for a fixed hand-eye ``T``."""
    def fun(x):
        r = reprojection(camera, mode, T, T0 @ se3_exp(x), captures)  # (points behind the camera: NaN)
        out = np.concatenate(r).reshape(-1)
        return np.nan_to_num(out, nan=1e4)
    res = least_squares(fun, np.zeros(6), method="lm", xtol=1e-12, ftol=1e-12)
    return T0 @ se3_exp(res.x)


# ---- closed forms ------------------------------------------------------------------------------

def _rt(Ts):
    return [T[:3, :3] for T in Ts], [T[:3, 3].reshape(3, 1) for T in Ts]


def closed_forms(mode: HandEyeMode, T_world_link: list[np.ndarray], T_cam_board_meas: list[np.ndarray]
                 ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every OpenCV closed form: method -> (T, T_nuisance). Convention handled here, in one place.

    eye-in-hand: ``calibrateHandEye(gripper2base = T_world_link, target2cam = T_cam_board)`` gives
    cam2gripper = ``T_link_cam``. eye-to-hand: the same call with base2gripper =
    ``inv(T_world_link)`` gives cam2base = ``T_world_cam``. ``calibrateRobotWorldHandEye`` solves
    ``T_cam_board_i = X B_i Y``: eye-in-hand with B_i = inv(T_world_link_i) (X = inv(T_link_cam),
    Y = T_world_board); eye-to-hand with B_i = T_world_link_i (X = inv(T_world_cam), Y = T_link_board).
    """
    out = {}
    A = T_world_link if mode == "eye-in-hand" else [invert(T) for T in T_world_link]
    Rg, tg = _rt(A)
    Rc, tc = _rt(T_cam_board_meas)
    for name, flag in HAND_EYE_METHODS.items():
        try:
            R, t = cv2.calibrateHandEye(Rg, tg, Rc, tc, method=flag)
            out[name] = (make_transform(R, t.reshape(3)), None)
        except cv2.error as exc:
            out[name] = (None, f"OpenCV failed: {str(exc).splitlines()[-1]}")
    B = [invert(T) for T in T_world_link] if mode == "eye-in-hand" else T_world_link
    Rb, tb = _rt(B)
    for name, flag in ROBOT_WORLD_METHODS.items():
        try:
            # OpenCV: world2cam_i = gripper2cam . base2gripper_i . world2base, i.e. A_i = X B_i Y
            Ry, ty, Rx, tx = cv2.calibrateRobotWorldHandEye(Rc, tc, Rb, tb, method=flag)
            X = make_transform(Rx, tx.reshape(3))         # gripper2cam
            Y = invert(make_transform(Ry, ty.reshape(3)))  # base2world inverted -> world2base
            out[name] = (invert(X), Y)
        except cv2.error as exc:
            out[name] = (None, f"OpenCV failed: {str(exc).splitlines()[-1]}")
    return out


def _nuisance_guess(mode, T, T_world_link, T_cam_board_meas):
    """Average of the per-capture implied board poses (chordal mean of rotations)."""
    Ts = []
    for L, C in zip(T_world_link, T_cam_board_meas):
        Ts.append(compose(L, T, C) if mode == "eye-in-hand" else compose(invert(L), T, C))
    Ts = np.stack(Ts)
    U, _, Vt = np.linalg.svd(Ts[:, :3, :3].sum(0))
    R = U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    return make_transform(R, np.median(Ts[:, :3, 3], axis=0))


# ---- guards --------------------------------------------------------------------------------

def check_motion(T_world_link: list[np.ndarray], *, min_rotation_deg: float = 10.0) -> None:
    """Refuse sessions whose link motion cannot determine a hand-eye transform.

    Raises:
        HandEyeError: too few captures, tiny rotation range, or rotations about one axis only;
            the message says which motions to add.
    """
    n = len(T_world_link)
    if n < MIN_CAPTURES:
        raise HandEyeError(f"{n} usable captures; hand-eye needs at least {MIN_CAPTURES} (15-25 recommended), "
                           "with the link rotated about at least two different axes")
    R = np.stack([T[:3, :3] for T in T_world_link])
    rel = np.einsum("ji,njk->nik", R[0], R)               # R_0^T R_i: rotations in the first link frame
    angles = np.rad2deg(rotation_angle(rel))
    pair = [np.rad2deg(rotation_angle(R[i].T @ R[j])) for i in range(n) for j in range(i + 1, n)]
    if max(pair) < min_rotation_deg:
        raise HandEyeError(f"the link rotates by at most {max(pair):.1f} deg between captures; rotate it by "
                           f"{min_rotation_deg:g}-40 deg about two different axes (tilt the wrist, turn joint 7)")
    axes = []
    for i in range(n):
        for j in range(i + 1, n):
            D = R[i].T @ R[j]
            if np.rad2deg(rotation_angle(D)) > 0.5 * min_rotation_deg:
                rv = rotvec_from_matrix(R[i] @ D @ R[i].T)  # axis in the world frame
                axes.append(rv / np.linalg.norm(rv))
    axes = np.array(axes)
    # spread of rotation axes: the second singular value of the (sign-free) axis scatter
    s = np.linalg.svd(np.einsum("ni,nj->ij", axes, axes) / len(axes), compute_uv=False)
    tilt = np.rad2deg(np.arcsin(np.sqrt(np.clip(s[1] / max(s[0], 1e-12), 0, 1))))
    if s[1] < np.sin(np.deg2rad(min_rotation_deg)) ** 2 * s[0]:
        main = np.linalg.svd(axes)[2][0]
        raise HandEyeError(f"all rotations between captures are about one axis (about {np.round(main, 2).tolist()} in "
                           f"the world frame, spread {tilt:.1f} deg): the hand-eye translation along it is "
                           "undetermined; add captures rotated about a second axis (tilt the wrist with joints 5/6)")
    del angles


# ---- the gtsam refinement ------------------------------------------------------------------------

def _skew(p):
    """(N, 3) -> (N, 3, 3)."""
    S = np.zeros(p.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -p[..., 2], p[..., 1], -p[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = p[..., 2], -p[..., 1], p[..., 0]
    return S


def _pixel_jacobian(camera: Camera, p_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of camera points and d(uv)/d(p_cam) (N, 2, 3), distortion by central differences."""
    z = p_cam[:, 2:3]
    xy = p_cam[:, :2] / z
    h = 1e-7
    xd = camera.distort(xy)
    Jd = np.stack([(camera.distort(xy + [h, 0]) - camera.distort(xy - [h, 0])) / (2 * h),
                   (camera.distort(xy + [0, h]) - camera.distort(xy - [0, h])) / (2 * h)], axis=-1)  # (N, 2, 2)
    Jp = np.zeros((len(p_cam), 2, 3))
    Jp[:, 0, 0] = Jp[:, 1, 1] = 1 / z[:, 0]
    Jp[:, 0, 2] = -xy[:, 0] / z[:, 0]
    Jp[:, 1, 2] = -xy[:, 1] / z[:, 0]
    F = np.diag([camera.fx, camera.fy])
    uv = xd * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    return uv, F @ Jd @ Jp, xd


def _refine_gtsam(camera: Camera, mode: HandEyeMode, T0, N0, captures, cfg: HandEyeConfig, sigma_px: float):
    import gtsam

    X, Y = gtsam.symbol("x", 0), gtsam.symbol("y", 0)
    Kk = gtsam.symbol("k", 0)
    graph = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    values.insert(X, gtsam.Pose3(T0))
    values.insert(Y, gtsam.Pose3(N0))
    prior = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[cfg.prior_rot_rad] * 3, [cfg.prior_trans_m] * 3])
    if cfg.refine_intrinsics:
        values.insert(Kk, np.array([camera.fx, camera.fy, camera.cx, camera.cy]))

    def make_error(obs_uv, p_board, li):
        def error(this, v, H):
            T = v.atPose3(X).matrix()
            N = v.atPose3(Y).matrix()
            L = v.atPose3(this.keys()[2]).matrix()
            cam = camera
            if cfg.refine_intrinsics:
                k = v.atVector(Kk)
                cam = camera.with_intrinsics(K=np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]]))
            RN, tN, RL, tL, RT, tT = N[:3, :3], N[:3, 3], L[:3, :3], L[:3, 3], T[:3, :3], T[:3, 3]
            p_n = p_board @ RN.T + tN                                  # board -> nuisance parent
            if mode == "eye-in-hand":                                  # world -> link -> cam
                p_l = (p_n - tL) @ RL                                  # transformTo(L)
            else:                                                      # link -> world -> cam
                p_l = p_n @ RL.T + tL                                  # transformFrom(L)
            p_c = (p_l - tT) @ RT                                      # transformTo(T)
            uv, Jc, xd = _pixel_jacobian(cam, p_c)
            if H is not None:
                # right perturbations T Exp(xi), xi = (w, v) (gtsam's Pose3 convention)
                dT = np.concatenate([_skew(p_c), -np.broadcast_to(np.eye(3), p_c.shape + (3,))], axis=-1)
                dpl = RT.T                                             # d p_c / d p_l
                if mode == "eye-in-hand":
                    q = p_l
                    dL = np.concatenate([_skew(q), -np.broadcast_to(np.eye(3), q.shape + (3,))], axis=-1)
                    dpn = RL.T
                else:
                    q = p_n
                    dL = np.concatenate([-RL @ _skew(q), np.broadcast_to(RL, q.shape[:1] + (3, 3))], axis=-1)
                    dpn = RL
                dN = np.concatenate([-RN @ _skew(p_board), np.broadcast_to(RN, p_board.shape[:1] + (3, 3))], axis=-1)
                H[0] = np.asfortranarray((Jc @ dT).reshape(-1, 6))
                H[1] = np.asfortranarray((Jc @ dpl @ dpn @ dN).reshape(-1, 6))
                H[2] = np.asfortranarray((Jc @ dpl @ dL).reshape(-1, 6))
                if cfg.refine_intrinsics:
                    Jk = np.zeros((len(p_c), 2, 4))
                    Jk[:, 0, 0], Jk[:, 1, 1], Jk[:, 0, 2], Jk[:, 1, 3] = xd[:, 0], xd[:, 1], 1.0, 1.0
                    H[3] = np.asfortranarray(Jk.reshape(-1, 4))
            return (uv - obs_uv).reshape(-1)
        return error

    for i, c in enumerate(captures):
        Li = gtsam.symbol("l", i)
        values.insert(Li, gtsam.Pose3(c.T_world_link))
        graph.add(gtsam.PriorFactorPose3(Li, gtsam.Pose3(c.T_world_link), prior))
        keys = [X, Y, Li] + ([Kk] if cfg.refine_intrinsics else [])
        # Gaussian, not robust: a kernel on a whole capture's factor would down-weight every
        # capture and inflate the marginals; outlier captures are removed before this stage
        noise = gtsam.noiseModel.Isotropic.Sigma(2 * len(c.obj), sigma_px)
        graph.add(gtsam.CustomFactor(noise, keys, make_error(c.uv, c.obj, i)))
    if cfg.refine_intrinsics:
        # weak prior: the intrinsics calibration, loosely
        graph.add(gtsam.PriorFactorVector(Kk, np.array([camera.fx, camera.fy, camera.cx, camera.cy]),
                                          gtsam.noiseModel.Isotropic.Sigma(4, 0.05 * camera.fx)))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    marg = gtsam.Marginals(graph, result)
    T = result.atPose3(X).matrix()
    N = result.atPose3(Y).matrix()
    cov = marg.marginalCovariance(X)
    cam = camera
    kstd = None
    if cfg.refine_intrinsics:
        k = result.atVector(Kk)
        cam = camera.with_intrinsics(K=np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]]))
        kc = marg.marginalCovariance(Kk)
        kstd = dict(zip(("fx", "fy", "cx", "cy"), np.sqrt(np.diag(kc)).tolist()))
    links = [result.atPose3(gtsam.symbol("l", i)).matrix() for i in range(len(captures))]
    return T, N, cam, cov, kstd, links


# ---- the whole procedure ---------------------------------------------------------------------

def calibrate_handeye(camera: Camera, captures: list[Capture], *, mode: HandEyeMode,
                      config: HandEyeConfig = HandEyeConfig(), intrinsics_rms_px: float | None = None) -> HandEyeResult:
    """Hand-eye calibration (see the module docstring).

    Args:
        camera: intrinsics of the camera.
        captures: link poses (FK) with the corners seen at each.
        mode: ``eye-in-hand`` or ``eye-to-hand``.
        config: settings.
        intrinsics_rms_px: rms of the intrinsics calibration, to flag inconsistent intrinsics.

    Raises:
        HandEyeError: degenerate motion, too few captures, or no solution fits the corners
            (a convention or pairing error); the message says what to change.
    """
    if mode not in ("eye-in-hand", "eye-to-hand"):
        raise ValueError(f"mode must be eye-in-hand or eye-to-hand, got {mode!r}")
    captures = list(captures)
    rejected: dict[str, str] = {}
    check_motion([c.T_world_link for c in captures], min_rotation_deg=config.min_rotation_deg)
    meas = [make_transform(matrix_from_rotvec(p[:3]), p[3:]) for p in (fit_pose(camera, c.obj, c.uv) for c in captures)]
    links = [c.T_world_link for c in captures]
    captures_all = list(captures)

    def score_all(cands, mode):
        table, best = {}, None
        for name, (T, N) in cands.items():
            if T is None:
                table[name] = {"rejected": N}
                continue
            det = np.linalg.det(T[:3, :3])
            if not np.isfinite(T).all() or abs(det - 1) > 1e-6:
                table[name] = {"rejected": f"rotation has det {det:+.4f} (not a rotation)"}
                continue
            N = fit_nuisance(camera, mode, T, captures, N if N is not None else _nuisance_guess(mode, T, links, meas))
            rms = _rms(reprojection(camera, mode, T, N, captures))
            rms = rms if np.isfinite(rms) else float("inf")   # corners behind the camera
            table[name] = {"rms_px": rms}
            if best is None or rms < best[0]:
                best = (rms, name, T, N)
        return table, best

    meas_of = {c.name: m for c, m in zip(captures, meas)}
    n0 = len(captures)

    def solve(caps, mode_):
        return score_all(closed_forms(mode_, [c.T_world_link for c in caps], [meas_of[c.name] for c in caps]), mode_)

    # drop the worst capture while it stands far above the rest (mis-paired rows spoil every
    # closed form), at most a third of the session
    while True:
        table, best = solve(captures, mode)
        if best is None or not np.isfinite(best[0]):
            break
        per = np.array([_rms(r) for r in reprojection(camera, mode, best[2], best[3], captures)])
        med = float(np.median(per))
        w = int(np.argmax(per))
        if per[w] > max(config.capture_outlier_factor * med, 1.0) and len(captures) > MIN_CAPTURES \
                and len(rejected) < n0 // 3:
            rejected[captures[w].name] = (f"rms {per[w]:.2f} px is {per[w] / med:.1f}x the median capture "
                                          "(wrong joint row or a bad detection?)")
            captures = captures[:w] + captures[w + 1:]
            check_motion([c.T_world_link for c in captures], min_rotation_deg=config.min_rotation_deg)
            continue
        break
    if best is None or not np.isfinite(best[0]) or best[0] > config.max_rms_px:
        other = "eye-to-hand" if mode == "eye-in-hand" else "eye-in-hand"
        _, alt = solve(list(captures_all), other)
        hint = (f"; as {other} the corners fit with {alt[0]:.2f} px: use --mode {other}"
                if alt is not None and alt[0] <= config.max_rms_px else
                "; check --link, that each image is paired with its own joint row, and the joint units (rad)")
        got = "no closed form gave a rotation" if best is None else \
            f"the best closed form ({best[1]}) leaves {best[0]:.2f} px rms reprojection error" if np.isfinite(best[0]) \
            else "every closed form puts the target behind the camera"
        raise HandEyeError(f"{got} for {mode}{hint}")
    rms0, method, T, N = best
    r0 = np.concatenate(reprojection(camera, mode, T, N, captures))
    sigma_px = max(1.4826 * float(np.median(np.abs(r0))), 0.02)
    Tr, Nr, cam, cov, kstd, _ = _refine_gtsam(camera, mode, T, N, captures, config, sigma_px)
    resid = reprojection(cam, mode, Tr, Nr, captures)
    rms = _rms(resid)
    # a-posteriori variance factor: the pixel noise actually seen, not the one assumed
    sigma_post = np.sqrt(np.sum(np.concatenate(resid) ** 2) / max(2 * sum(len(c.obj) for c in captures) - 12, 1))
    cov = cov * max(sigma_post / sigma_px, 1.0) ** 2
    warnings = []
    if kstd is None:
        # the consistency check: would fx, fy, cx, cy move if they were free? (a 1 % focal error
        # barely raises the residuals but moves the translation by millimetres)
        check = HandEyeConfig(**{**config.__dict__, "refine_intrinsics": True})
        _, _, cam_free, _, kfree, _ = _refine_gtsam(camera, mode, Tr, Nr, captures, check, sigma_px)
        scale = max(sigma_post / sigma_px, 1.0)
        moved = {n: getattr(cam_free, n) - getattr(camera, n) for n in ("fx", "fy", "cx", "cy")}
        big = [n for n, d in moved.items() if abs(d) > 4 * kfree[n] * scale]
        if big:
            warnings.append(f"these images want {', '.join(f'{n} {moved[n]:+.2f} px' for n in big)} (more than "
                            "4 sigma): the intrinsics look inconsistent with the hand-eye data; refine them "
                            "(--refine-intrinsics) or recalibrate")
    if intrinsics_rms_px is not None and rms > 3 * max(intrinsics_rms_px, 0.05):
        warnings.append(f"hand-eye residuals ({rms:.2f} px rms) are {rms / intrinsics_rms_px:.1f}x the intrinsics "
                        "calibration's: the intrinsics look inconsistent with these images; refine them "
                        "(--refine-intrinsics) or recalibrate")
    if kstd is not None:
        moved = {n: (getattr(cam, n) - getattr(camera, n)) for n in ("fx", "fy", "cx", "cy")}
        big = [n for n, d in moved.items() if abs(d) > 3 * kstd[n]]
        if big:
            warnings.append(f"refining the intrinsics moved {', '.join(f'{n} by {moved[n]:+.2f} px' for n in big)} "
                            "(more than 3 sigma): the intrinsics calibration does not match these images")
    return HandEyeResult(mode=mode, T=Tr, T_nuisance=Nr, camera=cam, covariance=cov, method=method,
                         closed_forms=table, rms_px=rms,
                         per_capture_rms_px={c.name: _rms(r) for c, r in zip(captures, resid)},
                         captures_used=[c.name for c in captures], captures_rejected=rejected,
                         warnings=warnings, intrinsics_std=kstd)
