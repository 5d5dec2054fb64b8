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
deviations.

Noise model: the corner noise and the robot-pose prior are estimated from the session by variance
components (each group's sigma scaled by the square root of its squared whitened residuals over its
redundancy, iterated), with Huber weights per corner; the configured priors are floors. Each
capture is then left out in turn (noise model fixed, warm start) to predict it from its logged
pose: the leave-one-out error per capture (px and mm at the board) and the jackknife std.

Estimators (``HandEyeConfig.estimator``): ``errors-in-variables`` (the link poses free under the
learned prior: nearest the truth when the pose noise is as modelled) and ``reprojection`` (the
corners at the logged poses: the better predictor at noisy logged poses, cluster-robust sandwich
std); ``auto`` (default) chooses among both and every OpenCV closed form by paired leave-one-out
error; when others are tied with the best (within one paired standard error), their mean
(``TIED_MEAN``: chordal mean of the rotations, mean translation) scored by its own leave-one-out
and chosen when it is itself within the tie, else the tied one with the smallest spread
(``select_with_mean``, ``select_candidate``; the drifting Andreff and Li only as the lowest error),
so it cannot predict worse than the best closed form beyond one standard error on the session's own
leave-one-out, and the choice does not flip among the tied when a capture is left out. A rig's intrinsics covariance, when given, is
propagated into the reported covariance (``_intrinsics_term``).

Uncertainty of the whole procedure (``whole_procedure_jackknife``): the session refitted from
scratch (closed-form start, noise model, estimator choice: from the fold's own nested leave-one-out
when the session's choice is a near tie, ``near_tie``, unless the tied mean is chosen: then the
fold's mean of its tied members refitted on it) without each capture (or group); where
that spread exceeds the model's std beyond what the folds explain, the larger is reported, with a
warning (``honest_covariance``). Where the chosen fit has a noise model of its own (errors-in-variables,
reprojection, the joint offsets with or without the link origins) the bound is the jackknife's own distribution
under that model, linearised capture by capture (``gtsam_capture_scores``, ``JointOffsetFit.scores``,
``calib.uncertainty.jackknife_null``): with few captures and many unknowns the jackknife is biased
upward, so it is compared with its expectation, not with the model's variance; otherwise a chi-square
bound.

The given lens (``intrinsics_bias``): a distortion given wrong biases every capture alike, so no
jackknife sees it; fx, fy, cx, cy and k1 freed at the logged poses test it (k1's shift against its
bias-reduced cluster-robust std, Student's t), and when the data reject the given distortion the
calibration is redone with k1 and k2 where the corners put them, their jackknife covariance propagated
(``_refit_radial``; ``rejected_lens="inflate"``: the shift of the hand-eye that freeing k1 causes
is added to the reported covariance as a bias instead), with a warning.

The arm's kinematics (``fit_joint_offsets``, candidate ``KINEMATIC``): a real arm's joints sit a few
tenths of a degree off its nominal model, the same in every capture, so they bias T by an amount that
depends on the configurations and that no resampling of the captures sees. When the link poses come
from joints (each ``Capture`` with its FK Jacobian ``J_link_q``), T, the board pose and the constant
joint offsets the session can tell apart from the two transforms (``joint_offset_directions``: not the
Panda's joints 1 and 7) are fitted to the corners; ``auto`` takes that fit as one more candidate, by
the same paired leave-one-out, so it is reported only where it predicts left-out captures better, and
the offsets are reported with it (``HandEyeResult.joint_offsets``).

Guards: too few captures, degenerate motion, outlier captures, and convention errors (wrong mode,
inverted poses, pairing, units) told from real noise by what separates them: the board's pose in
its fixed frame scattering by tens of cm or degrees across captures, closed forms disagreeing and
returning reflections; a consistent session is accepted at any noise level, with a warning that
says how noisy. Symmetric checkerboards: ``resolve_symmetric_views``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Literal

import cv2
import numpy as np
from scipy.optimize import least_squares

from rigtools.camera import Camera
from rigtools.se3 import (compose, invert, make_transform, matrix_from_rotvec, rotation_angle,
                          rotvec_from_matrix, se3_exp, transform_points)

from .intrinsics import fit_pose, fit_T_cam_board
from .uncertainty import (LEVEL, CaptureScores, cluster_cov_cr2, jackknife_cov, jackknife_null, larger_where_beyond,
                          leave_out_groups, variance_component_bound, variance_component_lr, variance_components,
                          variance_ratio_bound)

HandEyeMode = Literal["eye-in-hand", "eye-to-hand"]
HAND_EYE_METHODS = {"tsai": cv2.CALIB_HAND_EYE_TSAI, "park": cv2.CALIB_HAND_EYE_PARK,
                    "horaud": cv2.CALIB_HAND_EYE_HORAUD, "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
                    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS}
ROBOT_WORLD_METHODS = {"shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH, "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI}
MIN_CAPTURES = 5
NOISY_SIGMA_PX = 0.5          # corner noise above this (or a robot-pose noise NOISY_PRIOR_FACTOR x the
NOISY_PRIOR_FACTOR = 5.0      # encoder floor) earns the "consistent but noisy" warning


class HandEyeError(ValueError):
    """A hand-eye session that cannot give a trustworthy answer; the message says what to do."""


class BoardScaleError(HandEyeError):
    """The target's size disagrees with the robot's motion beyond any print scaling (``board_scale``)."""


class SmallRotationError(HandEyeError):
    """The link barely rotates between captures (``check_motion``): also what a pose log's angles read
    in the wrong unit (radians as degrees) look like, so a caller that knows the unit can say so."""


class InconsistentSessionError(HandEyeError):
    """No consistent model fits the session (a convention, pairing, units, mode or clock error): a
    caller that paired images with the robot by time can add what it knows about the clock."""


@dataclass(frozen=True)
class HandEyeConfig:
    """Settings of ``calibrate_handeye``.

    Attributes:
        prior_rot_rad, prior_trans_m: 1-sigma of each capture's link pose from FK (joint-encoder
            noise of ~1e-4 rad propagated to the Panda's flange: ~1.5e-4 rad, ~5e-5 m per axis).
        refine_intrinsics: also estimate fx, fy, cx, cy (distortion stays fixed).
            With ``estimate_noise`` these are floors: the session's own robot-pose noise is estimated.
        capture_outlier_factor: a capture whose rms exceeds this times the median is dropped.
        min_rotation_deg: smallest useful rotation range and second-axis tilt.
        estimate_noise: estimate the corner noise and the robot-pose prior from the session
            (variance components) instead of assuming them.
        robust: Huber weights per corner (with ``estimate_noise``).
        noise_iterations: most re-estimations of the noise model.
        leave_one_out: refit without each capture to report its prediction error and the jackknife std.
        estimator: ``auto`` (default): the candidates are both estimators below and every valid
            OpenCV closed form, each with its leave-one-capture-out prediction; the lowest error
            wins, and when candidates are tied with it (within one standard error of the paired
            per-capture difference of squared px) their mean (``TIED_MEAN``) if its own
            leave-one-out is within that tie, else the tied one with the smallest spread at the
            board (``select_with_mean``; Andreff and Li, which drift on real data, only as the lowest);
            without a leave-one-out: ``errors-in-variables``.
            ``errors-in-variables``: the link poses are free under the learned
            prior and the covariance is gtsam's marginal (the most accurate against the truth on
            simulated sessions with real-robot pose noise, honest std on every real set);
            ``reprojection``: T and the board pose minimise the corner reprojection at the logged
            poses, with a cluster-robust sandwich covariance (captures as clusters): a
            lower held-out pixel error on the real KUKA and Doosan sessions, but 3x the error
            against the truth on simulated sessions with 2 mm / 0.3 deg pose noise (bench/RESULTS.md),
            where its held-out error ties the other's.
        whole_procedure_folds: the whole-procedure jackknife (``whole_procedure_jackknife``) leaves
            out each of at most this many groups of captures (one capture each for smaller sessions:
            the default leaves every capture of a 40-capture session out in turn) and refits
            everything from scratch; its spread is tested against the model's std and the larger is
            reported (``honest_covariance``). Folds that redo a near-tied choice (each about one
            calibration) are at most ``NESTED_FOLDS`` groups. 0: off (the model's std, unchecked).
        pose_noise: ``isotropic``: one variance component for the rotation axes of the robot-pose
            prior, one for the translation axes; ``per-axis``: one per axis (link frame).
        check_intrinsics: test the given lens distortion against the hand-eye data
            (``intrinsics_bias``; not when the intrinsics are refined here), with a warning when rejected.
        rejected_lens: what a rejected lens does. ``refit-radial``: the whole calibration is redone
            with the lens's k1, k2 where the hand-eye data put them (``_refit_radial``) and their
            covariance propagated like a given intrinsics covariance; the result's camera carries
            them (the rig written with it: T and the lens it was fitted with stay one pair). ``inflate``: T stays the given lens's and the bias estimate is added to its
            covariance (mean squared error; a bias that dominates then sits at about 1 std, so
            1-std intervals cover about half the time, bench/RESULTS.md session 15).
        joint_offsets: with ``auto`` and captures that carry their FK Jacobian (``Capture.J_link_q``:
            poses from joints), ``KINEMATIC`` (T with the arm's constant joint offsets freed,
            ``fit_joint_offsets``) is one more candidate, chosen like the others by leave-one-out.
        link_origins: whether that candidate fits the joint origins' translation errors too (captures
            with ``Capture.J_link_origins``), under a prior estimated from the session; when chosen, the
            rig written keeps them (``robot.origin_offsets_m``). ``auto`` (default): where the corners
            show link errors, by the likelihood-ratio test of their variance against none with each
            capture's pose noise in both (``fit_joint_offsets``'s ``origin_lr`` above
            ``variance_component_bound``, 95 %; its result is the rig's ``joint_offsets.link_error_test``);
            ``True``: always; ``False``: never.
    """

    prior_rot_rad: float = 1.5e-4
    prior_trans_m: float = 5e-5
    refine_intrinsics: bool = False
    capture_outlier_factor: float = 4.0
    min_rotation_deg: float = 10.0
    estimate_noise: bool = True
    robust: bool = True
    noise_iterations: int = 12
    leave_one_out: bool = True
    estimator: Literal["auto", "errors-in-variables", "reprojection"] = "auto"
    whole_procedure_folds: int = 40
    pose_noise: Literal["isotropic", "per-axis"] = "isotropic"
    check_intrinsics: bool = True
    rejected_lens: Literal["refit-radial", "inflate"] = "refit-radial"
    joint_offsets: bool = True
    link_origins: bool | Literal["auto"] = "auto"


@dataclass(frozen=True, eq=False)
class Capture:
    """One capture: the link pose from FK and the target corners seen in its image."""

    name: str
    T_world_link: np.ndarray     # (4, 4)
    obj: np.ndarray              # (M, 3) board points
    uv: np.ndarray               # (M, 2) pixels
    J_link_q: np.ndarray | None = None   # (6, J) FK's Jacobian at the logged joints (``Robot.body_jacobian``):
                                         # lets joint offsets be estimated (``KINEMATIC``); None from a pose log
    J_link_origins: np.ndarray | None = None   # (6, 3 J) FK's Jacobian wrt the joint origins' translations
                                               # (``Robot.origin_jacobian``): lets link errors be estimated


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
    noise: dict | None = None                   # the noise model used (estimated from the session)
    loo: dict | None = None                     # leave-one-capture-out prediction: rms_px, rms_mm, per_capture
    jackknife_std: dict[str, float] | None = None   # same keys as std_deg_mm, from the leave-one-out fits
    consistency: dict | None = None             # closed-form spread, board scatter and their limits
    estimator: str = "errors-in-variables"      # the candidate whose T these are ("closed-form tsai", ...)
    selection: dict | None = None               # estimator auto: every candidate's leave-one-out rms px, choice
    whole_procedure: dict | None = None         # whole-procedure jackknife and the test against the model's std
    intrinsics_bias: dict | None = None         # the test of the given intrinsics and the bias added (intrinsics_bias)
    joint_offsets: dict | None = None           # KINEMATIC's estimate: deg / std_deg per joint, used (chosen or not)

    def summary(self) -> dict:
        """The noise model, leave-one-out prediction and consistency, for a rig's calibration block."""
        out: dict = {"estimator": self.estimator}
        if self.selection is not None:
            out["estimator_selection"] = self.selection
        if self.noise is not None:
            out["noise_model"] = self.noise
        if self.loo is not None:
            out["leave_one_out"] = {"rms_px": self.loo["rms_px"], "rms_mm": self.loo["rms_mm"],
                                    "per_capture_px": {k: v["px"] for k, v in self.loo["per_capture"].items()},
                                    "per_capture_mm": {k: v["mm"] for k, v in self.loo["per_capture"].items()}}
        if self.jackknife_std is not None:
            out["jackknife_std"] = self.jackknife_std
        if self.whole_procedure is not None:
            out["whole_procedure_jackknife"] = self.whole_procedure
        if self.intrinsics_bias is not None:
            out["intrinsics_bias"] = self.intrinsics_bias
        if self.joint_offsets is not None:
            out["joint_offsets"] = self.joint_offsets
        out["std_source"] = self.std_source
        if self.consistency is not None:
            out["consistency"] = self.consistency
        return out

    @property
    def std_source(self) -> str:
        """Where the reported std comes from: ``model``, or the whole-procedure jackknife on some axes."""
        w = self.whole_procedure
        if w is None or not w["inflated"]:
            out = "model"
        elif w["model_std"] is None:
            out = "whole-procedure jackknife (a closed form has no noise model)"
        else:
            out = ("model, raised to the whole-procedure jackknife"
                   + (" (less its expected excess under the model)" if "expected_std_ratio" in w else "")
                   + " on " + ", ".join(a.split("_")[0] for a in w["inflated"]))
        b = self.intrinsics_bias
        if b is not None and b.get("refit"):
            out += ", with the lens's k1, k2 refitted (the given distortion rejected) and their std propagated"
            if b["after_refit"] is not None and b["after_refit"]["rejected"]:
                out += ", plus the refitted intrinsics' bias"
        elif b is not None and b["rejected"]:
            out += ", plus the given intrinsics' bias"
        return out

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
    p = [transform_points(T_cam_board(mode, T, T_nuisance, c.T_world_link), c.obj) for c in captures]
    if not p:
        return []
    uv = camera.project(np.concatenate(p))          # one projection call for the whole session
    split = np.cumsum([len(x) for x in p])[:-1]
    return [u - c.uv for u, c in zip(np.split(uv, split), captures)]


def _rms(r) -> float:
    r = np.concatenate(r) if isinstance(r, list) else r
    return float(np.sqrt(np.mean(np.sum(r**2, axis=-1))))


def fit_nuisance(camera, mode, T, captures, T0: np.ndarray, *, max_points: int = 48) -> np.ndarray:
    """The board pose (world or link) that best fits the corners for a fixed hand-eye ``T``
    (at most ``max_points`` evenly spread corners per capture: 6 unknowns, and it only scores and
    starts; the refinement uses every corner)."""
    def thin(c):
        k = max(1, int(np.ceil(len(c.obj) / max_points)))
        return c if k == 1 else replace(c, obj=c.obj[::k], uv=c.uv[::k])
    captures = [thin(c) for c in captures]
    # T_cam_board_i = A_i @ N in both modes (A_i = inv(T) inv(L_i) or inv(T) L_i): one batched
    # transform of every corner per evaluation
    A = np.stack([T_cam_board(mode, T, np.eye(4), c.T_world_link) for c in captures])
    idx = np.concatenate([np.full(len(c.obj), i) for i, c in enumerate(captures)])
    obj = np.concatenate([c.obj for c in captures])
    uv = np.concatenate([c.uv for c in captures])
    RA, tA = A[idx, :3, :3], A[idx, :3, 3]

    def fun(x):
        N = T0 @ se3_exp(x)
        p = np.einsum("nij,nj->ni", RA, obj @ N[:3, :3].T + N[:3, 3]) + tA
        out = (camera.project(p) - uv).reshape(-1)       # (points behind the camera: NaN)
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
        raise SmallRotationError(f"the link rotates by at most {max(pair):.1f} deg between captures; rotate it by "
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


def _pixel_jacobian(camera: Camera, p_cam: np.ndarray, *, jacobian: bool = True
                    ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Pixels of camera points (N, 2), d(uv)/d(p_cam) (N, 2, 3) (distortion by central differences,
    the five distortions in one batched call; None without ``jacobian``: gtsam's error-only
    evaluations) and the distorted normalised coordinates (N, 2)."""
    z = p_cam[:, 2:3]
    xy = p_cam[:, :2] / z
    F = [camera.fx, camera.fy]
    if not jacobian:
        xd = camera.distort(xy)
        return xd * F + [camera.cx, camera.cy], None, xd
    h = 1e-7
    xd, xp, xm, yp, ym = camera.distort(np.stack([xy, xy + [h, 0], xy - [h, 0], xy + [0, h], xy - [0, h]]))  # (5, N, 2)
    Jd = np.stack([(xp - xm) / (2 * h), (yp - ym) / (2 * h)], axis=-1)                                       # (N, 2, 2)
    Jp = np.zeros((len(p_cam), 2, 3))
    Jp[:, 0, 0] = Jp[:, 1, 1] = 1 / z[:, 0]
    Jp[:, 0, 2] = -xy[:, 0] / z[:, 0]
    Jp[:, 1, 2] = -xy[:, 1] / z[:, 0]
    uv = xd * F + [camera.cx, camera.cy]
    return uv, np.diag(F) @ Jd @ Jp, xd


@dataclass(frozen=True)
class NoiseModel:
    """The noise of a session, as estimated from it (or assumed).

    Attributes:
        sigma_px: 1-sigma of a corner coordinate (px).
        prior_rot_rad, prior_trans_m: 1-sigma per axis of each capture's link pose about the logged one.
        corner_weights: per capture, (M,) robust (Huber) weights of its corners in [0, 1].
    """

    sigma_px: float
    prior_rot_rad: float
    prior_trans_m: float
    corner_weights: tuple[np.ndarray, ...]
    prior_axis: tuple[float, ...] | None = None

    @property
    def prior_sigmas(self) -> np.ndarray:
        """(6,) 1-sigma of the link-pose prior per axis (rx ry rz in rad, tx ty tz in m, link frame)."""
        if self.prior_axis is not None:
            return np.asarray(self.prior_axis, dtype=float)
        return np.r_[[self.prior_rot_rad] * 3, [self.prior_trans_m] * 3]


def _graph(camera: Camera, mode: HandEyeMode, captures, cfg: HandEyeConfig, noise: NoiseModel):
    """The factor graph: one reprojection factor per capture (corner rows scaled by the square root of
    their robust weight), one pose prior per capture, optionally a weak prior on fx fy cx cy."""
    import gtsam

    X, Y, Kk = gtsam.symbol("x", 0), gtsam.symbol("y", 0), gtsam.symbol("k", 0)
    graph = gtsam.NonlinearFactorGraph()
    prior = gtsam.noiseModel.Diagonal.Sigmas(noise.prior_sigmas)

    def make_error(obs_uv, p_board, sw):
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
            uv, Jc, xd = _pixel_jacobian(cam, p_c, jacobian=H is not None)
            if H is not None:
                Jc = Jc * sw[:, None, None]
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
                    H[3] = np.asfortranarray((Jk * sw[:, None, None]).reshape(-1, 4))
            return ((uv - obs_uv) * sw[:, None]).reshape(-1)
        return error

    for i, c in enumerate(captures):
        Li = gtsam.symbol("l", i)
        graph.add(gtsam.PriorFactorPose3(Li, gtsam.Pose3(c.T_world_link), prior))
        keys = [X, Y, Li] + ([Kk] if cfg.refine_intrinsics else [])
        # robust per corner through its weight (iteratively reweighted, as gtsam's robust models
        # do), not a kernel on the whole capture's factor, which would down-weight whole captures
        pix = gtsam.noiseModel.Isotropic.Sigma(2 * len(c.obj), noise.sigma_px)
        graph.add(gtsam.CustomFactor(pix, keys, make_error(c.uv, c.obj, np.sqrt(noise.corner_weights[i]))))
    if cfg.refine_intrinsics:
        # weak prior: the intrinsics calibration, loosely
        graph.add(gtsam.PriorFactorVector(Kk, np.array([camera.fx, camera.fy, camera.cx, camera.cy]),
                                          gtsam.noiseModel.Isotropic.Sigma(4, 0.05 * camera.fx)))
    return graph


def _values(T, N, links, camera, cfg):
    import gtsam

    values = gtsam.Values()
    values.insert(gtsam.symbol("x", 0), gtsam.Pose3(T))
    values.insert(gtsam.symbol("y", 0), gtsam.Pose3(N))
    for i, L in enumerate(links):
        values.insert(gtsam.symbol("l", i), gtsam.Pose3(L))
    if cfg.refine_intrinsics:
        values.insert(gtsam.symbol("k", 0), np.array([camera.fx, camera.fy, camera.cx, camera.cy]))
    return values


def _optimize(graph, values):
    import gtsam

    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(100)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    return gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()


def _unpack(result, camera, captures, cfg):
    import gtsam

    T = result.atPose3(gtsam.symbol("x", 0)).matrix()
    N = result.atPose3(gtsam.symbol("y", 0)).matrix()
    cam = camera
    if cfg.refine_intrinsics:
        k = result.atVector(gtsam.symbol("k", 0))
        cam = camera.with_intrinsics(K=np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]]))
    links = [result.atPose3(gtsam.symbol("l", i)).matrix() for i in range(len(captures))]
    return T, N, cam, links


def _redundancy(graph, result, captures) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per factor-row group (pixels, prior rotation, prior translation): sum of squared whitened
    residuals and redundancy (rows minus the trace of the hat matrix), from the whitened Jacobian."""
    lin = graph.linearize(result)
    A, b = lin.jacobian()
    # hat-matrix diagonal h = diag(A (A^T A)^-1 A^T); A is sparse (a row touches X, Y and one link pose)
    from scipy.sparse import csr_matrix
    As = csr_matrix(A)
    M = np.linalg.inv((As.T @ As).toarray())
    h = np.asarray(As.multiply(As @ M).sum(axis=1)).ravel()
    group = np.empty(len(b), dtype=int)
    row = 0
    for c in captures:                              # factor order: prior (6 rows), pixels (2M rows)
        group[row:row + 6] = np.arange(1, 7)        # one group per prior axis: rx ry rz tx ty tz
        row += 6
        group[row:row + 2 * len(c.obj)] = 0
        row += 2 * len(c.obj)
    group[row:] = 7                                 # the intrinsics prior, if any
    sq = np.array([np.sum(b[group == g] ** 2) for g in range(7)])
    red = np.array([np.sum(group == g) - np.sum(h[group == g]) for g in range(7)])
    return sq, red, b


def _noise_model(sigma_px: float, axis: np.ndarray, weights) -> NoiseModel:
    """A noise model from per-axis prior sigmas (6,); its scalar rotation / translation sigmas
    are the rms over the three axes of each."""
    axis = np.asarray(axis, dtype=float)
    return NoiseModel(sigma_px, float(np.sqrt(np.mean(axis[:3] ** 2))), float(np.sqrt(np.mean(axis[3:] ** 2))),
                      weights, tuple(axis.tolist()))


HUBER_K = 2.5   # corners whose residual norm exceeds this many sigma get weight k / (r / sigma)


def _corner_sigma_px(uv_residuals: np.ndarray) -> float:
    """Per-coordinate corner noise from (M, 2) residuals: the median residual norm over 1.1774 (a 2-D
    Gaussian's median radius in sigmas), at least ``MIN_SIGMA_PX``."""
    return max(float(np.median(np.linalg.norm(uv_residuals, axis=1))) / 1.1774, MIN_SIGMA_PX)


def _huber_weights(u: np.ndarray) -> np.ndarray:
    """Huber weights of residual norms ``u`` in units of sigma (NaN: a corner that did not project)."""
    u = np.nan_to_num(u, nan=1e6)
    return np.where(u <= HUBER_K, 1.0, HUBER_K / np.maximum(u, 1e-12))


def _corner_weights(camera, mode, T, N, links, captures, sigma_px) -> tuple[np.ndarray, ...]:
    out = []
    for c, L in zip(captures, links):
        r = np.linalg.norm(camera.project(transform_points(T_cam_board(mode, T, N, L), c.obj)) - c.uv, axis=1)
        out.append(_huber_weights(r / sigma_px))
    return tuple(out)


def _refine_gtsam(camera: Camera, mode: HandEyeMode, T0, N0, captures, cfg: HandEyeConfig, sigma_px: float, *,
                  estimate_noise: bool = True, noise: NoiseModel | None = None,
                  init_links: list[np.ndarray] | None = None, marginals: bool = True):
    """Joint refinement; with ``estimate_noise`` the corner sigma and the link-pose prior are
    re-estimated from the session (variance components: each group's sigma scaled by its reduced
    chi-square, squared whitened residuals over redundancy) with Huber weights per corner,
    iterated to a fixed point. The configured priors are floors (encoder noise is never less)."""
    import gtsam

    if noise is None:
        noise = NoiseModel(sigma_px, cfg.prior_rot_rad, cfg.prior_trans_m,
                           tuple(np.ones(len(c.obj)) for c in captures))
    values = _values(T0, N0, init_links if init_links is not None else [c.T_world_link for c in captures],
                     camera, cfg)
    result, graph = values, None
    for _ in range(cfg.noise_iterations if estimate_noise else 1):
        graph = _graph(camera, mode, captures, cfg, noise)
        result = _optimize(graph, result)
        if not estimate_noise:
            break
        T, N, cam, links = _unpack(result, camera, captures, cfg)
        sq, red, _ = _redundancy(graph, result, captures)
        old = noise.prior_sigmas
        floor = np.r_[[cfg.prior_rot_rad] * 3, [cfg.prior_trans_m] * 3]
        if cfg.pose_noise == "per-axis":            # a variance component per axis of the link pose
            f = np.sqrt(sq[1:7] / np.maximum(red[1:7], 1e-9))
            axis = np.where(red[1:7] > 0.5, np.maximum(old * f, floor), old)
        else:                                       # one for rotation, one for translation
            s2 = [np.sum(sq[1:4]), np.sum(sq[4:7])]
            r2 = [np.sum(red[1:4]), np.sum(red[4:7])]
            f = np.sqrt(np.array(s2) / np.maximum(r2, 1e-9))
            axis = np.where(np.repeat(r2, 3) > 0.5, np.maximum(old * np.repeat(f, 3), floor), old)
        sigma_new = max(noise.sigma_px * float(np.sqrt(sq[0] / max(red[0], 1e-9))), MIN_SIGMA_PX)
        new = _noise_model(sigma_new, axis, _corner_weights(cam, mode, T, N, links, captures, sigma_new)
                           if cfg.robust else noise.corner_weights)
        change = max(abs(np.log(new.sigma_px / noise.sigma_px)), float(np.max(np.abs(np.log(axis / old)))))
        noise = new
        if change < 0.01:
            graph = _graph(camera, mode, captures, cfg, noise)
            result = _optimize(graph, result)
            break
    else:
        if estimate_noise:
            graph = _graph(camera, mode, captures, cfg, noise)
            result = _optimize(graph, result)
    T, N, cam, links = _unpack(result, camera, captures, cfg)
    if not marginals:
        return T, N, cam, None, None, links, noise
    marg = gtsam.Marginals(graph, result)
    cov = marg.marginalCovariance(gtsam.symbol("x", 0))
    kstd = None
    if cfg.refine_intrinsics:
        kc = marg.marginalCovariance(gtsam.symbol("k", 0))
        kstd = dict(zip(("fx", "fy", "cx", "cy"), np.sqrt(np.diag(kc)).tolist()))
    return T, N, cam, cov, kstd, links, noise


def _linearized(camera: Camera, mode: HandEyeMode, captures, cfg: HandEyeConfig, noise: NoiseModel, T, N, links,
                cam: Camera) -> tuple[np.ndarray, np.ndarray]:
    """``_graph``'s whitened Jacobian (R, 12 + 6 n [+ 4]) and residual (R,) at T, N, the link poses and
    ``cam``'s intrinsics; columns x, y, then each capture's link pose, then the intrinsics (if refined)."""
    import gtsam

    graph = _graph(camera, mode, captures, cfg, noise)
    values = _values(T, N, links, camera, cfg)
    if cfg.refine_intrinsics:
        values.update(gtsam.symbol("k", 0), np.array([cam.fx, cam.fy, cam.cx, cam.cy]))
    ordering = gtsam.Ordering()
    keys = [gtsam.symbol("x", 0), gtsam.symbol("y", 0)] + [gtsam.symbol("l", i) for i in range(len(captures))]
    keys += [gtsam.symbol("k", 0)] if cfg.refine_intrinsics else []
    for k in keys:
        ordering.push_back(k)
    return graph.linearize(values).jacobian(ordering)


def _capture_rows(captures) -> list[tuple[int, int]]:
    """Each capture's rows of ``_graph`` (its pose prior, 6 rows, then its corners, 2 M)."""
    edges = np.cumsum([0] + [6 + 2 * len(c.obj) for c in captures])
    return list(zip(edges[:-1].tolist(), edges[1:].tolist()))


def gtsam_capture_scores(camera: Camera, mode: HandEyeMode, captures, cfg: HandEyeConfig, fit: tuple, *,
                         noise_of_data: NoiseModel | None = None) -> CaptureScores:
    """``CaptureScores`` of a fit of ``_graph`` (``fit``: ``_fit_candidates``' tuple of errors-in-variables or
    reprojection: T, N, camera, ..., link poses, noise model), each capture's link pose profiled out (it
    touches only that capture's rows: its Schur complement); parameters T, the board pose (and the
    intrinsics). Rows whitened by the fit's noise model, so under it each score's covariance is its ``H``.

    ``noise_of_data``: the scores' covariance under another noise model of the data than the fit's own (the
    session's learned one, for reprojection, whose link-pose priors sit at the encoder floors): each capture's
    profiled score is ``P_i e_i`` (``P_i = A_s^T - W (A_l^T A_l)^-1 A_l^T``, ``e_i`` its whitened rows), and
    under it the prior rows' variance is the ratio of the two models' pose variances per axis (the link pose's
    deviation from the logged one is the data's pose noise), the corner rows' the ratio of their corner
    variances (the fit's Huber weights kept on both: a corner the two models weight differently is treated as the
    fit weights it); ``P_i P_i^T = H_i`` when the two models agree."""
    T, N, cam, _, _, links, noise = fit
    A, _ = _linearized(camera, mode, captures, cfg, noise, T, N, links, cam)
    n = len(captures)
    shared = np.r_[np.arange(12), np.arange(12 + 6 * n, A.shape[1])]
    rows = _capture_rows(captures)
    H, B = [], []
    for i, (a, b) in enumerate(rows):
        As, Al = A[a:b][:, shared], A[a:b, 12 + 6 * i:18 + 6 * i]
        W = As.T @ Al
        H.append(As.T @ As - W @ np.linalg.solve(Al.T @ Al, W.T))
        if noise_of_data is not None:
            Pi = As.T - W @ np.linalg.solve(Al.T @ Al, Al.T)                         # (P, rows of capture i)
            v = np.r_[(noise_of_data.prior_sigmas / noise.prior_sigmas) ** 2,
                      np.full(b - a - 6, (noise_of_data.sigma_px / noise.sigma_px) ** 2)]
            B.append((Pi * v) @ Pi.T)
    end = rows[-1][1]
    Hp = A[end:][:, shared].T @ A[end:][:, shared]
    H = np.stack(H)
    return CaptureScores(H, np.stack(B) if B else H, Hp, Hp)


def _fit_at_logged_poses(camera: Camera, mode: HandEyeMode, T0, N0, captures, cfg: HandEyeConfig,
                         learned: NoiseModel, init_links):
    """The ``reprojection`` estimator: corner reprojection at the logged poses (the link-pose priors
    at their encoder floors, corner sigma and Huber weights from its own residuals), and its
    covariance from the session's own residuals, captures as clusters (the cluster-robust sandwich
    ``M^-1 (sum_i s_i s_i^T) M^-1 n / (n - 1)``, ``s_i`` the gradient of capture i's whitened rows:
    the infinitesimal jackknife). A model sandwich under the learned noise (corner rows with the
    learned corner noise, prior rows with the learned iid robot-pose noise) was 5x the jackknife
    on the Doosan session, whose pose errors are not iid per axis; the cluster form assumes only
    that captures are independent.

    ``learned`` is kept for the callers (the noise model reported is the session's)."""
    del learned
    T, N, links = T0, N0, init_links
    noise = None
    for _ in range(3):
        r = np.concatenate(reprojection(camera, mode, T, N, captures))
        sigma = _corner_sigma_px(r)
        w = _corner_weights(camera, mode, T, N, [c.T_world_link for c in captures], captures, sigma) \
            if cfg.robust else tuple(np.ones(len(c.obj)) for c in captures)
        noise = NoiseModel(sigma, cfg.prior_rot_rad, cfg.prior_trans_m, w)
        T, N, cam, _, _, links, _ = _refine_gtsam(camera, mode, T, N, captures, cfg, sigma, estimate_noise=False,
                                                  noise=noise, init_links=links, marginals=False)
    A, b = _linearized(camera, mode, captures, cfg, noise, T, N, links, cam)
    from scipy.sparse import csr_matrix
    As = csr_matrix(A)
    Minv = np.linalg.inv((As.T @ As).toarray())
    S = np.zeros((len(captures), A.shape[1]))
    for i, (row, end) in enumerate(_capture_rows(captures)):
        S[i] = As[row:end].T @ b[row:end]
    n = len(captures)
    C = Minv @ (S.T @ S) @ Minv * n / max(n - 1, 1)
    kstd = None
    if cfg.refine_intrinsics:
        kstd = dict(zip(("fx", "fy", "cx", "cy"), np.sqrt(np.diag(C)[-4:]).tolist()))
    return T, N, cam, C[:6, :6], kstd, links, noise


# ---- symmetric boards ------------------------------------------------------------------------

def relative_angles_deg(Rs: np.ndarray) -> np.ndarray:
    """(n, 3, 3) rotations -> (n, n) angle of R_i^T R_j in degrees (the same as of R_i R_j^T)."""
    return np.rad2deg(rotation_angle(np.einsum("nji,mjk->nmik", Rs, Rs)))


def resolve_symmetric_views(camera: Camera, captures: list[Capture], *, centre: np.ndarray, tol_deg: float = 2.0,
                            margin_deg: float = 10.0) -> tuple[list[Capture], list[str]]:
    """Fix the corner order of each view of a 180-degree symmetric board from the robot's motion.

    A detector returns either order for such a board: the board pose it implies is the true one or
    the true one turned by 180 degrees about the board normal through ``centre``. Between two
    captures, the rotation angle of the board's motion seen by the camera equals the link's, in
    either mode and whatever the hand-eye transform; turning one view of the pair changes it. Each
    pair whose one order matches within ``tol_deg`` while the other misses by ``margin_deg`` says
    whether the two views have the same order; the orders follow through these pairs from the
    first view.

    Args:
        camera: intrinsics (for the per-view board poses).
        captures: the captures, corners in the detector's order.
        centre: (3,) the board's centre of symmetry (board frame).

    Returns:
        The captures with the corner order fixed (the first view's order is kept: a global turn is
        absorbed by the board pose), and the names of the views whose order was reversed.

    Raises:
        HandEyeError: some views cannot be tied to the others by an unambiguous pair, or the
            pairs contradict each other; the message names the views.
    """
    n = len(captures)
    if n < 2:
        return list(captures), []
    centre = np.asarray(centre, dtype=np.float64)
    flipped_obj = [np.c_[2 * centre[:2] - c.obj[:, :2], c.obj[:, 2]] for c in captures]
    Rc = np.stack([matrix_from_rotvec(fit_pose(camera, c.obj, c.uv)[:3]) for c in captures])
    F = np.diag([-1.0, -1.0, 1.0])                   # 180 deg about the board normal
    link = relative_angles_deg(np.stack([c.T_world_link[:3, :3] for c in captures]))
    same = relative_angles_deg(Rc)
    # pose of view j with its order reversed: R_c_j F
    other = np.rad2deg(rotation_angle(np.einsum("nji,mjk->nmik", Rc, Rc @ F)))
    e_same, e_other = np.abs(same - link), np.abs(other - link)
    rel = np.full((n, n), -1)                        # 0 same order, 1 opposite, -1 undecided
    rel[(e_same < tol_deg) & (e_other > margin_deg)] = 0
    rel[(e_other < tol_deg) & (e_same > margin_deg)] = 1
    np.fill_diagonal(rel, -1)
    label = np.full(n, -1)
    label[0] = 0
    stack, conflicts = [0], []
    while stack:
        i = stack.pop()
        for j in np.nonzero(rel[i] >= 0)[0]:
            want = label[i] ^ rel[i, j]
            if label[j] < 0:
                label[j] = want
                stack.append(j)
            elif label[j] != want:
                conflicts.append((captures[i].name, captures[j].name))
    loose = [captures[k].name for k in np.nonzero(label < 0)[0]]
    if loose:
        raise HandEyeError(f"the board is 180-degree symmetric and the robot's motion does not fix the corner order of "
                           f"{', '.join(loose)} (no capture pair whose rotation angle matches the link's for one order "
                           f"only); remove them, add captures rotated by 20-60 deg from them, or use an asymmetric "
                           "target")
    if conflicts:
        a, b = conflicts[0]
        raise HandEyeError(f"the board is 180-degree symmetric and the captures disagree on its corner order "
                           f"({len(conflicts)} contradicting pairs, e.g. {a} and {b}): a capture paired with the "
                           "wrong pose, or poses of another link")
    out, names = [], []
    for k, c in enumerate(captures):
        if label[k] == 1:
            out.append(replace(c, obj=flipped_obj[k]))
            names.append(c.name)
        else:
            out.append(c)
    return out, names


# ---- consistency: real noise or a convention error? -----------------------------------------

CONSISTENT_FORMS = ("tsai", "park", "horaud", "daniilidis", "shah")   # Andreff and Li drift on real data
SCATTER_LIMIT_DEG = 2.0       # board-in-world rotation scatter beyond this: not robot noise (real: 0.05-0.6)
SCATTER_LIMIT_MM = 50.0       # ... translation scatter (plus SCATTER_LIMIT_FRACTION of the board distance)
SCATTER_LIMIT_FRACTION = 0.05
MIN_SIGMA_PX = 0.02


def _chordal_mean(Rs: np.ndarray) -> np.ndarray:
    U, _, Vt = np.linalg.svd(Rs.sum(0))
    return U @ np.diag([1, 1, np.sign(np.linalg.det(U @ Vt))]) @ Vt


def board_scatter(mode: HandEyeMode, T: np.ndarray, T_world_link, T_cam_board_meas) -> tuple[float, float]:
    """How much the board pose implied by each capture (through ``T``) scatters: rms translation (mm)
    about the median and rms rotation angle (deg) about the chordal mean."""
    Ts = np.stack([compose(L, T, C) if mode == "eye-in-hand" else compose(invert(L), T, C)
                   for L, C in zip(T_world_link, T_cam_board_meas)])
    d = Ts[:, :3, 3] - np.median(Ts[:, :3, 3], axis=0)
    R = _chordal_mean(Ts[:, :3, :3])
    ang = rotation_angle(np.einsum("ji,njk->nik", R, Ts[:, :3, :3]))
    return float(1e3 * np.sqrt(np.mean(np.sum(d**2, axis=1)))), float(np.rad2deg(np.sqrt(np.mean(ang**2))))


BOARD_SCALE_REFUSE = 0.10    # |scale - 1| beyond this (and the test) is a wrong size in the target file, not a
                             # print: fit-to-page between A4 and Letter scales a board by 3-6 %
BOARD_SCALE_LEVEL = 0.99     # two-sided level of its test: the jackknife's std runs small with 8-15 captures (the
                             # statistic's sd 1.13 on simulated sessions with a right board), so 0.95 warned on 1 in 13


def board_scale(mode: HandEyeMode, T: np.ndarray, T_world_link, T_cam_board_meas) -> dict:
    """The board's size as the robot's motion measures it, relative to the target's.

    The board poses ``T_cam_board_meas`` (PnP on the target's object points) scale with the size the
    target file gives; the link poses are metric. With ``T``'s rotation held, every capture's
    translation is linear in ``lambda`` (the true size over the given one), T's translation and the
    board pose's, solved by least squares: eye-in-hand ``lambda R_L R t_C + R_L t - t_board = -t_L``,
    eye-to-hand ``lambda R t_C + t - R_L t_board = t_L`` (3 rows per capture). Its std is the delete-one
    jackknife over captures; ``t`` is (lambda - 1) / std, tested two-sided at ``BOARD_SCALE_LEVEL`` against
    Student's t with n - 1 degrees of freedom.

    Returns:
        ``{"scale": lambda, "std": its jackknife std, "t": the statistic, "bound": the quantile, "shift_mm":
        |lambda - 1| times the median camera-board distance (about what a wrong size moves T's translation),
        "significant": bool}``; scale NaN with fewer than 3 captures.
    """
    from scipy.stats import t as student_t

    n = len(T_world_link)
    if n < 3:
        return {"scale": float("nan"), "std": float("nan"), "t": 0.0, "bound": float("inf"), "shift_mm": 0.0,
                "significant": False}
    R = np.asarray(T)[:3, :3]
    A = np.zeros((n, 3, 7))
    b = np.zeros((n, 3))
    for i, (L, C) in enumerate(zip(T_world_link, T_cam_board_meas)):
        RL, tL, tC = L[:3, :3], L[:3, 3], C[:3, 3]
        if mode == "eye-in-hand":
            A[i, :, 0], A[i, :, 1:4], A[i, :, 4:], b[i] = RL @ R @ tC, RL, -np.eye(3), -tL
        else:
            A[i, :, 0], A[i, :, 1:4], A[i, :, 4:], b[i] = R @ tC, np.eye(3), -RL, tL

    def solve(keep):
        return float(np.linalg.lstsq(A[keep].reshape(-1, 7), b[keep].reshape(-1), rcond=None)[0][0])

    lam = solve(np.arange(n))
    std = float(np.sqrt(jackknife_cov(np.array([[solve(np.r_[0:i, i + 1:n])] for i in range(n)]))[0, 0]))
    stat = (lam - 1.0) / std if std > 0 else (0.0 if lam == 1.0 else float("inf"))
    bound = float(student_t.ppf(1 - (1 - BOARD_SCALE_LEVEL) / 2, n - 1))
    dist_mm = 1e3 * float(np.median([np.linalg.norm(C[:3, 3]) for C in T_cam_board_meas]))
    return {"scale": lam, "std": std, "t": float(stat), "bound": bound, "shift_mm": abs(lam - 1.0) * dist_mm,
            "significant": bool(abs(stat) > bound)}


def _board_scale_refusal(camera: Camera, mode: HandEyeMode, captures, meas, T: np.ndarray, *,
                         confirm: bool = False) -> BoardScaleError | None:
    """The refusal of a target whose size is wrong beyond any print scaling (``board_scale`` significant
    and more than ``BOARD_SCALE_REFUSE`` from 1, T's rotation from a closed form), else None. ``confirm``
    (a session no model fits): only when the session fits (``diagnose``'s consistency) with the board
    at the measured size, so that a convention error is not reported as a size error."""
    bs = board_scale(mode, T, [c.T_world_link for c in captures], meas)
    if not (bs["significant"] and abs(bs["scale"] - 1.0) > BOARD_SCALE_REFUSE):
        return None
    if confirm:
        lam = bs["scale"]
        rescaled = [replace(c, obj=c.obj * lam) for c in captures]
        meas_rescaled = [make_transform(C[:3, :3], lam * C[:3, 3]) for C in meas]
        if not diagnose(camera, mode, rescaled, meas_rescaled)["consistent"]:
            return None
    return BoardScaleError(
        f"{_board_scale_message(bs)}: the target's square size is wrong by {100 * (bs['scale'] - 1):+.0f} % "
        f"(more than any print scaling), or the poses are in other units (--units); the hand-eye translation "
        f"would be off by about {bs['shift_mm']:.0f} mm. Measure the printed squares and fix the target file")


def _board_scale_message(bs: dict) -> str:
    return (f"the robot's motion measures the board at {bs['scale']:.4f} +- {bs['std']:.4f} of the target's size "
            f"({bs['t']:+.1f} std from 1, beyond the {BOARD_SCALE_LEVEL:.0%} bound {bs['bound']:.2f})")


def closed_form_spread(forms: dict) -> tuple[float, float]:
    """Largest distance (mm) and rotation angle (deg) of a consistent closed form from their median."""
    Ts = [T for name, (T, _) in forms.items() if name in CONSISTENT_FORMS and T is not None
          and np.isfinite(T).all() and abs(np.linalg.det(T[:3, :3]) - 1) < 1e-6]
    if len(Ts) < 2:
        return float("inf"), float("inf")
    Ts = np.stack(Ts)
    d = np.linalg.norm(Ts[:, :3, 3] - np.median(Ts[:, :3, 3], axis=0), axis=1)
    R = _chordal_mean(Ts[:, :3, :3])
    return float(1e3 * d.max()), float(np.rad2deg(rotation_angle(np.einsum("ji,njk->nik", R, Ts[:, :3, :3])).max()))


def motion_angle_mismatch_deg(T_world_link, T_cam_board_meas) -> np.ndarray:
    """Per capture, the median over the others of |rotation angle of the board's motion in the
    camera - that of the link's| (deg): near zero for a consistent session whatever the mode,
    inversion or hand-eye transform; large for a capture paired with the wrong pose."""
    a = relative_angles_deg(np.stack([L[:3, :3] for L in T_world_link]))
    b = relative_angles_deg(np.stack([C[:3, :3] for C in T_cam_board_meas]))
    e = np.abs(a - b)
    np.fill_diagonal(e, np.nan)
    return np.nanmedian(e, axis=1)


def diagnose(camera: Camera, mode: HandEyeMode, captures, meas, *, max_points: int = 48) -> dict:
    """Closed forms (``fits``: method -> (T, T_nuisance) of each valid one, the nuisance fitted), the
    best one's rms, and what tells a convention error from noise."""
    links = [c.T_world_link for c in captures]
    forms = closed_forms(mode, links, meas)
    table, best, fits = {}, None, {}
    for name, (T, N) in forms.items():
        if T is None:
            table[name] = {"rejected": N}
            continue
        det = np.linalg.det(T[:3, :3])
        if not np.isfinite(T).all() or abs(det - 1) > 1e-6:
            table[name] = {"rejected": f"rotation has det {det:+.4f} (not a rotation)"}
            continue
        N = fit_nuisance(camera, mode, T, captures, N if N is not None else _nuisance_guess(mode, T, links, meas),
                         max_points=max_points)
        rms = _rms(reprojection(camera, mode, T, N, captures))
        rms = rms if np.isfinite(rms) else float("inf")   # corners behind the camera
        table[name] = {"rms_px": rms}
        fits[name] = (T, N)
        if best is None or rms < best[0]:
            best = (rms, name, T, N)
    dets = [v["rejected"] for v in table.values() if "det" in v.get("rejected", "")]
    out = {"table": table, "best": best, "det_failures": len(dets), "fits": fits}
    out["spread_mm"], out["spread_deg"] = closed_form_spread(forms)
    if best is not None:
        out["scatter_mm"], out["scatter_deg"] = board_scatter(mode, best[2], links, meas)
    else:
        out["scatter_mm"] = out["scatter_deg"] = float("inf")
    dist = float(np.median([np.linalg.norm(C[:3, 3]) for C in meas]))
    out["scatter_limit_mm"] = SCATTER_LIMIT_MM + SCATTER_LIMIT_FRACTION * 1e3 * dist
    out["consistent"] = bool(best is not None and np.isfinite(best[0]) and out["scatter_deg"] <= SCATTER_LIMIT_DEG
                             and out["scatter_mm"] <= out["scatter_limit_mm"])
    return out


def _inverted(captures):
    return [Capture(c.name, invert(c.T_world_link), c.obj, c.uv) for c in captures]


def _describe(d: dict, mode: str) -> str:
    best = d["best"]
    cf = (f"the closed forms disagree by {d['spread_mm']:.0f} mm / {d['spread_deg']:.0f} deg"
          if np.isfinite(d["spread_mm"]) else "fewer than two closed forms gave a rotation")
    dets = f", {d['det_failures']} returned a reflection (det -1)" if d["det_failures"] else ""
    sc = (f"the board's pose in the {'world' if mode == 'eye-in-hand' else 'link'} frame scatters by "
          f"{d['scatter_mm']:.0f} mm / {d['scatter_deg']:.1f} deg across captures" if np.isfinite(d["scatter_mm"])
          else "no closed form fits")
    rms = f"; best closed form {best[1]} leaves {best[0]:.1f} px" if best is not None and np.isfinite(best[0]) else ""
    return f"{cf}{dets}; {sc} (robot noise gives a few mm and < 1 deg){rms}"


# ---- leave one capture out -------------------------------------------------------------------

AXES = ("rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm")


def _predict(camera: Camera, mode: HandEyeMode, T, N, c: Capture, meas_c: np.ndarray) -> dict:
    """A capture predicted from its logged pose by a solution (T, N): rms px over its corners and rms
    mm of its board corners (predicted board pose against the PnP one, in the camera)."""
    Tcb = T_cam_board(mode, T, N, c.T_world_link)
    r = camera.project(transform_points(Tcb, c.obj)) - c.uv
    d = transform_points(Tcb, c.obj) - transform_points(meas_c, c.obj)
    return {"px": _rms(r), "mm": float(1e3 * np.sqrt(np.mean(np.sum(d**2, axis=1))))}


def _theta(T_ref: np.ndarray, T: np.ndarray) -> np.ndarray:
    """(6,) ``T`` about ``T_ref``: rotation (deg, about T_ref's axes), translation (mm, parent frame)."""
    return np.r_[np.rad2deg(rotvec_from_matrix(T_ref[:3, :3].T @ T[:3, :3])), 1e3 * (T[:3, 3] - T_ref[:3, 3])]


def _std_dict(cov_deg_mm: np.ndarray) -> dict[str, float]:
    return dict(zip(AXES, np.sqrt(np.clip(np.diag(cov_deg_mm), 0, None)).tolist()))


def _loo_summary(per: dict, thetas: list) -> tuple[dict, dict]:
    """The leave-one-out record (rms px / mm over the left-out captures, per capture, the (n, 6)
    estimates) and the jackknife std (``AXES``)."""
    px = np.array([v["px"] for v in per.values()])
    mm = np.array([v["mm"] for v in per.values()])
    worst = max(per, key=lambda k: per[k]["px"])
    loo = {"rms_px": float(np.sqrt(np.mean(px**2))), "rms_mm": float(np.sqrt(np.mean(mm**2))),
           "median_px": float(np.median(px)), "worst": worst, "per_capture": per, "thetas": np.array(thetas)}
    return loo, _std_dict(jackknife_cov(np.array(thetas)))


def _leave_one_out(camera, mode, T, N, links, captures, meas, cfg, noise: NoiseModel) -> tuple[dict, dict]:
    """Refit without each capture (noise model fixed at the session's, warm start), predict the
    left-out capture from its logged pose (``_predict``). Also the jackknife std of ``T``."""
    per, thetas = {}, []
    for i, c in enumerate(captures):
        keep = [k for k in range(len(captures)) if k != i]
        sub = [captures[k] for k in keep]
        nz = NoiseModel(noise.sigma_px, noise.prior_rot_rad, noise.prior_trans_m,
                        tuple(noise.corner_weights[k] for k in keep), noise.prior_axis)
        Ti, Ni, cam_i, _, _, _, _ = _refine_gtsam(camera, mode, T, N, sub, cfg, noise.sigma_px, estimate_noise=False,
                                                  noise=nz, init_links=[links[k] for k in keep], marginals=False)
        per[c.name] = _predict(cam_i, mode, Ti, Ni, c, meas[i])
        thetas.append(_theta(T, Ti))
    return _loo_summary(per, thetas)


LOO_NUISANCE_POINTS = 24    # corners per capture for a closed form's board pose in the leave-one-out folds
FOLD_START_POINTS = 16      # ... for scoring the closed forms as starts inside a whole-procedure fold


def _closed_form_leave_one_out(camera, mode, T_ref: dict, captures, meas) -> dict[str, tuple[dict, dict]]:
    """Each closed form of ``T_ref`` (method -> its T on the whole session) refitted from scratch
    without each capture (the closed form, then the nuisance pose fitted to the other captures'
    corners, as ``diagnose`` scores them) and predicting it: method -> (leave-one-out, jackknife std).
    A method that fails or returns a reflection on any fold is left out."""
    per = {m: {} for m in T_ref}
    thetas = {m: [] for m in T_ref}
    for i, c in enumerate(captures):
        sub = captures[:i] + captures[i + 1:]
        msub = meas[:i] + meas[i + 1:]
        links = [x.T_world_link for x in sub]
        forms = closed_forms(mode, links, msub)
        for m in list(per):
            T, N = forms[m]
            if T is None or not np.isfinite(T).all() or abs(np.linalg.det(T[:3, :3]) - 1) > 1e-6:
                del per[m]
                continue
            N = fit_nuisance(camera, mode, T, sub, N if N is not None else _nuisance_guess(mode, T, links, msub),
                             max_points=LOO_NUISANCE_POINTS)
            per[m][c.name] = _predict(camera, mode, T, N, c, meas[i])
            thetas[m].append(_theta(T_ref[m], T))
    return {m: _loo_summary(per[m], thetas[m]) for m in per}


def _intrinsics_term(camera: Camera, mode: HandEyeMode, T, N, captures, cfg: HandEyeConfig, noise: NoiseModel,
                     links, names: list[str], matrix: np.ndarray,
                     refit: Callable[[Camera], np.ndarray] | None = None) -> tuple[np.ndarray, list[str]]:
    """(6, 6) covariance of ``T`` (gtsam local coordinates) from the intrinsics' own uncertainty,
    ``G S G^T`` with ``G = dT / d(intrinsics)`` by central differences of warm-started refits at
    +-1 sigma of each parameter (noise model fixed), and the parameter names used. ``refit``: the chosen
    fit's own T at a camera (default: the errors-in-variables graph at ``noise``, ``links``); the joint-offset
    fit passes its own, whose offsets and link origins absorb part of a lens change that the nominal arm's
    graph puts into T (on 20 simulated sessions with every error the reported std covered 82 % of true errors at
    1 std with the graph's term, 72 % with the fit's own; bench/RESULTS.md, session 18)."""
    import gtsam

    if refit is None:
        def refit(cam):
            return _refine_gtsam(cam, mode, T, N, captures, cfg, noise.sigma_px, estimate_noise=False, noise=noise,
                                 init_links=links, marginals=False)[0]

    S = np.asarray(matrix, dtype=np.float64)
    idx, cols = [], []
    for j, n in enumerate(names):
        if n in ("fx", "fy", "cx", "cy") or (n.startswith("dist") and n[4:].isdigit()
                                             and int(n[4:]) < len(camera.dist)):
            idx.append(j)
            cols.append(n)
    if not idx:
        return np.zeros((6, 6)), []
    S = S[np.ix_(idx, idx)]
    base = gtsam.Pose3(T)
    G = np.zeros((6, len(cols)))
    for j, n in enumerate(cols):
        h = float(np.sqrt(max(S[j, j], 0.0)))
        if h == 0:
            continue
        xi = []
        for sign in (1.0, -1.0):
            K, dist = camera.K.copy(), np.array(camera.dist, dtype=np.float64)
            if n in ("fx", "fy", "cx", "cy"):
                r, c = {"fx": (0, 0), "fy": (1, 1), "cx": (0, 2), "cy": (1, 2)}[n]
                K[r, c] += sign * h
            else:
                dist[int(n[4:])] += sign * h
            xi.append(gtsam.Pose3.Logmap(base.between(gtsam.Pose3(refit(camera.with_intrinsics(K=K, dist=dist))))))
        G[:, j] = (xi[0] - xi[1]) / (2 * h)
    return G @ S @ G.T, cols


ESTIMATORS = ("errors-in-variables", "reprojection")
CLOSED_FORM = "closed-form "    # candidate names of the closed forms: "closed-form tsai", ...


def spread_at_board_mm(cov_deg_mm: np.ndarray, distance_mm: float) -> float:
    """One number for a (6, 6) covariance over ``AXES``: the rms displacement it implies at the board,
    sqrt(trace of the translation part + trace of the rotation part (rad^2) x distance^2) in mm."""
    c = np.asarray(cov_deg_mm)
    return float(np.sqrt(np.trace(c[3:, 3:]) + np.trace(c[:3, :3]) * np.deg2rad(1.0) ** 2 * distance_mm**2))


def _drifting(candidate: str) -> bool:
    """A closed form outside ``CONSISTENT_FORMS`` (Andreff, Li: they drift on real data)."""
    return candidate.startswith(CLOSED_FORM) and candidate[len(CLOSED_FORM):] not in CONSISTENT_FORMS


def _paired_se(d: np.ndarray) -> float:
    """The standard error of the mean of paired differences ``d`` (per capture), 0 with one."""
    return float(np.std(d, ddof=1) / np.sqrt(len(d))) if len(d) > 1 else 0.0


def select_candidate(loos: dict[str, dict], spreads: dict[str, float], *, fallback: str = "errors-in-variables"
                     ) -> tuple[str, dict | None]:
    """``auto``: the candidate (the two estimators and the closed forms) with the lowest
    leave-one-capture-out error (mean squared px over the captures), unless another is tied with it
    (mean paired per-capture difference of squared px within one standard error of that
    difference), then the tied one with the smallest ``spreads`` (its spread at the board, mm:
    the estimate that moves least when captures are left out), a closed form outside
    ``CONSISTENT_FORMS`` being eligible only as the lowest. Truth-free; the captures compared
    are those every candidate predicted. Returns the choice and what it was based on (``fallback``
    and None without a leave-one-out)."""
    if not loos:
        return fallback, None
    names = sorted(set.intersection(*(set(v["per_capture"]) for v in loos.values())))
    e = {k: np.array([v["per_capture"][n]["px"] ** 2 for n in names]) for k, v in loos.items()}
    best = min(e, key=lambda k: float(np.mean(e[k])))
    paired = {}
    for k in e:
        d = e[k] - e[best]
        se = _paired_se(d)
        paired[k] = {"mean_diff_px2": float(np.mean(d)), "se_px2": se}
    tied = [k for k in e if paired[k]["mean_diff_px2"] <= paired[k]["se_px2"]]
    # a drifting closed form (Andreff's and Li's linear translation) may win on error, never on spread:
    # stable but biased, its small spread would take the tie-break exactly where leaving a capture out
    # pulls it into the tie (kuka_1: 1.15 SE worse on the session, chosen in 6 of 30 leave-one-out
    # reruns, the only loss to a closed form beyond one SE; bench/RESULTS.md, issue 22)
    ties = [k for k in tied if k == best or not _drifting(k)]
    chosen = min(ties, key=lambda k: (spreads.get(k, np.inf), k != best))
    info = {"chosen": chosen, "best_leave_one_out": best, "ties": ties,
            "tied_not_eligible": [k for k in tied if k not in ties],
            "rule": "lowest leave-one-capture-out error; among candidates within one paired standard error of it "
                    "(drifting closed forms, Andreff and Li, only when lowest), the smallest spread at the board",
            "leave_one_out_rms_px": {k: float(np.sqrt(np.mean(v))) for k, v in e.items()},
            "paired_vs_best": paired, "spread_at_board_mm": {k: float(spreads[k]) for k in e if k in spreads}}
    if set(ESTIMATORS) <= set(e):       # the previous rule's statistic, kept for old readers
        d = e["errors-in-variables"] - e["reprojection"]
        se = _paired_se(d)
        info["z"] = float(np.mean(d) / se) if se > 0 else 0.0
    return chosen, info


TIED_MEAN = "tied mean"     # candidate name: the mean of the candidates tied with the best (``choose``)


def mean_transform(Ts) -> np.ndarray:
    """(4, 4) mean of rigid transforms: chordal mean of the rotations, arithmetic mean of the translations."""
    Ts = np.stack(list(Ts))
    return make_transform(_chordal_mean(Ts[:, :3, :3]), Ts[:, :3, 3].mean(0))


def _from_theta(T_ref: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """The inverse of ``_theta``: the transform at (6,) ``theta`` (deg, mm) about ``T_ref``."""
    return make_transform(T_ref[:3, :3] @ matrix_from_rotvec(np.deg2rad(theta[:3])), T_ref[:3, 3] + 1e-3 * theta[3:])


def tied_mean_leave_one_out(camera: Camera, mode: HandEyeMode, members: dict[str, np.ndarray],
                            loos: dict[str, dict], captures, meas) -> tuple[np.ndarray, dict]:
    """The mean (``mean_transform``) of the candidates ``members`` (name -> its T on ``captures``) and its
    leave-one-capture-out computed as every closed form's: without capture i, the mean of the members'
    own fits without i (their leave-one-out estimates, ``loos[name]["thetas"][i]`` about their T), the
    board pose fitted to the other captures' corners, capture i predicted from its logged pose.
    Returns (T, leave-one-out record as ``_loo_summary``'s, with the jackknife std)."""
    T = mean_transform(members.values())
    per, thetas = {}, []
    for i, c in enumerate(captures):
        Ti = mean_transform(_from_theta(Tm, loos[m]["thetas"][i]) for m, Tm in members.items())
        sub, msub = captures[:i] + captures[i + 1:], meas[:i] + meas[i + 1:]
        Ni = fit_nuisance(camera, mode, Ti, sub, _nuisance_guess(mode, Ti, [x.T_world_link for x in sub], msub),
                          max_points=LOO_NUISANCE_POINTS)
        per[c.name] = _predict(camera, mode, Ti, Ni, c, meas[i])
        thetas.append(_theta(T, Ti))
    return T, _loo_summary(per, thetas)


def select_with_mean(loos: dict[str, dict], spreads: dict[str, float],
                     mean_loo: Callable[[list[str]], dict | None] | None = None, *,
                     fallback: str = "errors-in-variables") -> tuple[str, dict | None]:
    """``auto``'s choice: ``select_candidate``; then, when two or more candidates are tied with the
    best (its ``ties``; not ``KINEMATIC``, whose T is for the arm with its joint offsets), their mean
    (``TIED_MEAN``; ``mean_loo(members)`` gives its leave-one-out
    record, computed as every closed form's: ``tied_mean_leave_one_out``) is one more candidate,
    compared with the best the same way (paired per-capture difference of squared px and its SE),
    and chosen when it is itself within that tie; otherwise the spread tie-break's choice stands.

    Why average instead of breaking the tie: the candidates in a tie are those the session's data
    cannot tell apart, and picking one of them by any further statistic (the jackknife spread is
    dominated by the few high-influence captures) makes the choice flip when such a capture is left
    out; the flipped choice predicts that capture worse, a selection cost that held-out error pays
    (issue 22: kuka_1, kuka_3, bench/RESULTS.md). The mean does not flip: a change of the tie's
    membership moves it by 1/m of one member's offset, not the whole distance between two members.
    And near the solutions the predicted corners are nearly affine in T (the board pose refitted, also
    nearly affine), so per capture the mean's squared error is at most the members' mean squared
    error less their spread about it (Jensen): it is within the tie whenever the members are, up to
    the nonlinearity, which the check on its own leave-one-out catches. Without ``mean_loo`` (or with
    fewer than two tied) this is ``select_candidate``.

    ``KINEMATIC`` (the arm's joint offsets freed: five more unknowns, and a rig that carries them) is
    not one of these: the choice above is made among the nominal arm's candidates, and the joint-offset
    fit replaces it only when it predicts the left-out captures better beyond one paired standard error
    of the difference from that choice (``joint_offsets_vs_choice``); a tie keeps the nominal arm."""
    kin = loos.get(KINEMATIC)
    loos = {k: v for k, v in loos.items() if k != KINEMATIC}
    chosen, info, chosen_loo = _select_nominal(loos, spreads, mean_loo, fallback=fallback)
    if kin is None or info is None or chosen_loo is None:
        return chosen, info
    names = sorted(set(kin["per_capture"]) & set(chosen_loo["per_capture"]))
    e = np.array([kin["per_capture"][n]["px"] ** 2 for n in names])
    d = e - np.array([chosen_loo["per_capture"][n]["px"] ** 2 for n in names])
    se = _paired_se(d)
    info["leave_one_out_rms_px"][KINEMATIC] = float(np.sqrt(np.mean(e)))
    info["joint_offsets_vs_choice"] = {"against": chosen, "mean_diff_px2": float(np.mean(d)), "se_px2": se,
                                       "rule": "the joint offsets replace the choice when their paired mean "
                                               "difference of squared px is below minus one standard error"}
    if float(np.mean(d)) < -se:
        info["nominal_choice"] = chosen
        chosen = info["chosen"] = KINEMATIC
    return chosen, info


def _select_nominal(loos, spreads, mean_loo, *, fallback):
    """``select_with_mean``'s choice among the nominal arm's candidates: (choice, info, its leave-one-out
    record or None)."""
    chosen, info = select_candidate(loos, spreads, fallback=fallback)
    if info is None:
        return chosen, info, None
    members = list(info["ties"])
    if mean_loo is None or len(members) < 2:
        return chosen, info, loos.get(chosen)
    m = mean_loo(members)
    if m is None:
        return chosen, info, loos.get(chosen)
    names = sorted(set.intersection(*(set(v["per_capture"]) for v in (*loos.values(), m))))
    best = info["best_leave_one_out"]
    e = np.array([m["per_capture"][n]["px"] ** 2 for n in names])
    d = e - np.array([loos[best]["per_capture"][n]["px"] ** 2 for n in names])
    se = _paired_se(d)
    info["paired_vs_best"][TIED_MEAN] = {"mean_diff_px2": float(np.mean(d)), "se_px2": se}
    info["leave_one_out_rms_px"][TIED_MEAN] = float(np.sqrt(np.mean(e)))
    info["tied_mean"] = {"members": members, "tie_break_choice": chosen}
    info["rule"] = ("lowest leave-one-capture-out error; when other candidates are within one paired standard error "
                    "of it (drifting closed forms, Andreff and Li, only when lowest), their mean (chordal mean of the "
                    "rotations, mean translation) if its own leave-one-out is within that tie, else the tied one with "
                    "the smallest spread at the board")
    if float(np.mean(d)) <= se:
        info["ties"] = [*info["ties"], TIED_MEAN]
        chosen = info["chosen"] = TIED_MEAN
    return chosen, info, (m if chosen == TIED_MEAN else loos.get(chosen))


def choose(camera: Camera, mode: HandEyeMode, captures, meas, loos: dict[str, tuple[dict, dict]],
           spreads: dict[str, float], cands: dict[str, tuple], *, fallback: str = "errors-in-variables"
           ) -> tuple[str, dict | None]:
    """``select_with_mean`` on ``candidate_leave_one_out``'s ``loos`` and ``spreads`` of ``cands``
    (``_fit_candidates``), the tied mean's leave-one-out by ``tied_mean_leave_one_out`` over the members
    that predict through ``camera`` (with ``refine_intrinsics`` the estimators have their own). When
    the mean is chosen it is added to ``cands`` (its board pose fitted to every capture; no covariance
    of its own: its jackknife is) and to ``loos``."""
    made = {}

    def mean_loo(members):
        ok = [k for k in members if k in cands and np.array_equal(cands[k][2].K, camera.K)
              and np.array_equal(cands[k][2].dist, camera.dist)]
        if len(ok) < 2:
            return None
        made["T"], made["loo"] = tied_mean_leave_one_out(camera, mode, {k: cands[k][0] for k in ok},
                                                         {k: loos[k][0] for k in ok}, captures, meas)
        return made["loo"][0]

    chosen, info = select_with_mean({k: v[0] for k, v in loos.items()}, spreads, mean_loo, fallback=fallback)
    if chosen == TIED_MEAN:
        T = made["T"]
        N = fit_nuisance(camera, mode, T, captures, _nuisance_guess(mode, T, [c.T_world_link for c in captures], meas))
        cands[TIED_MEAN] = (T, N, camera, None, None, None, None)
        loos[TIED_MEAN] = made["loo"]
    return chosen, info


def _fit_candidates(camera: Camera, mode: HandEyeMode, captures, config: HandEyeConfig, d: dict, *,
                    marginals: bool, noise0: NoiseModel | None = None,
                    extras: dict | None = None) -> dict[str, tuple]:
    """Every candidate fitted on ``captures`` from the best closed form of ``diagnose``'s ``d``:
    name -> (T, N, camera, covariance or None, intrinsics std or None, link poses or None, noise or
    None). The estimators of ``config.estimator`` (both for ``auto``), and for ``auto`` every valid
    closed form (``CLOSED_FORM + method``, no covariance of its own), and ``KINEMATIC`` where the
    captures allow it (``can_fit_joint_offsets``; its link poses: the corrected ones; its
    ``JointOffsetFit`` in ``extras``). ``noise0``: where the noise model's estimation starts
    (default: the configured priors and the closed form's residuals). ``marginals=False`` (a fold's refit,
    which needs only the estimates): no covariances (errors-in-variables' None, the joint offsets' NaN)."""
    _, _, T, N = d["best"]
    r0 = np.concatenate(reprojection(camera, mode, T, N, captures))
    sigma_px = max(1.4826 * float(np.median(np.abs(r0))), MIN_SIGMA_PX)
    Tr, Nr, cam, cov, kstd, links_ref, noise = _refine_gtsam(camera, mode, T, N, captures, config, sigma_px,
                                                             estimate_noise=config.estimate_noise, noise=noise0,
                                                             marginals=marginals)
    out = {"errors-in-variables": (Tr, Nr, cam, cov, kstd, links_ref, noise)}
    if marginals and not config.estimate_noise:
        # a-posteriori variance factor: the pixel noise actually seen, not the one assumed
        r_e = np.concatenate(reprojection(cam, mode, Tr, Nr, captures))
        sigma_post = np.sqrt(np.sum(r_e ** 2) / max(2 * sum(len(c.obj) for c in captures) - 12, 1))
        out["errors-in-variables"] = (Tr, Nr, cam, cov * max(sigma_post / sigma_px, 1.0) ** 2, kstd, links_ref, noise)
    if config.estimator != "errors-in-variables":
        out["reprojection"] = _fit_at_logged_poses(camera, mode, T, N, captures, config, noise, links_ref)
    if config.estimator == "auto":
        for m, (Tm, Nm) in d["fits"].items():
            out[CLOSED_FORM + m] = (Tm, Nm, camera, None, None, None, None)
    if config.estimator == "auto" and config.joint_offsets and can_fit_joint_offsets(captures):
        f = fit_joint_offsets(camera, mode, *out["reprojection"][:2], captures, robust=config.robust,
                              link_origins=config.link_origins is True, uncertainty=marginals)
        out[KINEMATIC] = (f.T, f.T_nuisance, camera, f.covariance, None, [c.T_world_link for c in f.captures], None)
        if extras is not None:
            extras[KINEMATIC] = f
    return out


def candidate_leave_one_out(camera: Camera, mode: HandEyeMode, captures, meas, config: HandEyeConfig,
                            cands: dict[str, tuple]) -> tuple[dict[str, tuple[dict, dict]], dict[str, float]]:
    """What ``select_candidate`` is given: the leave-one-capture-out of every candidate of ``cands``
    (``_fit_candidates``) that ``config.estimator`` selects among (the estimators refitted warm,
    the closed forms from scratch): name -> (leave-one-out record, jackknife std), and each one's
    spread at the board (mm, ``spread_at_board_mm`` of its jackknife at the median board distance)."""
    loos = {}
    for name in ESTIMATORS:
        if name in cands and config.estimator in ("auto", name):
            Tc, Nc, _, _, _, links_c, noise_c = cands[name]
            loos[name] = _leave_one_out(camera, mode, Tc, Nc, links_c, captures, meas, config, noise_c)
    if config.estimator == "auto" and KINEMATIC in cands:
        loos[KINEMATIC] = _joint_offset_leave_one_out(camera, mode, *cands[KINEMATIC][:2], captures, meas,
                                                      robust=config.robust, link_origins=config.link_origins is True)
    if config.estimator == "auto":
        loos.update((CLOSED_FORM + m, v) for m, v in _closed_form_leave_one_out(
            camera, mode, {m: c[0] for k, c in cands.items() if k.startswith(CLOSED_FORM)
                           for m in [k[len(CLOSED_FORM):]]}, captures, meas).items())
    distance_mm = 1e3 * float(np.median([np.linalg.norm(C[:3, 3]) for C in meas]))
    spreads = {k: spread_at_board_mm(jackknife_cov(v[0]["thetas"]), distance_mm) for k, v in loos.items()}
    return loos, spreads


NESTED_MARGIN_SE = 3.0      # a whole-procedure fold redoes the choice when a rival is within this many SE
NESTED_FOLDS = 10           # ... and such folds (a selection each) are at most this many groups of captures: the
                            # folds that only refit (the tied mean, a clear winner, a fixed estimator) leave one
                            # capture out each up to ``whole_procedure_folds`` (the issue's from-scratch jackknife;
                            # 10 groups of 3 spread kuka_3's tx 1.57 mm where its 29 from-scratch reruns spread it
                            # 2.63 mm: a grouped jackknife has a third of the degrees of freedom)


def near_tie(selection: dict | None, *, margin_se: float = NESTED_MARGIN_SE) -> list[str]:
    """The candidates a whole-procedure fold could plausibly choose instead of the session's
    choice: those whose paired leave-one-out difference from the best is within ``margin_se`` of its
    standard error (a drifting closed form too: a fold may make it the best); empty when the winner
    is clear.

    Why 3 SE: a fold's choice switches only to a candidate within one SE of the fold's best; the fold
    moves the paired mean by leaving captures out (delete-g: about ``sqrt(g n) / (n - g)`` SE, 0.35 SE
    for 3 of 30) and by refitting every candidate without them (on kuka_1 a rival 1.15 SE behind on the
    session fell within one SE in 6 of 30 from-scratch reruns): two further SE cover both."""
    if not selection:
        return []
    paired = selection["paired_vs_best"]
    out = {k for k, v in paired.items() if k != selection["chosen"] and v["mean_diff_px2"] <= margin_se * v["se_px2"]}
    jv = selection.get("joint_offsets_vs_choice")
    if jv is not None and abs(jv["mean_diff_px2"]) <= margin_se * jv["se_px2"]:
        # the joint offsets against the nominal choice: a fold may decide that comparison the other way
        out |= {KINEMATIC, jv["against"]}
    return sorted(out - {selection["chosen"]})


def _restrict(loos: dict[str, dict], names) -> dict[str, dict]:
    keep = set(names)
    return {k: {"per_capture": {n: v for n, v in loo["per_capture"].items() if n in keep}} for k, loo in loos.items()}


def whole_procedure_jackknife(camera: Camera, mode: HandEyeMode, captures, meas, config: HandEyeConfig, T_ref, *,
                              loos: dict[str, dict], spreads: dict[str, float],
                              noise: NoiseModel | None = None, nested: Sequence[str] = ()) -> dict | None:
    """The spread of the whole procedure: ``G = min(n, config.whole_procedure_folds)`` interleaved
    groups of captures, each left out in turn (one capture per group when n <= G: the leave-one-out
    jackknife; delete-a-group otherwise), and on the rest everything from scratch as on the full
    session: the closed forms and the best of them as the start, the noise model and Huber weights
    re-estimated, and the candidate chosen (``auto``) by ``select_candidate``. With ``nested`` (the
    session's choice and its near-tied rivals, ``near_tie``) among those, on the fold's own
    leave-one-out of each fitted on the fold (``candidate_leave_one_out``, as ``calibrate_handeye``
    chooses: the choice's own variance is then in the spread; at most one full selection per fold,
    and at most ``NESTED_FOLDS`` groups; a candidate beyond the margin cannot plausibly be the fold's
    choice, by the same argument, and leaving it out changes no fold's best or tie while it stays out
    of them). Otherwise on the
    leave-one-capture-out errors of the fold's own captures from the full session's leave-one-out
    (a clear winner does not switch); the choice is then made before
    fitting, so only the chosen candidate is fitted (a closed form: none; ``reprojection`` from the
    logged link poses rather than from ``errors-in-variables``' as on the full session: the same T to
    4e-10 deg / mm on real sessions). The outlier screening and
    the PnP poses are the session's; the closed forms are scored as starts on ``FOLD_START_POINTS``
    corners per capture, and the noise model's re-estimation starts from the session's ``noise``
    (its fixed point, not its start, is the fold's own).

    Returns:
        None when fewer than three folds could be fitted, else ``{"cov_deg_mm": (6, 6) over AXES,
        "folds": G, "folds_refused": k, "chosen": {candidate: folds}, "nested": [candidates] (those
        the folds chose among from their own leave-one-out; empty: the session's errors), "groups":
        [[capture indices] left out by each fold fitted]}``.
    """
    n = len(captures)
    nests = config.estimator == "auto" and bool(nested)
    groups = leave_out_groups(n, min(config.whole_procedure_folds, NESTED_FOLDS) if nests
                              else config.whole_procedure_folds)
    if len(groups) < 3 or n - max(len(g) for g in groups) < MIN_CAPTURES:
        return None
    thetas, chosen, refused, fitted = [], {}, 0, []
    for g in groups:
        sub = [c for k, c in enumerate(captures) if k not in g]
        msub = [m for k, m in enumerate(meas) if k not in g]
        try:
            check_motion([c.T_world_link for c in sub], min_rotation_deg=config.min_rotation_deg)
            d = diagnose(camera, mode, sub, msub, max_points=FOLD_START_POINTS)
        except HandEyeError:
            d = None
        if d is None or not d["consistent"]:
            refused += 1
            continue
        nz = None if noise is None else NoiseModel(
            noise.sigma_px, noise.prior_rot_rad, noise.prior_trans_m,
            tuple(w for k, w in enumerate(noise.corner_weights) if k not in g), noise.prior_axis)
        if nests:
            # a near tie: the fold's own choice among the near-tied, from its own leave-one-out of each
            cands = _fit_candidates(camera, mode, sub, config, d, marginals=False, noise0=nz)
            cands = {k: v for k, v in cands.items() if k in set(nested)}
            floos, fspreads = candidate_leave_one_out(camera, mode, sub, msub, config, cands)
            pick, _ = choose(camera, mode, sub, msub, floos, fspreads, cands)
            chosen[pick] = chosen.get(pick, 0) + 1
            thetas.append(_theta(T_ref, cands[pick][0]))
            fitted.append(list(g))
            continue
        members = None
        if config.estimator == "auto":
            # a clear winner, or the tied mean: the choice needs only the fold's valid closed forms and the
            # session's leave-one-out errors of its captures (the tied mean's: the session's, of its members
            # there): fit only the candidates chosen (a closed form: no refit)
            available = set(ESTIMATORS) | {CLOSED_FORM + m for m in d["fits"]}
            if config.joint_offsets and can_fit_joint_offsets(sub):
                available.add(KINEMATIC)
            names = [c.name for c in sub]
            mean_loo = None if TIED_MEAN not in loos else (lambda _: _restrict({TIED_MEAN: loos[TIED_MEAN]},
                                                                               names)[TIED_MEAN])
            pick, info = select_with_mean(_restrict({k: v for k, v in loos.items() if k in available}, names),
                                          spreads, mean_loo)
            if pick == TIED_MEAN:
                members = info["tied_mean"]["members"]
        else:
            pick = config.estimator
        chosen[pick] = chosen.get(pick, 0) + 1

        def fold_fit(pick):
            if pick.startswith(CLOSED_FORM):
                return d["fits"][pick[len(CLOSED_FORM):]][0]
            if pick == KINEMATIC:
                return fit_joint_offsets(camera, mode, d["best"][2], d["best"][3], sub, robust=config.robust,
                                         link_origins=config.link_origins is True, uncertainty=False).T
            if pick == "reprojection":
                # from the logged link poses, not errors-in-variables' (its priors pin them there): the
                # same T to 4e-10 deg / mm on the KUKA and Doosan sessions, without the noise-model fit
                return _fit_at_logged_poses(camera, mode, d["best"][2], d["best"][3], sub, config, None,
                                            [c.T_world_link for c in sub])[0]
            return _fit_candidates(camera, mode, sub, replace(config, estimator=pick), d, marginals=False,
                                   noise0=nz)[pick][0]

        T_pick = mean_transform(fold_fit(m) for m in members) if members else fold_fit(pick)
        thetas.append(_theta(T_ref, T_pick))
        fitted.append(list(g))
    if len(thetas) < 3:
        return None
    return {"cov_deg_mm": jackknife_cov(np.array(thetas)), "folds": len(thetas), "folds_refused": refused,
            "chosen": chosen, "nested": sorted(nested) if config.estimator == "auto" else [], "groups": fitted}


def _deg_mm_jacobian(T: np.ndarray) -> np.ndarray:
    """(6, 6) d(AXES) / d(gtsam local coordinates of T): rad -> deg, body translation -> parent mm."""
    J = np.zeros((6, 6))
    J[:3, :3] = np.rad2deg(1.0) * np.eye(3)
    J[3:, 3:] = 1e3 * T[:3, :3]
    return J


def honest_covariance(cov: np.ndarray | None, T: np.ndarray, wp: dict, *,
                      scores: CaptureScores | None = None, reported: Literal["model", "cluster"] = "model",
                      cov_extra: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
    """The reported covariance: the model's ``cov`` (gtsam local coordinates of ``T``) unless the
    whole-procedure jackknife ``wp`` disagrees with it beyond what G folds explain, axis by axis.

    Test: per axis of ``AXES``, the ratio ``v_jk / v_model`` against its ``1 - 0.05 / 6`` quantile under
    the model (95 % family-wise over the six axes, Bonferroni). With ``scores`` (the fit linearised,
    capture by capture; its first six parameters T's local coordinates) that quantile is the jackknife's
    own under the model (``jackknife_null`` over ``wp["groups"]``: with many unknowns over few captures the
    jackknife is biased upward), and a failed axis gets the jackknife's variance over its expected excess
    over the model's variance; ``reported="cluster"``: ``cov`` is the cluster sandwich of the same fit, biased
    low, the ratio of the two is what the bound is a quantile of, and a failed axis still gets the jackknife over
    its excess over the model's variance (not over the sandwich's); without ``scores`` the
    jackknife is taken as unbiased (``(G - 1) v_jk / v_model ~ chi2(G - 1)``) and a failed axis gets its
    std. The model's correlations are kept. Without a model covariance (a closed form) the jackknife's is
    reported. ``cov_extra`` (the given intrinsics' propagated term, which no fold sees: every fold uses the
    same intrinsics) is added to the result, not tested. Returns the covariance and the record (model std,
    jackknife std, ratios, bounds, inflated axes)."""
    out, rec = _tested_covariance(cov, T, wp, scores=scores, reported=reported)
    if cov_extra is None:
        return out, rec
    rec["given_intrinsics_std"] = _std_dict(_deg_mm_jacobian(T) @ cov_extra @ _deg_mm_jacobian(T).T)
    return out + cov_extra, rec


def _tested_covariance(cov, T, wp, *, scores, reported) -> tuple[np.ndarray, dict]:
    """``honest_covariance`` without ``cov_extra``."""
    J = _deg_mm_jacobian(T)
    Jinv = np.linalg.inv(J)
    C_jk = wp["cov_deg_mm"]
    G = wp["folds"]
    null = None
    if cov is not None and scores is not None and wp.get("groups"):
        P = scores.H.shape[1]
        null = jackknife_null(scores, wp["groups"], np.concatenate([J, np.zeros((6, P - 6))], axis=1),
                              reported=reported)
    rec = {"std": _std_dict(C_jk), "folds": G, "folds_refused": wp["folds_refused"], "chosen": wp["chosen"],
           "nested_choice": wp.get("nested", []),
           "test": (f"per axis, jackknife / model variance above its {1 - (1 - LEVEL) / 6:.4f} quantile under the "
                    "model, the captures' leverage in it (the jackknife of the fit linearised, from its scores): the "
                    "jackknife's variance over its expectation under the model is reported"
                    if null is not None else
                    f"per axis, jackknife / model variance above chi2({1 - (1 - LEVEL) / 6:.4f}, {G - 1}) / {G - 1} "
                    f"({100 * LEVEL:.0f} % over the six axes): the larger std is reported")}
    if cov is None:
        rec.update(model_std=None, std_ratio=None, inflated=list(AXES),
                   bound_std_ratio=float(np.sqrt(variance_ratio_bound(G, 6))))
        return Jinv @ C_jk @ Jinv.T, rec
    C = J @ cov @ J.T
    C_new, ratio, fail, bound = larger_where_beyond(C, C_jk, G, null=null)
    rec.update(model_std=_std_dict(C), std_ratio=dict(zip(AXES, ratio.tolist())),
               inflated=[a for a, f in zip(AXES, fail) if f], bound_std_ratio=float(np.min(bound)),
               bound_std_ratio_per_axis=dict(zip(AXES, bound.tolist())))
    if null is not None:
        rec["expected_std_ratio"] = dict(zip(AXES, np.sqrt(null["excess"]).tolist()))
    return (Jinv @ C_new @ Jinv.T if fail.any() else cov), rec


# ---- the given intrinsics: a bias no resampling sees ----------------------------------------------

def _lens(camera: Camera, k: np.ndarray) -> Camera:
    """``camera`` with fx fy cx cy, k1 (and k2) moved by ``k`` (5,) or (6,); a pinhole becomes an OpenCV lens."""
    K = camera.K.copy()
    K[0, 0] += k[0]
    K[1, 1] += k[1]
    K[0, 2] += k[2]
    K[1, 2] += k[3]
    dist = np.zeros(5) if camera.model == "pinhole" else np.array(camera.dist, dtype=np.float64)
    dist[0] += k[4]
    if len(k) > 5:
        dist[1] += k[5]
    return Camera(camera.width, camera.height, "opencv", K, dist)


LENS_PARAMS = ("fx", "fy", "cx", "cy", "k1")


def _fit_lens(camera: Camera, mode: HandEyeMode, T0, N0, captures, free: Sequence[int] = (),
              joint_directions: np.ndarray | None = None, origins: tuple[np.ndarray, float] | None = None
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corner reprojection at the logged poses over T and N, with the ``LENS_PARAMS`` of indices ``free`` free (5: k2), and
    with ``joint_directions`` (J, r) the joint offsets along them free too (the ``KINEMATIC`` model;
    ``captures`` then at its estimated offsets); returns the estimate (P,) (T's local coordinates about
    T0, N's, the freed lens parameters' shifts, the offsets' coordinates), its cluster-robust covariance (P, P)
    (captures as clusters, bias-reduced: ``cluster_cov_cr2``) and each capture's influence on the estimate
    (n, P) (``-M J_i^T r_i``: the plain sandwich is their sum of outer products times ``n / (n - 1)``).

    ``origins`` (with ``joint_directions``, for ``KINEMATIC`` with the link origins): ``(z_o, s_o)``, the
    joint origins' errors that fit estimated (``captures`` carry them) and its prior's std; the origins are
    then freed too, about ``z_o``, under that prior (rows ``sigma (z_o + dz) / s_o`` in pixels, ``sigma``
    the corners' noise at the start), so the lens and the origins trade off as in that fit. Their shifts
    follow the offsets' in the estimate."""
    free = list(free)
    nk = len(free)
    r_off = 0 if joint_directions is None else joint_directions.shape[1]
    z_o, s_o = origins if origins is not None and r_off else (np.zeros(0), 1.0)
    K = len(z_o)
    P = 12 + nk + r_off + K
    sizes = [len(c.obj) for c in captures]
    sigma = 1.0

    def fun(x):
        k = np.zeros(6)
        k[free] = x[12:12 + nk]
        cam = _lens(camera, k) if nk else camera
        caps = captures if not r_off else with_joint_offsets(captures, joint_directions @ x[12 + nk:12 + nk + r_off],
                                                             x[P - K:] if K else None)
        r = np.nan_to_num(np.concatenate(reprojection(cam, mode, T0 @ se3_exp(x[:6]), N0 @ se3_exp(x[6:12]),
                                                      caps)).reshape(-1), nan=1e4)
        return np.r_[r, sigma * (z_o + x[P - K:]) / s_o] if K else r
    if K:
        sigma = _corner_sigma_px(fun(np.zeros(P))[:-K].reshape(-1, 2))
    scale = np.r_[[1e-3] * 12, [(1.0, 1.0, 1.0, 1.0, 1e-2, 1e-2)[i] for i in free], [1e-3] * (r_off + K)]
    res = least_squares(fun, np.zeros(P), method="lm", x_scale=scale, xtol=1e-12, ftol=1e-12)
    J, r = res.jac, res.fun
    M = np.linalg.inv(J.T @ J)
    edges = np.cumsum([0] + [2 * m for m in sizes])
    S = np.stack([J[a:b].T @ r[a:b] for a, b in zip(edges[:-1], edges[1:])])     # (n, P), data rows only
    influence = -S @ M                                                            # (n, P)
    # CR2, not the plain sandwich: with 8-15 captures and 17 or more parameters the sandwich rejected a
    # right lens in 14 of 160 simulated sessions at the 5 % level (CR2: 4; bench/RESULTS.md, session 16)
    C = cluster_cov_cr2(J, r, edges, M)
    if K:                       # the origins drawn from their prior move the estimate too
        C = C + M @ (sigma**2 * J[-K:].T @ J[-K:]) @ M
    return res.x, C, influence


def intrinsics_bias(camera: Camera, mode: HandEyeMode, captures, T0: np.ndarray, N0: np.ndarray, *,
                    level: float = LEVEL, k1_var_given: float = 0.0,
                    joint_directions: np.ndarray | None = None, origins: tuple[np.ndarray, float] | None = None,
                    radial: bool = True) -> dict | None:
    """Whether the hand-eye data reject the given lens distortion, and the bias it puts on ``T``.

    A lens given wrong (a K without distortion, k1 off) is the same in every capture: it biases
    ``T`` and no jackknife sees it, but it leaves corner residuals that grow with the radius. Test:
    the corner reprojection at the logged poses (T, N; start ``T0``, ``N0``) refitted with fx, fy,
    cx, cy and k1 free; under the given lens the shift of k1 over its cluster-robust standard error
    (captures as clusters, bias-reduced: ``cluster_cov_cr2``) is about Student's t with n - 1 degrees
    of freedom: above
    ``t.ppf(1 - (1 - level) / 2, n - 1)`` the given distortion is rejected. The shift of ``T``
    between the fit with k1 alone free and the fixed fit, ``d`` (gtsam local coordinates about
    ``T0``), then estimates the bias ``b`` of the distortion the test rejects (k1 alone: with fx, fy,
    cx, cy free too the focal length trades off with the camera's depth, and on simulated sessions
    with link errors it absorbed them and hid a 3 mm depth bias of a K given without distortion,
    bench/RESULTS.md, session 14; wrong fx, fy, cx, cy are the intrinsics check's warning); with
    ``rejected_lens="inflate"`` the reported covariance adds an estimate of ``b b^T`` (mean squared
    error: variance plus squared bias). ``d d^T`` itself would overstate it by the variance of ``d``
    (``E[d_a^2] = b_a^2 + V_aa`` per axis): ``V`` is the cluster-robust covariance of the difference
    (from the two fits' per-capture influences, so it counts their correlation), and per reported
    axis (deg / mm) the term is ``d_a^2 - V_aa``, the unbiased estimate, at its positive part: the
    rank-one ``(s d)(s d)^T`` with ``s_a = sqrt(max(0, 1 - V_aa / d_a^2))`` (``shrink`` = s^2). Per axis,
    not ``d^T V^-1 d``: with 8-15 captures V's inverse in six dimensions is dominated by its noise
    (Hotelling's T^2 with n - 1 degrees of freedom), one variance per axis is not. None for a fisheye lens.

    A given k1 that was itself estimated (``k1_var_given``: its variance from the intrinsics
    calibration) is uncertain too: the shift is then judged against both variances, so a lens
    calibrated from other images is not rejected for its own estimation error.

    For the ``KINEMATIC`` estimator (``joint_directions``, ``captures`` at its offsets) both fits free
    the joint offsets too: the shift is the one that estimator's T would make (the offsets and the lens
    trade off); ``origins`` (``(z_o, s_o)``, ``_fit_lens``'s) frees its link origins too, under its prior.

    ``radial`` (when rejected): k1 and k2 fitted together with their jackknife covariance over captures,
    what ``_refit_radial`` redoes the calibration with (the default ``rejected_lens``).

    Returns:
        ``{"statistic", "bound", "rejected", "want": {fx, fy, cx, cy (px), k1}, "radial" (when rejected: the shifts
        of k1, k2 with those two freed, ``shift`` (2,), and their jackknife covariance ``cov`` (2, 2)), "shift": AXES ->
        deg / mm, "d_local": (6,) list, "shift_var": AXES -> its variance (deg^2 / mm^2), "shrink":
        AXES -> s_a^2, "b_local": (6,) the bias estimate (local coordinates), "test"}``.
    """
    from scipy.special import stdtrit     # t.ppf(q, df) = stdtrit(df, q), as scipy.stats computes it, without
                                          # importing scipy.stats on every calibration (calib/uncertainty.py)

    if camera.model == "fisheye":
        return None

    def fit(caps, free):
        return _fit_lens(camera, mode, T0, N0, caps, free=free, joint_directions=joint_directions, origins=origins)
    x_fix, _, inf_fix = fit(captures, ())
    x_free, C, _ = fit(captures, range(5))
    x_k1, _, inf_k1 = fit(captures, (4,))
    n = len(captures)
    stat = float(abs(x_free[16]) / np.sqrt(max(C[16, 16] + max(k1_var_given, 0.0), 1e-300)))
    bound = float(stdtrit(n - 1, 1 - (1 - level) / 2))
    T_fix, T_free = T0 @ se3_exp(x_fix[:6]), T0 @ se3_exp(x_k1[:6])
    d = x_k1[:6] - x_fix[:6]
    J = _deg_mm_jacobian(T0)
    g = (inf_k1[:, :6] - inf_fix[:, :6]) @ J.T                          # (n, 6) each capture's influence on J d
    var = np.sum(g**2, axis=0) * n / max(n - 1, 1)                        # (6,) per reported axis
    dd = (J @ d) ** 2
    shrink = np.clip(1.0 - np.divide(var, dd, out=np.full(6, np.inf), where=dd > 0), 0.0, 1.0)   # 0 where d_a = 0
    b_local = np.linalg.solve(J, np.sqrt(shrink) * (J @ d))              # the bias estimate, local coordinates
    radial_fit = None
    if stat > bound and radial:
        # what a refit would use (``_refit_radial``): k1 and k2 together, a K given without distortion lacks both
        # their covariance from the jackknife over captures: the cluster sandwich is about half its std with
        # 8-15 captures and 14 or more parameters (bench/RESULTS.md, session 15)
        x_r = fit(captures, (4, 5))[0]
        x_i = np.array([fit(captures[:i] + captures[i + 1:], (4, 5))[0][12:14] for i in range(n)])   # (n, 2)
        radial_fit = {"shift": x_r[12:14].tolist(), "cov": jackknife_cov(x_i).tolist(),
                      "cov_from": "jackknife over captures"}
    return {"statistic": stat, "bound": bound, "rejected": bool(stat > bound), "radial": radial_fit,
            "shift_var": dict(zip(AXES, var.tolist())), "shrink": dict(zip(AXES, shrink.tolist())),
            "b_local": b_local.tolist(),
            "want": dict(zip(LENS_PARAMS, x_free[12:17].tolist())),
            "shift": dict(zip(AXES, _theta(T_fix, T_free).tolist())), "d_local": d.tolist(),
            "k1_std_given": float(np.sqrt(max(k1_var_given, 0.0))),
            "test": f"fx fy cx cy k1 freed at the logged poses: |k1 shift| / its cluster-robust std (CR2) "
                    f"(with the given k1's own std, when the intrinsics carry a covariance) above "
                    f"t({1 - (1 - level) / 2:.3f}, {n - 1}) = {bound:.2f} rejects the given distortion; the shift of "
                    "T with k1 alone freed is then added to the covariance as a bias, less its own variance per axis "
                    "(positive part)"}


def _given_k1_variance(intrinsics_covariance: tuple[list[str], np.ndarray] | None) -> float:
    """The variance of the given k1 (``dist0``) in an intrinsics covariance, 0 without one."""
    if intrinsics_covariance is None:
        return 0.0
    names, C = intrinsics_covariance
    names = list(names)
    if "dist0" not in names:
        return 0.0
    i = names.index("dist0")
    return float(np.asarray(C, dtype=float)[i, i])


# ---- joint offsets: the arm's own kinematic error -----------------------------------------------

KINEMATIC = "reprojection + joint offsets"   # candidate name (``fit_joint_offsets``)
KINEMATIC_MIN_REDUNDANCY = 12   # corner-free degrees of freedom (6 per capture less T, N, the offsets) it needs


def _adjoint(T: np.ndarray) -> np.ndarray:
    """(6, 6) adjoint of ``T`` for twists in gtsam's order (rotation, translation):
    ``T @ se3_exp(xi) @ inv(T) = se3_exp(Ad(T) @ xi)``."""
    R, p = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = _skew(p) @ R
    return A


def joint_offset_directions(captures, *, rtol: float = 1e-6) -> np.ndarray:
    """(J, r) orthonormal basis of the constant joint offsets a session can tell apart from ``T`` and the
    board pose.

    A joint offset ``delta`` moves capture i's link pose by the twist ``J_i delta`` in the link's frame
    (``Capture.J_link_q``). In both modes a twist that is the same in the link frame for every capture
    (``c``) is absorbed by the transform on the link side (``T_link_cam`` or ``T_link_board``), and one
    that is the same in the world frame (``Ad(inv(L_i)) w``) by the transform on the world side: such
    offsets (the Panda's joint 7 about the flange, joint 1 about the base's z) move no corner the two
    transforms cannot. The basis spans the offsets orthogonal to those, from the SVD of the stacked
    ``J_i`` with the span of ``[I, Ad(inv(L_i))]`` projected out (singular values below ``rtol`` times
    the largest of the stacked ``J_i`` dropped: exactly confounded, not weakly determined)."""
    A = np.concatenate([c.J_link_q for c in captures])                                    # (6n, J)
    B = np.concatenate([np.hstack([np.eye(6), _adjoint(invert(c.T_world_link))]) for c in captures])   # (6n, 12)
    U, sb, _ = np.linalg.svd(B, full_matrices=False)
    U = U[:, sb > 1e-9 * sb.max()]
    P = A - U @ (U.T @ A)
    _, sp, Vt = np.linalg.svd(P, full_matrices=False)
    return Vt[sp > rtol * max(np.linalg.norm(A, 2), 1e-300)].T


def with_joint_offsets(captures, delta: np.ndarray, origin_offsets_m: np.ndarray | None = None) -> list[Capture]:
    """The captures with each link pose moved by constant joint offsets ``delta`` (J,) (radians / metres),
    to first order (``L_i @ se3_exp(J_i @ delta)``: off by the square of the offsets times the reach, 0.03 mm
    at the Panda's flange for offsets of 0.3 deg on five joints), and by joint-origin translation errors
    ``origin_offsets_m`` (3 J,) through ``Capture.J_link_origins`` when given."""
    if origin_offsets_m is None:
        return [replace(c, T_world_link=c.T_world_link @ se3_exp(c.J_link_q @ delta)) for c in captures]
    return [replace(c, T_world_link=c.T_world_link @ se3_exp(c.J_link_q @ delta + c.J_link_origins @ origin_offsets_m))
            for c in captures]


def can_fit_joint_offsets(captures) -> bool:
    """Every capture has its joints' Jacobian, and the session has the redundancy to free the offsets."""
    if not captures or any(c.J_link_q is None for c in captures):
        return False
    return 6 * len(captures) - 12 - joint_offset_directions(captures).shape[1] >= KINEMATIC_MIN_REDUNDANCY


@dataclass(frozen=True, eq=False)
class JointOffsetFit:
    """``fit_joint_offsets``'s result.

    Attributes:
        T, T_nuisance: the hand-eye transform and the board pose under the corrected kinematics.
        delta_rad: (J,) the joint offsets, minimum norm over the confounded directions (zero there).
        directions: (J, r) the offsets the session determines (``joint_offset_directions``).
        covariance: (6, 6) covariance of T (gtsam local coordinates): the model's (the corners' noise and each
            capture's pose noise as random effects); with the link origins plus the prior's term.
        delta_std_rad: (J,) std of ``delta_rad`` from the same covariance.
        captures: the captures with the corrected link poses.
        origin_offsets_m: (3 J,) the joint origins' translation errors (x y z per joint, ``J_link_origins``'s
            columns), their posterior mean under the prior; None when the link origins are not fitted.
        origin_prior_std_m: the prior's std per component the last solve used, estimated from the session
            (empirical Bayes).
        origin_lr: the likelihood-ratio statistic of link errors against none (``variance_component_lr``
            on the last solve, linearised: the origins a random effect, T, the board pose and the offsets
            fixed); above ``variance_component_bound()`` the corners show link errors.
        scores: the fit linearised capture by capture (parameters: T's and the board pose's local coordinates,
            the offsets, the origins when fitted) under the covariance's noise model, for the whole-procedure
            test (``honest_covariance``); None with ``uncertainty=False``.
    """

    T: np.ndarray
    T_nuisance: np.ndarray
    delta_rad: np.ndarray
    directions: np.ndarray
    covariance: np.ndarray
    delta_std_rad: np.ndarray
    captures: list
    origin_offsets_m: np.ndarray | None = None
    origin_prior_std_m: float | None = None
    origin_lr: float | None = None
    scores: CaptureScores | None = None

    def correct(self, captures) -> list[Capture]:
        """``captures`` (with their Jacobians) moved by this fit's joint offsets and origin errors."""
        return with_joint_offsets(captures, self.delta_rad, self.origin_offsets_m)


ORIGIN_PRIOR_START_M = 5e-4      # the link origins' prior std where its estimation starts (0.5 mm)
ORIGIN_PRIOR_FLOOR_M = 1e-6      # ... and its floor (1 um: no link error left)


def _origin_prior_em(Jd: np.ndarray, rd: np.ndarray, z_o: np.ndarray, r: int, s_o: float, sigma: float,
                     iterations: int = 100) -> float:
    """The link origins' prior std by EM on the fit linearised at its solution: data rows ``Jd`` (R, 12 + r + K)
    with residuals ``rd`` (R,), the origins' current estimate ``z_o`` (K,) under the prior ``s_o``, pixel noise
    ``sigma``. Each step solves the linear problem under the prior ``s`` (posterior mean ``m``, covariance
    ``S``) and sets ``s^2 = (|m|^2 + tr S) / K``; EM creeps toward zero when the session shows no link error,
    so it runs many steps (cheap: one linear solve each) rather than one per nonlinear refit."""
    K = len(z_o)
    P = Jd.shape[1]
    H = Jd.T @ Jd
    g = Jd.T @ rd
    o = slice(P - K, P)
    s = s_o
    for _ in range(iterations):
        A = H.copy()
        A[o, o] += np.eye(K) * sigma**2 / s**2
        b = -g.copy()
        b[o] -= z_o * sigma**2 / s**2                   # the prior pulls z_o + dz_o toward zero
        Ainv = np.linalg.pinv(A)
        m = z_o + (Ainv @ b)[o]
        s_new = float(np.sqrt(max((m @ m + sigma**2 * np.trace(Ainv[o, o])) / K, ORIGIN_PRIOR_FLOOR_M**2)))
        if abs(s_new - s) < 1e-3 * s:
            return s_new
        s = s_new
    return s


def can_fit_link_origins(captures) -> bool:
    """Every capture carries its FK Jacobian with respect to the joint origins (``Capture.J_link_origins``)."""
    return bool(captures) and all(c.J_link_origins is not None for c in captures)


def fit_joint_offsets(camera: Camera, mode: HandEyeMode, T0: np.ndarray, N0: np.ndarray, captures, *,
                      robust: bool = True, link_origins: bool = False, uncertainty: bool = True) -> JointOffsetFit:
    """The ``KINEMATIC`` estimator: corner reprojection over T, the board pose and constant joint offsets.

    A real arm's joints are offset from its nominal kinematics by a few tenths of a degree (the
    Panda's nominal DH against the arm): the same in every capture, so they bias T in a way that
    depends on the configurations, which no resampling of the captures sees. With each capture's FK
    Jacobian the offsets the session can determine (``joint_offset_directions``) are estimated with
    T and the board pose (Levenberg-Marquardt from ``T0``, ``N0``; Huber weights per corner from the
    start's residuals, once refreshed). Covariance: the model's, the corners' noise and each capture's link-pose
    noise (one variance for its rotations, one for its translations) as random effects, their variances by REML
    (``variance_components``): corners one capture's pose error moves together are not independent, and the
    cluster-robust sandwich over 8-15 captures and 17 unknowns is biased low (its expectation 0.3-0.5x).

    ``link_origins`` (captures with ``J_link_origins``): the translation errors of every movable joint's
    origin are fitted too, under a Gaussian prior of one std per component estimated from the session
    (empirical Bayes: the EM update ``s^2 = (|d|^2 + tr(posterior cov)) / K`` at each refresh, from
    ``ORIGIN_PRIOR_START_M``). Link errors of half a millimetre bias T by up to a millimetre in the
    direction the session's wrist motion leaves weakly determined (tz on the Panda), and a fit at the
    nominal arm cannot see it; the prior lets the weak directions stay at zero (they are then T's) while
    the determined ones are fitted. With 30 and more unknowns over 8-15 captures the cluster sandwich
    is several times too small (bench/RESULTS.md, session 15); the covariance's noise model is the same, its
    variances by REML with the origins (``variance_component_lr``, which also tests link errors against none:
    ``origin_lr``), plus the prior's term.

    ``uncertainty=False`` (a leave-out fold's refit, which needs only the estimate): no ``scores``, no covariance
    (``covariance`` and ``delta_std_rad`` NaN) and, with the link origins, no test (``origin_lr`` None).
    """
    V = joint_offset_directions(captures)
    r = V.shape[1]
    use_o = link_origins and can_fit_link_origins(captures)
    K = captures[0].J_link_origins.shape[1] if use_o else 0
    sizes = [len(c.obj) for c in captures]
    edges = np.cumsum([0] + [2 * m for m in sizes])
    # one batched residual for the whole session (LM evaluates it ~100 times): every corner with its capture
    L = np.stack([c.T_world_link for c in captures])                            # (n, 4, 4)
    JL = np.stack([c.J_link_q for c in captures]) @ V                            # (n, 6, r)
    if use_o:
        JL = np.concatenate([JL, np.stack([c.J_link_origins for c in captures])], axis=2)   # (n, 6, r + K)
    idx = np.repeat(np.arange(len(captures)), sizes)
    obj = np.concatenate([c.obj for c in captures])                              # (M, 3)
    uv = np.concatenate([c.uv for c in captures])

    def residuals(T, N, z, xi=None):                                            # (M, 2)
        Lz = L @ se3_exp(JL @ z)                                                 # (n, 4, 4)
        if xi is not None:                                                       # (n, 6) each capture's pose moved
            Lz = Lz @ se3_exp(xi)
        inner = invert(Lz) if mode == "eye-in-hand" else Lz
        A = invert(T)[None] @ inner @ N[None]                                    # (n, 4, 4) T_cam_board
        p = np.einsum("mij,mj->mi", A[idx, :3, :3], obj) + A[idx, :3, 3]
        return camera.project(p) - uv

    T, N, z = T0, N0, np.zeros(r + K)
    s_o = ORIGIN_PRIOR_START_M
    for _ in range(4 if use_o else 2):
        res0 = residuals(T, N, z)
        norm = np.linalg.norm(res0, axis=1)
        sigma = _corner_sigma_px(res0)
        w = _huber_weights(norm / sigma) if robust else np.ones(len(norm))
        sw = np.repeat(np.sqrt(w), 2)

        def fun(x, T=T, N=N, z=z, sw=sw, s_o=s_o, sigma=sigma):
            zz = z + x[12:]
            res = np.nan_to_num(residuals(T @ se3_exp(x[:6]), N @ se3_exp(x[6:12]), zz).reshape(-1), nan=1e4) * sw
            return np.r_[res, sigma * zz[r:] / s_o] if K else res                # the prior, in pixels
        sol = least_squares(fun, np.zeros(12 + r + K), method="lm", x_scale=1e-3, xtol=1e-12, ftol=1e-12)
        T, N, z = T @ se3_exp(sol.x[:6]), N @ se3_exp(sol.x[6:12]), z + sol.x[12:]
        s_used = s_o                # the prior of this solve (the offsets and the covariance below are its)
        if K:
            s_o = _origin_prior_em(sol.jac[:-K], sol.fun[:-K], z[r:], r, s_o, sigma)
    Jac, res = sol.jac, sol.fun
    M = np.linalg.pinv(Jac.T @ Jac)
    n = len(captures)
    delta, origins = V @ z[:r], (z[r:] if K else None)
    lr, scores = None, None
    C = np.full((12 + r + K, 12 + r + K), np.nan)
    if uncertainty:
        # each capture's own pose error (encoder noise: one variance for its rotations, one for its
        # translations) as a random effect beside the corners' noise: corners a capture's pose moves together
        # are not independent. Its Jacobian: each capture's link pose moved in its body frame (central differences)
        Jd, rd = (Jac[:-K], res[:-K]) if K else (Jac, res)
        h = 1e-6
        G = np.zeros((len(obj), 2, 6))
        for k in range(6):
            e = np.zeros((n, 6))
            e[:, k] = h
            G[:, :, k] = (residuals(T, N, z, e) - residuals(T, N, z, -e)) / (2 * h)
        Jp = np.zeros((2 * len(obj), 6 * n))                                        # (R, 6 n)
        cols = 6 * np.repeat(idx, 2)
        for k in range(6):
            Jp[np.arange(2 * len(obj)), cols + k] = G[:, :, k].reshape(-1)
        Jp *= sw[:, None]
        pose_groups = np.tile([0, 0, 0, 1, 1, 1], n)
        if K:
            # the test of link errors against none, under that noise model (on simulated sessions without link
            # errors and the corners taken as independent, LR 14-725: every session rejected; with it 1 in 20)
            lr, _, var = variance_component_lr(Jd[:, :12 + r], Jd[:, 12 + r:], rd, z[r:], sigma, J_nuisance=Jp,
                                               nuisance_groups=pose_groups)
        else:
            var = variance_components(Jd, rd, sigma, J_nuisance=Jp, nuisance_groups=pose_groups)
            var = np.r_[var[0], 0.0, var[1:]]                                          # no origins' variance
        # the covariance under the same noise model, its variances from the same REML fit (with the link origins
        # plus the prior's term: the origins drawn from it move the estimate by M J_p^T e), capture by capture
        # (C = M (sum_i B_i + B_prior) M), which the whole-procedure test's null needs too. The cluster sandwich
        # is biased low with 17-40 unknowns over 8-15 captures: with the origins it covered 41 % of true errors
        # at 1 std, the jackknife of the leave-one-out 87 %, this one 70 % (bench/RESULTS.md, session 17); the
        # offsets alone: its expectation 0.3-0.5x this variance on a 10-capture Franka session (session 19)
        JtJp = Jd.T @ Jp
        Hc = np.stack([Jd[a:b].T @ Jd[a:b] for a, b in zip(edges[:-1], edges[1:])])          # (n, P, P)
        Gc = np.stack([JtJp[:, 6 * i:6 * i + 6] for i in range(n)])                           # (n, P, 6)
        Dc = np.r_[[var[2]] * 3, [var[3]] * 3]                                                # each pose's variances
        Bc = var[0] * Hc + np.einsum("ipk,k,iqk->ipq", Gc, Dc, Gc)
        Hp = Jac[-K:].T @ Jac[-K:] if K else np.zeros((len(M), len(M)))
        scores = CaptureScores(Hc, Bc, Hp, sigma**2 * Hp)
        C = M @ (scores.B.sum(0) + scores.B_prior) @ M
    Cd = V @ C[12:12 + r, 12:12 + r] @ V.T
    return JointOffsetFit(T, N, delta, V, C[:6, :6], np.sqrt(np.clip(np.diag(Cd), 0, None)),
                          with_joint_offsets(captures, delta, origins), origins, s_used if K else None, lr, scores)


def _joint_offset_leave_one_out(camera, mode, T, N, captures, meas, robust: bool = True,
                                link_origins: bool = False) -> tuple[dict, dict]:
    """``KINEMATIC`` refitted without each capture (warm start, the offsets' directions of the fold),
    the left-out capture predicted from its logged joints through the fold's offsets (and origin errors)."""
    per, thetas = {}, []
    for i, c in enumerate(captures):
        f = fit_joint_offsets(camera, mode, T, N, captures[:i] + captures[i + 1:], robust=robust,
                              link_origins=link_origins, uncertainty=False)
        per[c.name] = _predict(camera, mode, f.T, f.T_nuisance, f.correct([c])[0], meas[i])
        thetas.append(_theta(T, f.T))
    return _loo_summary(per, thetas)


# ---- the whole procedure ---------------------------------------------------------------------

def _with_radial_covariance(intrinsics_covariance: tuple[list[str], np.ndarray] | None,
                            cov_k1_k2: np.ndarray) -> tuple[list[str], np.ndarray]:
    """An intrinsics covariance (names, (P, P)) whose ``dist0``, ``dist1`` (k1, k2) have the (2, 2)
    ``cov_k1_k2`` and no correlation with the rest (re-estimated from other data); appended when absent."""
    names, C = (list(intrinsics_covariance[0]), np.asarray(intrinsics_covariance[1], dtype=float)) \
        if intrinsics_covariance is not None else ([], np.zeros((0, 0)))
    for n in ("dist0", "dist1"):
        if n not in names:
            names, C = names + [n], np.pad(C, ((0, 1), (0, 1)))
    i = [names.index("dist0"), names.index("dist1")]
    C = C.copy()
    C[i, :] = 0.0
    C[:, i] = 0.0
    C[np.ix_(i, i)] = cov_k1_k2
    return names, C


def _refit_radial(camera: Camera, captures, *, mode: HandEyeMode, config: HandEyeConfig, poses_from_log: bool,
                  intrinsics_covariance, bias: dict, unchecked_clock_rad_s: float | None = None) -> HandEyeResult:
    """The calibration redone with k1, k2 at the values the hand-eye data want (``rejected_lens="refit-radial"``).

    A lens given wrong biases T by about the shift that freeing its distortion makes
    (``intrinsics_bias``); an interval about the given lens's T (std and bias added in quadrature) then
    covers the truth about half the time once the bias dominates (bench/RESULTS.md, session 15). Redone
    from scratch with k1 and k2 where the corners at the logged poses put them (both: a K given without
    distortion lacks both, and k1 alone absorbs k2 and stays biased), everything else as before (outlier
    captures, closed forms, the choice, the whole-procedure jackknife) and their covariance (jackknife
    over captures) propagated like a given intrinsics covariance, T is centred where the data put it and its
    std counts the lens's estimation. The first pass's test is kept (``intrinsics_bias``, with ``refit``:
    the k1, k2 used and their std; ``after_refit``: the second pass's own test)."""
    shift = np.asarray(bias["radial"]["shift"], dtype=float)
    C = np.asarray(bias["radial"]["cov"], dtype=float)
    cam = _lens(camera, np.r_[0.0, 0.0, 0.0, 0.0, shift])
    if not (np.isfinite(shift).all() and np.isfinite(C).all() and _radial_monotonic(cam)):
        return None                         # the caller keeps the given lens (inflate) and says why
    try:
        res = calibrate_handeye(cam, captures, mode=mode, config=replace(config, rejected_lens="inflate"),
                                poses_from_log=poses_from_log,
                                intrinsics_covariance=_with_radial_covariance(intrinsics_covariance, C),
                                unchecked_clock_rad_s=unchecked_clock_rad_s)
    except HandEyeError:
        return None
    given = np.zeros(2) if camera.model == "pinhole" else np.array(camera.dist[:2], dtype=float)
    refit = {"k1": float(cam.dist[0]), "k2": float(cam.dist[1]), "k1_given": float(given[0]),
             "k2_given": float(given[1]), "k1_std": float(np.sqrt(max(C[0, 0], 0.0))),
             "k2_std": float(np.sqrt(max(C[1, 1], 0.0)))}
    out = {**bias, "refit": refit, "after_refit": res.intrinsics_bias}
    warning = (f"{_lens_rejection(bias)}: with the given lens the hand-eye is off by about {_lens_shift(bias)}, "
               f"so it was redone with k1 {refit['k1']:+.4f} +- "
               f"{refit['k1_std']:.4f}, k2 {refit['k2']:+.4f} +- {refit['k2_std']:.4f} (given {given[0]:+.4f}, "
               f"{given[1]:+.4f}; the result's camera carries them and its std their uncertainty); recalibrate the "
               "intrinsics (with distortion) or pass --refine-intrinsics" + clock_caveat(unchecked_clock_rad_s))
    return replace(res, warnings=[warning, *res.warnings], intrinsics_bias=out)


def clock_caveat(unchecked_clock_rad_s: float | None) -> str:
    """What a warning that blames the robot's noise or the intrinsics adds when the images were paired
    with a moving robot by time under an unchecked clock offset (``""`` otherwise): the offset's pose
    errors look like both (60 ms at 0.3 rad/s: 12 mm, read as a noisy but consistent session)."""
    if unchecked_clock_rad_s is None:
        return ""
    return (f"; or the camera's clock: the robot moves up to {unchecked_clock_rad_s:.2f} rad/s at the image times "
            "and no --time-offset was given, and a clock offset reads as this too")


def _lens_rejection(bias: dict) -> str:
    """The warnings' statement of the lens test's rejection (``intrinsics_bias``)."""
    return (f"the images reject the given lens distortion (freed at the logged poses they want k1 "
            f"{bias['want']['k1']:+.4f}, {bias['statistic']:.1f} std from the given, more than {bias['bound']:.1f})")


def _lens_shift(bias: dict) -> str:
    """The size of the lens test's shift of T, ``A deg / B mm``."""
    sh = bias["shift"]
    return (f"{np.linalg.norm([sh[a] for a in AXES[:3]]):.2f} deg / "
            f"{np.linalg.norm([sh[a] for a in AXES[3:]]):.1f} mm")


def _radial_monotonic(camera: Camera) -> bool:
    """The lens's radial map ``r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` grows out to the image's farthest corner
    (normalised radius): a refitted k1, k2 that fold it back would put corners on two radii."""
    d = np.array(camera.dist, dtype=float)
    k1, k2 = d[0], d[1]
    k3 = d[4] if len(d) > 4 else 0.0
    corners = np.array([[0, 0], [camera.width, 0], [0, camera.height], [camera.width, camera.height]], float)
    r_max = float(np.max(np.hypot((corners[:, 0] - camera.cx) / camera.fx, (corners[:, 1] - camera.cy) / camera.fy)))
    r = np.linspace(0.0, r_max, 200)
    return bool(np.all(1 + 3 * k1 * r**2 + 5 * k2 * r**4 + 7 * k3 * r**6 > 0))


def _resolve_link_origins(camera: Camera, mode: HandEyeMode, captures, config: HandEyeConfig, T0: np.ndarray,
                          N0: np.ndarray) -> tuple[HandEyeConfig, dict | None]:
    """``config`` with ``link_origins="auto"`` decided (True where the corners show link errors) and the
    test's record (None where it was not run: not ``auto``, no candidate with the joint offsets, or
    captures without ``J_link_origins``). The joint-offset fit with the link origins from ``T0``,
    ``N0``; its ``origin_lr`` against ``variance_component_bound()``."""
    if config.link_origins != "auto":
        return config, None
    if not (config.estimator == "auto" and config.joint_offsets and can_fit_joint_offsets(captures)
            and can_fit_link_origins(captures)):
        return replace(config, link_origins=False), None
    f = fit_joint_offsets(camera, mode, T0, N0, captures, robust=config.robust, link_origins=True)
    bound = variance_component_bound()
    test = {"statistic": float(f.origin_lr), "bound": bound, "rejected": bool(f.origin_lr > bound),
            "origin_prior_std_mm": 1e3 * f.origin_prior_std_m,
            "test": "REML likelihood ratio of the joint origins' translation errors (one variance, x y z of every "
                    "joint) against none, each capture's link-pose noise a random effect in both; above "
                    f"{bound:.2f} (a 50:50 mixture of chi-square 0 and 1, 95 %) the joint-offset candidate fits "
                    "the link origins too"}
    return replace(config, link_origins=test["rejected"]), test


def calibrate_handeye(camera: Camera, captures: list[Capture], *, mode: HandEyeMode,
                      config: HandEyeConfig = HandEyeConfig(), intrinsics_rms_px: float | None = None,
                      poses_from_log: bool = False,
                      intrinsics_covariance: tuple[list[str], np.ndarray] | None = None,
                      unchecked_clock_rad_s: float | None = None) -> HandEyeResult:
    """Hand-eye calibration (see the module docstring).

    Args:
        camera: intrinsics of the camera.
        captures: link poses (FK or a pose log) with the corners seen at each.
        mode: ``eye-in-hand`` or ``eye-to-hand``.
        config: settings.
        intrinsics_rms_px: rms of the intrinsics calibration (kept for callers; the intrinsics
            check is the statistical one: would fx fy cx cy move if they were free).
        poses_from_log: the link poses come from a log (not FK): an inversion is then a likely
            convention error and the refusal says so first.
        intrinsics_covariance: (names, (P, P) matrix) of the intrinsics calibration (names among
            fx fy cx cy dist0 dist1 ...): its uncertainty is propagated into the reported
            covariance (``T`` refitted at each parameter +- 1 sigma: first order), unless the
            intrinsics are refined here. Without it the std holds the intrinsics exact.
        unchecked_clock_rad_s: the robot's largest joint speed at the image times when the images were
            paired with a moving robot by time and no clock offset was given (None otherwise): the
            warnings that blame the robot's noise or the intrinsics name the clock too.

    Raises:
        HandEyeError: degenerate motion, too few captures, or a session no consistent model fits
            (a convention, pairing, units or mode error); the message says what to change.
    """
    del intrinsics_rms_px
    if mode not in ("eye-in-hand", "eye-to-hand"):
        raise ValueError(f"mode must be eye-in-hand or eye-to-hand, got {mode!r}")
    if config.rejected_lens not in ("refit-radial", "inflate"):
        raise ValueError(f"rejected_lens must be refit-radial or inflate, got {config.rejected_lens!r}")
    captures = list(captures)
    rejected: dict[str, str] = {}
    check_motion([c.T_world_link for c in captures], min_rotation_deg=config.min_rotation_deg)
    meas_of = {c.name: fit_T_cam_board(camera, c.obj, c.uv) for c in captures}
    captures_all = list(captures)
    n0 = len(captures)

    def meas_for(caps):
        return [meas_of[c.name] for c in caps]

    # drop the worst capture while it stands far above the rest and its motion disagrees with the
    # robot's (a mis-paired row or a bad detection spoils every closed form; a convention error
    # leaves the motion angles intact), at most a third of the session
    while True:
        d = diagnose(camera, mode, captures, meas_for(captures))
        best = d["best"]
        if best is None or not np.isfinite(best[0]):
            break
        per = np.array([_rms(r) for r in reprojection(camera, mode, best[2], best[3], captures)])
        med = float(np.median(per))
        w = int(np.argmax(per))
        mis = motion_angle_mismatch_deg([c.T_world_link for c in captures], meas_for(captures))
        if per[w] > max(config.capture_outlier_factor * med, 1.0) and len(captures) > MIN_CAPTURES \
                and len(rejected) < n0 // 3 and mis[w] > max(5 * float(np.median(mis)), 0.5):
            rejected[captures[w].name] = (f"rms {per[w]:.2f} px is {per[w] / med:.1f}x the median capture, its motion "
                                          f"angles miss the robot's by {mis[w]:.1f} deg (median capture "
                                          f"{np.median(mis):.2f}) (wrong joint row or a bad detection?)")
            captures = captures[:w] + captures[w + 1:]
            check_motion([c.T_world_link for c in captures], min_rotation_deg=config.min_rotation_deg)
            continue
        break
    if not d["consistent"]:
        other = "eye-to-hand" if mode == "eye-in-hand" else "eye-in-hand"
        alt = diagnose(camera, other, captures_all, meas_for(captures_all))
        got = f"{mode} does not fit this session: {_describe(d, mode)}"
        if alt["consistent"]:
            inv = (f"the poses look inverted: as their inverses (T_<link>_world instead of T_world_<link>) the corners "
                   f"fit with {alt['best'][0]:.2f} px and the board scatters by only {alt['scatter_mm']:.1f} mm, which "
                   f"is the same as {other} with these poses; invert the poses (or use --mode {other} if the camera "
                   "really is " + ("fixed)" if other == "eye-to-hand" else "on the link)"))
            mode_hint = (f"as {other} the corners fit with {alt['best'][0]:.2f} px (board scatter "
                         f"{alt['scatter_mm']:.1f} mm): use --mode {other}")
            hint = inv if poses_from_log else mode_hint
        else:
            # a board of the wrong size scatters the board's pose as a convention error does: said so only when
            # the session fits with the board at the size the robot's motion measures
            wrong_size = None if best is None else _board_scale_refusal(camera, mode, captures, meas_for(captures),
                                                                      best[2], confirm=True)
            if wrong_size is not None:
                raise wrong_size
            hint = ("check --link, that each image is paired with its own row, the units (joints in rad, poses in m: "
                    "--units), the target's size, and that the poses are T_world_<link> (not inverted)")
        raise InconsistentSessionError(f"{got}; {hint}")
    _, method, T, N = best
    table = d["table"]
    meas = meas_for(captures)
    wrong_size = _board_scale_refusal(camera, mode, captures, meas, T)
    if wrong_size is not None:
        raise wrong_size
    link_origins_asked = config.link_origins
    config, link_test = _resolve_link_origins(camera, mode, captures, config, T, N)
    extras: dict = {}
    cands = _fit_candidates(camera, mode, captures, config, d, marginals=True, extras=extras)
    T_eiv, N_eiv, _, _, _, links_eiv, noise = cands["errors-in-variables"]   # the session's noise (for the checks)
    loos, spreads = {}, {}
    if config.leave_one_out and len(captures) > MIN_CAPTURES:
        loos, spreads = candidate_leave_one_out(camera, mode, captures, meas, config, cands)
    chosen, selection = config.estimator, None
    if config.estimator == "auto":
        chosen, selection = choose(camera, mode, captures, meas, loos, spreads, cands)
    Tr, Nr, cam, cov, kstd, links_ref, fit_noise = cands[chosen]
    loo, jk = loos.get(chosen, (None, None))
    kin = extras.get(KINEMATIC)
    # the captures as the chosen fit sees them: with the estimated joint offsets when KINEMATIC is chosen
    fit_caps = kin.captures if chosen == KINEMATIC else captures
    # a closed form has no noise model: its own jackknife
    if loo is not None and cov is None:
        J = _deg_mm_jacobian(Tr)
        cov = np.linalg.inv(J) @ jackknife_cov(loo["thetas"]) @ np.linalg.inv(J).T
    propagated = []
    # a closed form or the tied mean has no noise model of its own: how its T moves with the intrinsics is
    # taken as the maximum-likelihood fit's at that T, under the session's errors-in-variables noise model
    k_noise, k_links = (fit_noise, links_ref) if fit_noise is not None else \
        (noise, links_ref if chosen == KINEMATIC else links_eiv)
    cov_fit, cov_k = cov, None        # the fit's own, and the given intrinsics' term (no fold sees it)
    if intrinsics_covariance is not None and kstd is None and k_noise is not None:
        # the joint-offset fit: its own T at each perturbed lens (from the logged joints, as it was fitted)
        k_refit = None if chosen != KINEMATIC else (
            lambda cam: fit_joint_offsets(cam, mode, Tr, Nr, captures, robust=config.robust,
                                          link_origins=config.link_origins is True, uncertainty=False).T)
        cov_k, propagated = _intrinsics_term(camera, mode, Tr, Nr, fit_caps, config, k_noise, k_links,
                                             *intrinsics_covariance, refit=k_refit)
        cov = cov + cov_k
    bias = None
    if kstd is None and config.check_intrinsics:
        # before the whole-procedure jackknife: a refit redoes everything, that jackknife included
        bias = intrinsics_bias(camera, mode, fit_caps, Tr, Nr, k1_var_given=_given_k1_variance(intrinsics_covariance),
                               joint_directions=kin.directions if chosen == KINEMATIC else None,
                               origins=(kin.origin_offsets_m, kin.origin_prior_std_m)
                               if chosen == KINEMATIC and kin.origin_offsets_m is not None else None,
                               radial=config.rejected_lens == "refit-radial")
    if bias is not None and bias["rejected"] and config.rejected_lens == "refit-radial":
        bias["std_before"] = _std_dict(_deg_mm_jacobian(Tr) @ cov @ _deg_mm_jacobian(Tr).T)
        # the refit decides the link origins again, under its own lens: a missing distortion's residuals hid the link
        # errors of 8 in 9 simulated sessions with both (bench/RESULTS.md, session 17)
        refit = _refit_radial(camera, captures_all, mode=mode, config=replace(config, link_origins=link_origins_asked),
                              poses_from_log=poses_from_log, intrinsics_covariance=intrinsics_covariance, bias=bias,
                              unchecked_clock_rad_s=unchecked_clock_rad_s)
        if refit is not None:
            return refit
        bias["refit_failed"] = True
    whole = None
    # a near tie: the folds choose from their own nested leave-one-out, as the tool would on them; not
    # when the tied mean is chosen: it does not flip between its members (``select_with_mean``), its
    # folds average the members refitted on them, the membership from the session's leave-one-out
    rivals = near_tie(selection) if chosen != TIED_MEAN else []
    if config.whole_procedure_folds and len(captures) > MIN_CAPTURES:
        wp = whole_procedure_jackknife(camera, mode, captures, meas, config, Tr,
                                       loos={k: v[0] for k, v in loos.items()}, spreads=spreads, noise=noise,
                                       nested=[chosen, *rivals] if rivals else ())
        if wp is not None:
            # the chosen fit linearised capture by capture, where it has a noise model of its own: the test's null
            scores, reported = None, "model"
            if chosen == KINEMATIC:
                scores = kin.scores
            elif chosen in ESTIMATORS:
                # reprojection's own noise model pins the link poses at the encoder floors, which the session's
                # learned one (errors-in-variables') says is too little: its null draws the data from the latter
                learned = noise if chosen == "reprojection" and config.estimate_noise else None
                scores = gtsam_capture_scores(camera, mode, captures, config, cands[chosen], noise_of_data=learned)
                reported = "cluster" if chosen == "reprojection" else "model"
            cov, whole = honest_covariance(cov_fit, Tr, wp, scores=scores, reported=reported, cov_extra=cov_k)
    if bias is not None:
        bias["std_before"] = _std_dict(_deg_mm_jacobian(Tr) @ cov @ _deg_mm_jacobian(Tr).T)
        if bias["rejected"]:
            b = np.asarray(bias["b_local"])
            cov = cov + np.outer(b, b)
    resid = reprojection(cam, mode, Tr, Nr, fit_caps)
    rms = _rms(resid)
    scatter_mm, scatter_deg = board_scatter(mode, Tr, [c.T_world_link for c in fit_caps], meas)
    scale = board_scale(mode, Tr, [c.T_world_link for c in fit_caps], meas)
    warnings = []
    if scale["significant"]:
        warnings.append(
            f"{_board_scale_message(scale)}: a board printed scaled (fit to page), a wrong square size in the target "
            f"file, a lens given wrong, or a scale error in the robot's translations; it moves the hand-eye "
            f"translation by about {scale['shift_mm']:.1f} mm, which the reported std does not include: measure the "
            "printed squares")
    joint_offsets = None
    if kin is not None:
        kloo = loos.get(KINEMATIC, (None,))[0]
        joint_offsets = {
            "used": chosen == KINEMATIC, "deg": np.rad2deg(kin.delta_rad).tolist(),
            "std_deg": np.rad2deg(kin.delta_std_rad).tolist(), "determined": int(kin.directions.shape[1]),
            "leave_one_out_rms_px": None if kloo is None else kloo["rms_px"],
            **({} if kin.origin_offsets_m is None else {
                "origin_offsets_mm": (1e3 * kin.origin_offsets_m).tolist(),     # x y z per joint of ``joints``
                "origin_prior_std_mm": 1e3 * kin.origin_prior_std_m}),
            **({} if link_test is None else {"link_error_test": link_test}),
            "note": "constant offsets of the joints (the columns of the joint log, base first) that make the corners fit, "
                    "minimum norm over those the session cannot tell from T and the board pose (0 there: for "
                    "the Panda joint 7 about the flange, joint 1 about the base); when used, T is for the arm "
                    "with them added"}
        if chosen == KINEMATIC:
            big = np.argsort(-np.abs(kin.delta_rad))[:3]
            other = selection["leave_one_out_rms_px"] if selection else {}
            at_logged = min((v for k, v in other.items() if k != KINEMATIC), default=float("nan"))
            warnings.append(
                "the arm's joints look offset from its nominal kinematics: with constant joint offsets freed the "
                f"left-out captures are predicted at {loo['rms_px']:.2f} px, at the logged joints at best "
                f"{at_logged:.2f} px; estimated offsets " + ", ".join(
                    f"joint {k + 1} {np.rad2deg(kin.delta_rad[k]):+.3f} deg" for k in sorted(big))
                + "; the hand-eye transform is for the arm with these offsets added to its joints"
                + (" and its joint origins moved by the errors estimated" if kin.origin_offsets_m is not None else "")
                + " (the rig file written keeps them, robot.joint_offsets_rad"
                + (", robot.origin_offsets_m" if kin.origin_offsets_m is not None else "") + ", and its FK applies them)")
    if whole is not None and whole["inflated"]:      # (a chosen closed form's "model" is its own jackknife)
        worst = max(whole["inflated"], key=lambda a: whole["std_ratio"][a])
        unit = "deg" if worst.endswith("deg") else "mm"
        warnings.append(
            f"the whole procedure refitted from scratch on {whole['folds']} leave-out subsets spreads "
            f"{', '.join(a.split('_')[0] for a in whole['inflated'])} beyond the noise model's std (worst "
            f"{worst.split('_')[0]}: {whole['std'][worst]:.3g} {unit}, {whole['std_ratio'][worst]:.1f}x; "
            f"{whole['folds']} folds explain up to "
            f"{whole.get('bound_std_ratio_per_axis', {}).get(worst, whole['bound_std_ratio']):.2f}x; folds chose "
            + ", ".join(f"{v} {k}" for k, v in sorted(whole["chosen"].items()))
            + "): the session's errors are not the model's (kinematics, intrinsics, board), "
            + ("the jackknife's std less its expected excess under the model is reported"
               if "expected_std_ratio" in whole else "the larger std is reported"))
    if bias is not None and bias["rejected"]:
        warnings.append(
            f"{_lens_rejection(bias)}: a lens given wrong biases the hand-eye by about {_lens_shift(bias)}, "
            "which the reported std now includes"
            + ("; redoing it with k1, k2 where the corners put them failed (a radial map that folds back inside the "
               "image, or a session no model fits with it), so the given lens is kept" if bias.get("refit_failed")
               else "") + "; recalibrate the intrinsics (with distortion) or pass --refine-intrinsics"
            + clock_caveat(unchecked_clock_rad_s))
    noisy = (noise.sigma_px > NOISY_SIGMA_PX or noise.prior_trans_m > NOISY_PRIOR_FACTOR * config.prior_trans_m
             or noise.prior_rot_rad > NOISY_PRIOR_FACTOR * config.prior_rot_rad)
    if noisy:
        held = f", leave-one-capture-out prediction {loo['rms_px']:.2f} px / {loo['rms_mm']:.1f} mm" if loo else ""
        warnings.append(f"a consistent session with real-robot noise: rms {rms:.2f} px, the board's pose scatters by "
                        f"{scatter_mm:.1f} mm / {scatter_deg:.2f} deg across captures{held}; estimated from the session: "
                        f"corner noise {noise.sigma_px:.2f} px, robot-pose noise {1e3 * noise.prior_trans_m:.2f} mm / "
                        f"{np.rad2deg(noise.prior_rot_rad):.3f} deg per capture (the reported std includes it)"
                        + clock_caveat(unchecked_clock_rad_s))
    if kstd is None:
        # the consistency check: would fx, fy, cx, cy move if they were free? (a 1 % focal error
        # barely raises the residuals but moves the translation by millimetres). Under the noise
        # learned from the session whichever estimator reports: with the link poses held at the
        # logged ones (reprojection's encoder floors) real robot-pose noise reads as wrong intrinsics
        check = HandEyeConfig(**{**config.__dict__, "refine_intrinsics": True})
        _, _, cam_free, _, kfree, _, _ = _refine_gtsam(camera, mode, T_eiv, N_eiv, captures, check, noise.sigma_px,
                                                       estimate_noise=False, noise=noise, init_links=links_eiv)
        moved = {n: getattr(cam_free, n) - getattr(camera, n) for n in ("fx", "fy", "cx", "cy")}
        big = [n for n, dv in moved.items() if abs(dv) > 4 * kfree[n]]
        if big:
            warnings.append(f"these images want {', '.join(f'{n} {moved[n]:+.2f} px' for n in big)} (more than "
                            "4 sigma): the intrinsics look inconsistent with the hand-eye data; refine them "
                            "(--refine-intrinsics) or recalibrate" + clock_caveat(unchecked_clock_rad_s))
    else:
        moved = {n: (getattr(cam, n) - getattr(camera, n)) for n in ("fx", "fy", "cx", "cy")}
        big = [n for n, dv in moved.items() if abs(dv) > 3 * kstd[n]]
        if big:
            warnings.append(f"refining the intrinsics moved {', '.join(f'{n} by {moved[n]:+.2f} px' for n in big)} "
                            "(more than 3 sigma): the intrinsics calibration does not match these images")
    consistency = {"closed_form_spread_mm": d["spread_mm"], "closed_form_spread_deg": d["spread_deg"],
                   "board_scatter_mm": scatter_mm, "board_scatter_deg": scatter_deg,
                   "scatter_limit_mm": d["scatter_limit_mm"], "scatter_limit_deg": SCATTER_LIMIT_DEG,
                   "board_scale": scale["scale"], "board_scale_std": scale["std"]}
    noise_out = {"sigma_px": noise.sigma_px, "robot_pose_mm": 1e3 * noise.prior_trans_m,
                 "robot_pose_deg": float(np.rad2deg(noise.prior_rot_rad)),
                 "corners_downweighted": int(sum(int(np.sum(w < 1)) for w in noise.corner_weights)),
                 "estimated": config.estimate_noise, "intrinsics_uncertainty_included": propagated}
    return HandEyeResult(mode=mode, T=Tr, T_nuisance=Nr, camera=cam, covariance=cov, method=method,
                         closed_forms=table, rms_px=rms,
                         per_capture_rms_px={c.name: _rms(r) for c, r in zip(captures, resid)},
                         captures_used=[c.name for c in captures], captures_rejected=rejected,
                         warnings=warnings, intrinsics_std=kstd, noise=noise_out, loo=loo, jackknife_std=jk,
                         consistency=consistency, estimator=chosen, selection=selection, whole_procedure=whole,
                         intrinsics_bias=bias, joint_offsets=joint_offsets)
