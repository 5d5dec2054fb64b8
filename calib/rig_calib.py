"""The whole rig from one capture session (``anyview calib rig``, CONTRACT.md "Calibration session").

Unknowns, one gtsam graph: ``T_link_cam`` of every wrist camera, ``T_world_cam`` of every fixed
camera, the board pose (``T_world_board`` for a fixed board, ``T_link_board`` for a board riding
on a link), one link pose per capture that needs the robot (a wrist camera's image, or a fixed
camera's image of a board on a link) under a prior from FK of the joints interpolated at the
image's robot time ``t_cam - offset``, and with ``intrinsics: refine`` fx, fy, cx, cy per camera.
With ``intrinsics: calibrate`` each camera's intrinsics are first calibrated from its own views of the
session (``calib.intrinsics.calibrate_intrinsics``, as ``calib intrinsics`` does: outlier rejection,
distortion selection, uncertainty; ``session_intrinsics``), then their fx, fy, cx, cy refined in the
graph as with ``refine`` (the distortion stays the calibration's). That needs several poses of the board
in the camera: a wrist camera, or a fixed camera with the board on a link. A fixed camera looking at a
fixed board sees one view: it keeps the rig's intrinsics, held as with ``keep`` (one view of a plane
neither calibrates nor usefully refines a lens: ``refine`` leaves such a camera's pose tens of mm
uncertain), and is refused without them (``calib.session.one_pose_refusal``).
Corner reprojection factors for every camera share the board pose: that is what locates the
fixed cameras in the world when the board stays put (``through: board``); a camera whose pose
follows from the robot's kinematics is ``through: fk``.

Views counted honestly: a fixed camera looking at a fixed board sees the same frame at every
capture, so its images are averaged into one view (corners per id), whose noise is estimated from
its own residuals with a floor of ``BIAS_FLOOR_PX`` (OpenCV's subpixel corners carry a
0.05-0.065 px bias per view that no repetition averages away, NOTES.md).

Clock offset (camera minus robot): given, or estimated by a 1-D search over the offset with the
graph re-solved at each value (the noise model fixed), its std from the curvature of the profile
(``var = 1 / d^2 E / d offset^2``, ``E`` gtsam's error, half the whitened chi-square), and its
uncertainty carried into every pose's covariance (``g g^T var``, ``g`` the poses' derivative).
The default estimates it when the robot moves during the captures (joint speed at the image
times above ``MOVING_RAD_S``), else takes 0. A given offset on a moving robot is checked against the
same search (``check_given_offset``): kept, but flagged in ``calibration.session.time_offset_check``
when the session's motion puts the offset elsewhere.

Initialisation: OpenCV's closed forms (``calib.handeye.diagnose``: every ``calibrateHandEye`` and
``calibrateRobotWorldHandEye`` method, the best by reprojection) for the cameras through FK, the
PnP pose composed with the board's world pose for the fixed cameras.
"""

from __future__ import annotations

import datetime as _dt
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from rigtools.camera import Camera
from rigtools.errors import InputError
from rigtools.logs import JointTable, frame_index_hint, joints_at
from rigtools.se3 import compose, invert, rotvec_from_matrix, transform_points

from . import handeye
from .intrinsics import IntrinsicsConfig, IntrinsicsResult, fit_T_cam_board
from .session import Session, one_pose_refusal

BIAS_FLOOR_PX = 0.05      # per-view corner bias of OpenCV's subpixel corners: a floor for an averaged view
MIN_SIGMA_PX = 0.02
MISMATCH_MIN_DEG = 2.0    # a capture's motion-angle mismatch above this (and 5x the median) is rejected
REJECT_SIGMA = 10.0       # a corner this many sigma off is a detection error: weight 0 (below: Huber)
SPEED_WINDOW_S = 0.05    # joint speed at an image: over +- this
MOVING_RAD_S = 0.01       # median joint speed at the image times above this: the robot moves during captures
OFFSET_BOUND_S = 0.2      # the estimated clock offset is searched within +- this
OFFSET_STEP_S = 0.004     # step of the profile's curvature (and of the poses' derivative)


@dataclass(frozen=True)
class RigCalibConfig:
    """Settings of ``calibrate_rig``.

    Attributes:
        intrinsics: ``keep`` the rig's intrinsics, ``refine`` fx, fy, cx, cy per camera, or ``calibrate`` them
            from the session's own views first (``session_intrinsics``) and refine those; a camera the session
            cannot calibrate keeps the rig's intrinsics, held as with ``keep`` (one view refines no lens either).
        session_intrinsics: the settings of that calibration (its ``model`` is each camera's, from the rig).
        time_offset: ``auto`` (estimate when the robot moves at the image times, else 0), ``estimate``,
            or the camera-minus-robot offset in seconds.
        prior_rot_rad, prior_trans_m: 1-sigma per axis of a link pose from FK (encoder noise).
        leave_one_out: refit without each robot capture (prediction error and jackknife std).
    """

    intrinsics: Literal["keep", "refine", "calibrate"] = "keep"
    time_offset: Literal["auto", "estimate"] | float = "auto"
    prior_rot_rad: float = 1.5e-4
    prior_trans_m: float = 5e-5
    leave_one_out: bool = True
    session_intrinsics: IntrinsicsConfig = IntrinsicsConfig()


@dataclass(frozen=True, eq=False)
class View:
    """Corners one camera saw, with the link whose pose places it (or the board) at that time.

    Attributes:
        camera: camera name.
        name: image file name (the first of an averaged view).
        obj: (M, 3) board points; uv: (M, 2) pixels (the mean over ``n_images`` images).
        t_cam_s: camera-clock time relative to the session's reference, or None when no link is needed.
        n_images: images averaged into this view (a fixed camera looking at a fixed board).
        method: the detector that found the target (``calib.detect.Detection.method``; the first image's for
            an averaged view).
    """

    camera: str
    name: str
    obj: np.ndarray
    uv: np.ndarray
    t_cam_s: float | None
    n_images: int = 1
    method: str = ""


@dataclass(eq=False)
class RigSolution:
    """What ``calibrate_rig`` found.

    Attributes:
        T_parent_cam: camera -> (4, 4) ``T_link_cam`` (wrist) or ``T_world_cam`` (fixed).
        covariance: camera -> (6, 6) over (rx ry rz tx ty tz), gtsam local coordinates of the pose.
        T_board: ``T_world_board`` (fixed board) or ``T_<link>_board``.
        cameras: camera -> intrinsics used (refined if asked).
        time_offset_s, time_offset_std_s: camera minus robot clock (std 0 when given).
        time_offset_source: ``estimated``, ``given`` or ``static`` (robot still at the images: 0).
        blocks: camera -> its ``calibration.handeye`` mapping; session: the ``calibration.session`` one
            (with ``time_offset_check`` when a given offset was checked: ``check_given_offset``).
        intrinsics: camera -> its calibration from the session's views (``intrinsics: calibrate``), which the
            graph started from; a camera that kept the rig's intrinsics has none.
    """

    T_parent_cam: dict[str, np.ndarray]
    covariance: dict[str, np.ndarray]
    T_board: np.ndarray
    cameras: dict[str, Camera]
    time_offset_s: float
    time_offset_std_s: float
    time_offset_source: str
    blocks: dict[str, dict] = field(default_factory=dict)
    session: dict = field(default_factory=dict)
    intrinsics: dict[str, IntrinsicsResult] = field(default_factory=dict)


# ---- detection ----------------------------------------------------------------------------------

def detect_views(session: Session, *, progress: bool = False) -> tuple[list[View], dict[str, str]]:
    """Detect the target in every image; average a fixed camera's images of a fixed board into one view.

    Returns:
        The views and, per image without a target (``camera/name``), the reason.
    """
    from .detect import NotFound, detect
    from .pipeline import TargetChecks, read_gray

    target = session.target
    obj_all = target.object_points()
    views, skipped = [], {}
    todo = [im for c in session.cameras for im in session.images[c]]
    it = todo
    if progress:
        import tqdm
        it = tqdm.tqdm(todo, desc="detecting", unit="image", leave=False)
    found: dict[str, list] = {c: [] for c in session.cameras}
    checks = {c: TargetChecks(target) for c in session.cameras}   # a board one corner short, the other ChArUco layout
    for im in it:
        gray = read_gray(im.path)
        det = detect(target, gray)
        checks[im.camera].add(im.path.name, gray, det)
        if isinstance(det, NotFound):
            skipped[f"{im.camera}/{im.path.name}"] = det.reason
            continue
        found[im.camera].append((im, det))
    for c in session.cameras:
        checks[c].run(images=session.root / c, target_file=session.target_file)
    for c in session.cameras:
        rc = session.rig.cameras[c]
        needs_link = rc.mount is not None or session.board_link is not None
        if needs_link:
            views += [View(c, im.path.name, obj_all[d.ids], d.uv, im.t_cam_s, method=d.method) for im, d in found[c]]
        elif found[c]:
            ids = np.unique(np.concatenate([d.ids for _, d in found[c]]))
            acc = {int(i): [] for i in ids}
            for _, d in found[c]:
                for i, p in zip(d.ids, d.uv):
                    acc[int(i)].append(p)
            keep = [i for i in acc if len(acc[i]) * 2 >= len(found[c])]
            uv = np.array([np.mean(acc[i], axis=0) for i in keep])
            views.append(View(c, found[c][0][0].path.name, obj_all[keep], uv, None, len(found[c]),
                              method=found[c][0][1].method))
    return views, skipped


# ---- intrinsics from the session (``intrinsics: calibrate``) ------------------------------------

def session_intrinsics(session: Session, views: list[View], *, config: IntrinsicsConfig = IntrinsicsConfig()
                       ) -> tuple[dict[str, IntrinsicsResult], dict[str, str]]:
    """Each camera's intrinsics calibrated from its own views of the session.

    ``calib.intrinsics.calibrate_intrinsics`` on the camera's detections, one view per image, with the rig's
    model (``opencv`` where the rig gave none): outlier rejection, distortion selection and uncertainty as
    ``calib intrinsics`` has them. A fixed camera looking at a fixed board sees one view (``detect_views``
    averages its images: the board never moves in it) and is not calibrated, nor is a camera with too few
    usable views; either keeps the rig's intrinsics, or is refused without them.

    Args:
        session: the loaded session (``load_session(intrinsics_optional=True)`` for cameras without intrinsics).
        views: from ``detect_views``.
        config: the calibration's settings; its ``model`` is replaced by each camera's.

    Returns:
        camera -> its calibration (``detection_methods`` filled), and camera -> why the rig's intrinsics are kept.

    Raises:
        InputError: a camera of ``Session.without_intrinsics`` that the session cannot calibrate.
    """
    from dataclasses import replace

    from . import intrinsics as intr

    results: dict[str, IntrinsicsResult] = {}
    kept: dict[str, str] = {}
    for c in session.cameras:
        rc = session.rig.cameras[c]
        if rc.mount is None and session.board_link is None:
            if c in session.without_intrinsics:
                raise one_pose_refusal(c, source=session.rig.source)
            kept[c] = ("a fixed camera looking at a fixed board sees it from one pose only, from which no intrinsics "
                       "follow")
            continue
        own = [v for v in views if v.camera == c]
        cam = rc.camera
        try:
            res = intr.calibrate_intrinsics([intr.View(v.name, np.arange(len(v.obj)), v.obj, v.uv) for v in own],
                                            width=cam.width, height=cam.height, config=replace(config, model=cam.model))
        except ValueError as exc:
            why = f"{exc} (the target found in {len(own)} of its {len(session.images[c])} images)"
            if c in session.without_intrinsics:
                raise InputError(f"camera '{c}': its intrinsics cannot be calibrated from this session: {why}; give "
                                 "them in the rig or calibrate it first with anyview calib intrinsics",
                                 source=session.root / c) from None
            kept[c] = f"too few views to calibrate it from the session: {why}"
            continue
        res.detection_methods = {v.name: v.method for v in own}
        results[c] = res
    return results, kept


def _intrinsics_source(mode: str, camera: str, calibrated: dict, kept: dict[str, str]) -> str:
    """What a camera's intrinsics in the result came from (``calibration.handeye.intrinsics_source``)."""
    if camera in calibrated:
        return "calibrated from the session's images (calibration.intrinsics), then fx, fy, cx, cy refined in the graph"
    if mode == "refine":
        return "the rig's, then fx, fy, cx, cy refined in the graph"
    return "the rig's, kept" + (f" ({kept[camera]})" if camera in kept else "")


# ---- the graph ----------------------------------------------------------------------------------

def _symbols(session: Session):
    import gtsam

    cam_key = {c: gtsam.symbol("c", i) for i, c in enumerate(session.cameras)}
    k_key = {c: gtsam.symbol("k", i) for i, c in enumerate(session.cameras)}
    return cam_key, k_key, gtsam.symbol("b", 0)


def _factor(camera: Camera, view: View, *, form: str, keys: list, const_L: np.ndarray | None, refine: bool,
            sw: np.ndarray):
    """A corner reprojection factor: ``form`` ``eye-in-hand`` (``p_c = inv(T) inv(L) N p``) or
    ``eye-to-hand`` (``p_c = inv(T) L N p``); ``L`` a variable (keys[2]) or the constant ``const_L``
    (a fixed camera and a fixed board: identity); ``sw`` (M,) each corner's sqrt(weight) / sigma px.
    Jacobians on the right, gtsam's convention."""
    import gtsam

    p_board, obs = view.obj, view.uv
    nk = 3 if const_L is None else 2

    def error(this, v, H):
        ks = this.keys()
        T = v.atPose3(ks[0]).matrix()
        N = v.atPose3(ks[1]).matrix()
        L = const_L if const_L is not None else v.atPose3(ks[2]).matrix()
        cam = camera
        if refine:
            k = v.atVector(ks[nk])
            cam = camera.with_intrinsics(K=np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]]))
        RN, tN, RL, tL, RT, tT = N[:3, :3], N[:3, 3], L[:3, :3], L[:3, 3], T[:3, :3], T[:3, 3]
        p_n = p_board @ RN.T + tN
        p_l = (p_n - tL) @ RL if form == "eye-in-hand" else p_n @ RL.T + tL
        p_c = (p_l - tT) @ RT
        uv, Jc, xd = handeye._pixel_jacobian(cam, p_c, jacobian=H is not None)
        if H is not None:
            eye = np.broadcast_to(np.eye(3), p_c.shape + (3,))
            dT = np.concatenate([handeye._skew(p_c), -eye], axis=-1)
            if form == "eye-in-hand":
                dL = np.concatenate([handeye._skew(p_l), -eye], axis=-1)
                dpn = RL.T
            else:
                dL = np.concatenate([-RL @ handeye._skew(p_n), np.broadcast_to(RL, p_n.shape[:1] + (3, 3))], axis=-1)
                dpn = RL
            dN = np.concatenate([-RN @ handeye._skew(p_board), np.broadcast_to(RN, p_board.shape[:1] + (3, 3))],
                                axis=-1)
            Jc = Jc * sw[:, None, None]                       # (M, 2, 3), rows weighted per corner
            H[0] = np.asfortranarray((Jc @ dT).reshape(-1, 6))
            H[1] = np.asfortranarray((Jc @ RT.T @ dpn @ dN).reshape(-1, 6))
            if const_L is None:
                H[2] = np.asfortranarray((Jc @ RT.T @ dL).reshape(-1, 6))
            if refine:
                Jk = np.zeros((len(p_c), 2, 4))
                Jk[:, 0, 0], Jk[:, 1, 1], Jk[:, 0, 2], Jk[:, 1, 3] = xd[:, 0], xd[:, 1], 1.0, 1.0
                H[nk] = np.asfortranarray((Jk * sw[:, None, None]).reshape(-1, 4))
        return ((uv - obs) * sw[:, None]).reshape(-1)

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(2 * len(obs)), keys, error)


class _Problem:
    """The session's graph at a given clock offset (views, link priors, noise model); ``refined``: the cameras
    whose fx, fy, cx, cy are variables."""

    def __init__(self, session: Session, views: list[View], cameras: dict[str, Camera], cfg: RigCalibConfig, *,
                 refined: tuple[str, ...] = ()):
        self.session, self.views, self.cameras, self.cfg = session, views, dict(cameras), cfg
        self.refined = tuple(refined)
        self.robot = session.rig.robot() if any(v.t_cam_s is not None for v in views) else None
        self.cam_key, self.k_key, self.b_key = _symbols(session)
        self.link_views = [i for i, v in enumerate(views) if v.t_cam_s is not None]
        self.sigma_px = {c: 0.3 for c in session.cameras}
        self.weights = [np.ones(len(v.obj)) for v in views]

    def copy(self) -> "_Problem":
        """The same graph with its own noise model (sigma per camera, corner weights)."""
        other = _Problem.__new__(_Problem)
        other.__dict__.update(self.__dict__)
        other.sigma_px, other.weights = dict(self.sigma_px), [w.copy() for w in self.weights]
        return other

    def link_name(self, view: View) -> str:
        rc = self.session.rig.cameras[view.camera]
        return rc.mount if rc.mount is not None else self.session.board_link

    def link_poses(self, offset_s: float) -> dict[int, np.ndarray]:
        """View index -> ``T_world_link`` from FK of the joints at ``t_cam - offset``."""
        out = {}
        for i in self.link_views:
            v = self.views[i]
            q = joints_at(self.session.joints, np.array([v.t_cam_s - offset_s]))
            names = self.robot.joint_names(self.link_name(v))
            idx = [self.session.joints.joint_names.index(n) for n in names]
            out[i] = self.robot.fk(q[:, idx], self.link_name(v))[0]
        return out

    def form(self, view: View) -> str:
        return "eye-in-hand" if self.session.rig.cameras[view.camera].mount is not None or \
            self.session.board_link is None else "eye-to-hand"

    def graph(self, offset_s: float, skip: int | None = None):
        import gtsam

        links = self.link_poses(offset_s)
        prior = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[self.cfg.prior_rot_rad] * 3, [self.cfg.prior_trans_m] * 3])
        g = gtsam.NonlinearFactorGraph()
        for i, v in enumerate(self.views):
            if i == skip:
                continue
            keys = [self.cam_key[v.camera], self.b_key]
            const = None
            if v.t_cam_s is not None:
                keys.append(gtsam.symbol("l", i))
                g.add(gtsam.PriorFactorPose3(keys[-1], gtsam.Pose3(links[i]), prior))
            else:
                const = np.eye(4)
            refine = v.camera in self.refined
            if refine:
                keys.append(self.k_key[v.camera])
            g.add(_factor(self.cameras[v.camera], v, form=self.form(v), keys=keys, const_L=const, refine=refine,
                          sw=np.sqrt(self.weights[i]) / self.sigma_px[v.camera]))
        for c in self.refined:
            cam = self.cameras[c]
            g.add(gtsam.PriorFactorVector(self.k_key[c], np.array([cam.fx, cam.fy, cam.cx, cam.cy]),
                                          gtsam.noiseModel.Isotropic.Sigma(4, 0.05 * cam.fx)))
        return g, links

    def values(self, T_parent_cam: dict, T_board: np.ndarray, links: dict):
        import gtsam

        vals = gtsam.Values()
        for c, T in T_parent_cam.items():
            vals.insert(self.cam_key[c], gtsam.Pose3(T))
        vals.insert(self.b_key, gtsam.Pose3(T_board))
        for i, L in links.items():
            vals.insert(gtsam.symbol("l", i), gtsam.Pose3(L))
        for c in self.refined:
            cam = self.cameras[c]
            vals.insert(self.k_key[c], np.array([cam.fx, cam.fy, cam.cx, cam.cy]))
        return vals

    def solve(self, offset_s: float, init, skip: int | None = None):
        """(gtsam error, result values) of the graph at ``offset_s``, warm-started from ``init``."""
        import gtsam

        g, _ = self.graph(offset_s, skip)
        vals = gtsam.Values()
        for key in g.keyVector():
            if not vals.exists(key):
                vals.insert(key, init.atPose3(key) if _is_pose(init, key) else init.atVector(key))
        res = handeye._optimize(g, vals)
        return g.error(res), res, g

    # -- reading a result
    def pose(self, res, key) -> np.ndarray:
        return res.atPose3(key).matrix()

    def camera_at(self, res, c) -> Camera:
        if c not in self.refined:
            return self.cameras[c]
        k = res.atVector(self.k_key[c])
        return self.cameras[c].with_intrinsics(K=np.array([[k[0], 0, k[2]], [0, k[1], k[3]], [0, 0, 1.0]]))

    def T_cam_board(self, res, i: int, L: np.ndarray | None = None) -> np.ndarray:
        """Board pose in view i's camera (its link pose from ``res`` unless ``L`` is given)."""
        import gtsam

        v = self.views[i]
        T = self.pose(res, self.cam_key[v.camera])
        N = self.pose(res, self.b_key)
        if v.t_cam_s is None:
            return compose(invert(T), N)
        L = self.pose(res, gtsam.symbol("l", i)) if L is None else L
        return handeye.T_cam_board(self.form(v), T, N, L)

    def residuals(self, res, i: int, L: np.ndarray | None = None) -> np.ndarray:
        v = self.views[i]
        return self.camera_at(res, v.camera).project(transform_points(self.T_cam_board(res, i, L), v.obj)) - v.uv

    def reestimate_noise(self, res) -> None:
        """Per camera corner sigma from its residuals (floors: ``MIN_SIGMA_PX``, and ``BIAS_FLOOR_PX`` for
        an averaged view)."""
        for c in self.session.cameras:
            idx = [i for i, v in enumerate(self.views) if v.camera == c]
            if not idx:
                continue
            r = [np.linalg.norm(self.residuals(res, i), axis=1) for i in idx]
            w = np.concatenate([self.weights[i] for i in idx])
            rr = np.concatenate(r)
            dof = max(2 * float(np.sum(w > 0)) - 6, 1)
            s = float(np.sqrt(np.sum(w * rr ** 2) / dof))
            floor = BIAS_FLOOR_PX if any(self.views[i].n_images > 1 for i in idx) else MIN_SIGMA_PX
            self.sigma_px[c] = max(s, floor)
            for i, ri in zip(idx, r):      # Huber per corner, a corner beyond REJECT_SIGMA sigma dropped
                u = ri / self.sigma_px[c]
                self.weights[i] = np.where(u <= handeye.HUBER_K, 1.0, np.where(u <= REJECT_SIGMA, handeye.HUBER_K
                                                                                / np.maximum(u, 1e-12), 0.0))

    def corners_rejected(self, c: str) -> int:
        return int(sum(np.sum(self.weights[i] == 0) for i, v in enumerate(self.views) if v.camera == c))


def _is_pose(values, key) -> bool:
    import gtsam

    return gtsam.Symbol(key).chr() != ord("k")


# ---- initialisation -----------------------------------------------------------------------------

def _initial(problem: _Problem, offset_s: float) -> tuple[dict, np.ndarray, dict]:
    """Closed forms for the cameras through FK, PnP through the board for the fixed ones.

    Returns T_parent_cam per camera, the board pose and each FK camera's closed-form table."""
    s, views = problem.session, problem.views
    links = problem.link_poses(offset_s)
    through_fk = [c for c in s.cameras if s.rig.cameras[c].mount is not None or s.board_link is not None]
    T0, tables, T_board = {}, {}, None
    for c in through_fk:
        idx = [i for i in problem.link_views if views[i].camera == c]
        caps = [handeye.Capture(views[i].name, links[i], views[i].obj, views[i].uv) for i in idx]
        mode = problem.form(views[idx[0]]) if idx else "eye-in-hand"
        try:
            handeye.check_motion([cp.T_world_link for cp in caps], min_rotation_deg=10.0)
        except handeye.HandEyeError as exc:
            raise InputError(f"camera '{c}': {exc}", source=s.root) from None
        cam = problem.cameras[c]
        meas = [fit_T_cam_board(cam, cp.obj, cp.uv) for cp in caps]
        d = handeye.diagnose(cam, mode, caps, meas)
        if not d["consistent"]:
            kind = "wrist" if mode == "eye-in-hand" else "fixed"
            raise InputError(f"camera '{c}': the session does not fit a {kind} "
                             f"camera: {handeye._describe(d, mode)}; check the camera's mount, the board setting and "
                             "that joints.csv belongs to these images"
                             + frame_index_hint([im.path.name for im in s.images[c]]), source=s.root)
        _, method, T, N = d["best"]
        wrong_size = handeye._board_scale_refusal(cam, mode, caps, meas, T)
        if wrong_size is not None:
            raise InputError(f"camera '{c}': {wrong_size}", source=s.root)
        T0[c], tables[c] = T, {"best": method, "table": d["table"]}
        if T_board is None:
            T_board = N
    if T_board is None:
        raise InputError("board: fixed needs at least one camera on the robot (a wrist camera) to locate the board in "
                         "the world; the fixed cameras alone see it from fixed places only",
                         source=s.root / "session.yaml")
    for i, v in enumerate(views):
        if v.camera in T0:
            continue
        T0[v.camera] = compose(T_board, invert(fit_T_cam_board(problem.cameras[v.camera], v.obj, v.uv)))
    return T0, T_board, tables


def _reject_captures(problem: _Problem, offset_s: float) -> tuple[list[View], dict[tuple[str, str], str]]:
    """Drop a robot capture whose board motion disagrees with the link's (``handeye.motion_angle_mismatch_deg``
    above ``max(5 x median, MISMATCH_MIN_DEG)``: a wrong corner order or a bad detection), at most a third of a
    camera's captures, worst first. Returns the views kept and (camera, image) -> reason."""
    views, rejected = list(problem.views), {}
    links = problem.link_poses(offset_s)
    for c in problem.session.cameras:
        idx = [i for i in problem.link_views if views[i].camera == c]
        drop: list[int] = []
        while len(idx) - len(drop) > handeye.MIN_CAPTURES and len(drop) < len(idx) // 3:
            keep = [i for i in idx if i not in drop]
            cam = problem.cameras[c]
            meas = [fit_T_cam_board(cam, views[i].obj, views[i].uv) for i in keep]
            mis = handeye.motion_angle_mismatch_deg([links[i] for i in keep], meas)
            w = int(np.argmax(mis))
            med = float(np.median(mis))
            if mis[w] <= max(5 * med, MISMATCH_MIN_DEG):
                break
            drop.append(keep[w])
            rejected[(c, views[keep[w]].name)] = (f"its board motion misses the robot's by {mis[w]:.1f} deg (median "
                                                  f"capture {med:.2f} deg): a wrong corner order or a bad detection")
    kept = [v for i, v in enumerate(views) if (v.camera, v.name) not in rejected]
    return kept, rejected


# ---- the clock offset ---------------------------------------------------------------------------

def joint_speeds_rad_s(log: JointTable, t_robot_s: np.ndarray) -> np.ndarray:
    """(M,) the largest joint speed (rad/s) at each of the robot-clock times ``t_robot_s`` (M,).

    Central differences over +- SPEED_WINDOW_S (clipped to the log's span; relative times: exact
    differences), so that encoder noise of a still robot (5e-5 rad per row at 200 Hz) reads as
    ~1e-3 rad/s, not as motion. ``calib handeye`` decides with it, as ``robot_moving`` does, whether
    an unchecked clock offset matters."""
    t = np.asarray(t_robot_s, dtype=np.float64).reshape(-1)
    lo = np.clip(t - SPEED_WINDOW_S, log.t_s[0], log.t_s[-1])
    hi = np.clip(t + SPEED_WINDOW_S, log.t_s[0], log.t_s[-1])
    speed = (joints_at(log, hi) - joints_at(log, lo)) / np.maximum(hi - lo, 1e-9)[:, None]
    return np.abs(speed).max(axis=1) if speed.size else np.zeros(len(t))


def robot_moving(session: Session, views: list[View], offset_s: float = 0.0) -> float:
    """Median over the images that need the robot of the largest joint speed (rad/s) at their times;
    above MOVING_RAD_S the robot moves during the captures."""
    t = np.array([v.t_cam_s - offset_s for v in views if v.t_cam_s is not None])
    return float(np.median(joint_speeds_rad_s(session.joints, t))) if len(t) else 0.0


def start_offset(problem: _Problem, lo: float, hi: float) -> float:
    """The clock offset in [lo, hi] (s) at which the links' motions best match the boards' in rotation
    angle (``handeye.motion_angle_mismatch_deg``, median over every FK camera's captures): independent of
    any hand-eye transform, so it can start the closed forms. A grid of OFFSET_STEP_S / 2 steps; 0 when
    no camera goes through the robot."""
    views = problem.views
    by_cam: dict[str, list[int]] = {}
    for i in problem.link_views:
        by_cam.setdefault(views[i].camera, []).append(i)
    by_cam = {c: idx for c, idx in by_cam.items() if len(idx) >= 3}
    if not by_cam or hi <= lo:
        return 0.0
    meas = {c: [fit_T_cam_board(problem.cameras[c], views[i].obj, views[i].uv) for i in idx]
            for c, idx in by_cam.items()}
    grid = np.union1d(np.arange(lo, hi, OFFSET_STEP_S / 2), [0.0, hi]) if lo <= 0 <= hi else \
        np.arange(lo, hi + OFFSET_STEP_S / 4, OFFSET_STEP_S / 2)

    def mismatch(x: float) -> float:
        links = problem.link_poses(float(x))
        return float(np.median(np.concatenate([handeye.motion_angle_mismatch_deg([links[i] for i in idx], meas[c])
                                               for c, idx in by_cam.items()])))

    score = np.array([mismatch(x) for x in grid])
    return float(grid[int(np.argmin(score))])


def _offset_bounds(session: Session, views: list[View]) -> tuple[float, float]:
    t = np.array([v.t_cam_s for v in views if v.t_cam_s is not None])
    lo, hi = session.joints.t_s[0], session.joints.t_s[-1]
    return max(-OFFSET_BOUND_S, float(t.max() - hi)), min(OFFSET_BOUND_S, float(t.min() - lo))


def _search_offset(problem: _Problem, res, lo: float, hi: float) -> tuple[float, object]:
    """The 1-D search of ``estimate``: the graph re-solved (warm-started) on a 9-point grid over [lo, hi],
    a bounded minimisation between the best point's neighbours, the noise model re-estimated there, and a
    second minimisation within +- 10 ms. Re-estimates ``problem``'s noise model.

    Returns:
        The offset (s) and the values solved at the first minimum (the start of the final solve).
    """
    from scipy.optimize import minimize_scalar

    state = {"res": res}

    def f(x):
        e, r, _ = problem.solve(float(x), state["res"])
        state["res"] = r
        return e

    grid = np.linspace(lo, hi, 9)
    ev = [f(x) for x in grid]
    k = int(np.argmin(ev))
    a, b = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
    offset = float(minimize_scalar(f, bounds=(a, b), method="bounded", options={"xatol": 1e-5}).x)
    _, res, _ = problem.solve(offset, state["res"])
    problem.reestimate_noise(res)
    offset = float(minimize_scalar(f, bounds=(max(offset - 0.01, lo), min(offset + 0.01, hi)), method="bounded",
                                   options={"xatol": 1e-5}).x)
    return offset, res


def _search_edge(offset_s: float, lo: float, hi: float) -> float | None:
    """The end of [lo, hi] that the offset found sits at (within OFFSET_STEP_S), else None."""
    return lo if offset_s - lo < OFFSET_STEP_S else hi if hi - offset_s < OFFSET_STEP_S else None


def _offset_std(problem: _Problem, offset_s: float, err: float, res) -> tuple[float, object, object]:
    """The offset's std from the profile's curvature (``1 / sqrt(d^2 E / d offset^2)``, inf where it is not
    positive), and the values solved OFFSET_STEP_S above and below (for the poses' derivative)."""
    h = OFFSET_STEP_S
    ep, rp, _ = problem.solve(offset_s + h, res)
    em, rm, _ = problem.solve(offset_s - h, res)
    curv = (ep - 2 * err + em) / h ** 2
    return (float(1 / np.sqrt(curv)) if curv > 0 else float("inf")), rp, rm


def check_given_offset(problem: _Problem, res, *, given_s: float, lo_s: float, hi_s: float,
                       moving_rad_s: float) -> dict:
    """A given clock offset against the one the session's motion points to (the ``estimate`` search).

    The search runs on a copy of ``problem`` warm-started from ``res`` (the graph solved at the given
    offset), so the given offset's solution is left as it is. Consistent when
    ``|given - estimated| <= max(3 std, floor)``; the floor is ``prior_rot_rad / moving_rad_s``: an offset
    error that moves the joints at the images by less than the link priors' 1-sigma rotation (encoder
    noise the graph already allows for) changes no link pose beyond that noise, whatever a small std says.

    Args:
        problem: the graph of the given offset, noise model estimated there (not changed).
        res: the values solved at ``given_s``.
        given_s: the given offset (camera minus robot, s).
        lo_s, hi_s: the range searched (``_offset_bounds``).
        moving_rad_s: the robot's speed at the images (``robot_moving``).

    Returns:
        ``{given_s, estimated_s, std_s, floor_s, consistent}``; ``estimated_s``, ``std_s`` and ``consistent``
        None, with ``why``, when the session gives no estimate (the range too short, a minimum at its end).
    """
    floor_s = float(problem.cfg.prior_rot_rad / moving_rad_s)
    out = {"given_s": float(given_s), "estimated_s": None, "std_s": None, "floor_s": floor_s, "consistent": None}
    if hi_s - lo_s < 4 * OFFSET_STEP_S:
        return {**out, "why": f"joints.csv spans the images too tightly to search an offset ([{lo_s * 1e3:+.0f}, "
                              f"{hi_s * 1e3:+.0f}] ms)"}
    probe = problem.copy()      # the search re-estimates the noise model at its own minimum
    est, r = _search_offset(probe, res, lo_s, hi_s)
    if _search_edge(est, lo_s, hi_s) is not None:
        return {**out, "why": f"the estimate ({est * 1e3:+.1f} ms) sits at the end of the range searched "
                              f"([{lo_s * 1e3:+.0f}, {hi_s * 1e3:+.0f}] ms)"}
    err, r, _ = probe.solve(est, r)
    std, _, _ = _offset_std(probe, est, err, r)
    # 3 std: a right offset falls that far from the estimate by chance in ~0.3 % of sessions (Gaussian
    # profile); the floor: below it the difference is inside the link priors, not worth a warning however
    # sharp the estimate (exact renders give std ~0.3 ms)
    return {**out, "estimated_s": est, "std_s": std,
            "consistent": bool(abs(given_s - est) <= max(3 * std, floor_s))}


# ---- the whole procedure ------------------------------------------------------------------------

def _std_deg_mm(T: np.ndarray, cov: np.ndarray) -> dict[str, float]:
    """1-sigma per axis as ``calib handeye`` reports it (rotation deg about the camera's axes, translation
    mm in the parent frame): ``HandEyeResult.std_deg_mm`` itself, called on (T, cov) until the split of
    handeye.py (issue 23 item 5) makes it a function."""
    from types import SimpleNamespace

    return handeye.HandEyeResult.std_deg_mm.fget(SimpleNamespace(T=T, covariance=cov))


def _delta(T_a: np.ndarray, T_b: np.ndarray) -> np.ndarray:
    """(6,) gtsam local coordinates of ``T_b`` about ``T_a``."""
    import gtsam

    return gtsam.Pose3.Logmap(gtsam.Pose3(T_a).between(gtsam.Pose3(T_b)))


def calibrate_rig(session: Session, views: list[View], *, config: RigCalibConfig = RigCalibConfig(),
                  progress=None) -> RigSolution:
    """Every camera of the session in one graph (see the module docstring).

    Args:
        session: the loaded session (its clock offset is ignored: ``config.time_offset`` decides).
        views: from ``detect_views``.
        config: settings.
        progress: optional callable taking a one-line message.

    Raises:
        InputError: a camera without usable views, a board on a link with a wrist camera, motion
            that cannot determine a hand-eye transform, or a session no consistent model fits.
    """
    say = progress or (lambda msg: None)
    s = session
    if s.without_intrinsics and config.intrinsics != "calibrate":
        # their rig cameras hold placeholders (calib.session.session_rig): never a calibration's start
        raise InputError(f"camera '{s.without_intrinsics[0]}' has no intrinsics: give them, or use --intrinsics "
                         "calibrate", source=s.rig.source)
    for c in s.cameras:
        if not any(v.camera == c for v in views):
            raise InputError(f"camera '{c}': the target was found in none of its images", source=s.root / c)
    if s.board_link is not None and any(s.rig.cameras[c].mount is not None for c in s.cameras):
        raise InputError(f"board: {s.board_link} with a wrist camera is not supported yet (a camera and a board both "
                         "on the robot); calibrate the wrist camera with the board fixed",
                         source=s.root / "session.yaml")
    calibrated, kept = {}, {}
    if config.intrinsics == "calibrate":
        say("calibrating each camera's intrinsics from its views of the session ...")
        calibrated, kept = session_intrinsics(s, views, config=config.session_intrinsics)
    cameras = {c: calibrated[c].camera if c in calibrated else s.rig.cameras[c].camera for c in s.cameras}
    refined = tuple(s.cameras) if config.intrinsics == "refine" else tuple(calibrated)
    moving = robot_moving(s, views)
    if config.time_offset == "auto":
        mode = "estimate" if moving > MOVING_RAD_S else "static"
    elif config.time_offset == "estimate":
        mode = "estimate"
    else:
        mode = "given"
    offset = 0.0 if mode != "given" else float(config.time_offset)
    every = _Problem(s, views, cameras, config, refined=refined)
    if mode == "estimate":
        # the closed forms and their consistency gate need poses near the right clock: at 0 a true
        # offset of 0.15 s on a moving robot reads as an inconsistent session
        offset = start_offset(every, *_offset_bounds(s, views))
    views, rejected = _reject_captures(every, offset)
    problem = _Problem(s, views, cameras, config, refined=refined)
    try:
        T0, N0, tables = _initial(problem, offset)
    except InputError as exc:
        if mode == "given" and moving > MOVING_RAD_S and "does not fit" in str(exc):
            # a given offset far off on a moving arm fails here, before any check: say where the motion fits
            best = start_offset(every, *_offset_bounds(s, views))
            if abs(best - offset) <= 2 * OFFSET_STEP_S:
                raise       # the motion fits best at the given offset: the clock is not what fails
            raise InputError(f"{exc.detail}, or that --time-offset {offset * 1e3:+.0f} ms is the camera's clock offset "
                             f"(the robot moves at the images and its motion matches the board's best at "
                             f"{best * 1e3:+.0f} ms: try --time-offset estimate)", source=s.root) from None
        if mode != "estimate" or "does not fit" not in str(exc):
            raise
        raise InputError(f"{exc.detail}, or that the camera's clock is within {OFFSET_BOUND_S:g} s of the robot's "
                         f"(the best start found: {offset * 1e3:+.0f} ms; else give --time-offset S)",
                         source=s.root) from None
    forms = ", ".join(f"{c}: {t['best']}" for c, t in tables.items())
    say(f"initial poses from the closed forms ({forms}); "
        f"solving the rig graph ({len(views)} views) ...")
    _, links0 = problem.graph(offset)
    init = problem.values(T0, N0, links0)
    err, res, _ = problem.solve(offset, init)
    for _ in range(3):
        problem.reestimate_noise(res)
        err, res, _ = problem.solve(offset, res)
    offset_std = 0.0
    offset_check = None
    if mode == "given" and moving > MOVING_RAD_S and problem.link_views:
        # a wrong given offset on a moving robot fits a wrong calibration without complaint: compare it
        # with what the session's motion says (kept either way: the user decides)
        say(f"checking the given clock offset ({offset * 1e3:+.1f} ms) against the session's motion ...")
        lo, hi = _offset_bounds(s, views)
        offset_check = check_given_offset(problem, res, given_s=offset, lo_s=lo, hi_s=hi, moving_rad_s=moving)
    if mode == "estimate" and problem.link_views:
        lo, hi = _offset_bounds(s, views)
        if hi - lo < 4 * OFFSET_STEP_S:
            raise InputError(f"joints.csv spans the images too tightly to search a clock offset (the offsets that keep "
                             f"every image inside it span only {(hi - lo) * 1e3:.0f} ms); log the joints longer before "
                             "and after the captures, or give --time-offset S", source=s.root / "joints.csv")
        say(f"estimating the clock offset in [{lo:+.3f}, {hi:+.3f}] s (robot moving: {moving:.3f} rad/s) ...")
        offset, res = _search_offset(problem, res, lo, hi)
        edge = _search_edge(offset, lo, hi)
        if edge is not None:
            # a minimum at the edge of the search is no estimate
            why = (f"the camera's clock is likely more than {OFFSET_BOUND_S:g} s off the robot's"
                   if abs(edge) >= OFFSET_BOUND_S - 1e-9 else
                   "that edge is where joints.csv ends around the images: log the joints longer before and after "
                   "the captures")
            raise InputError(f"the clock offset estimate ({offset * 1e3:+.1f} ms) sits at the end of the range "
                             f"searched ([{lo * 1e3:+.0f}, {hi * 1e3:+.0f}] ms): {why}; or give --time-offset S "
                             "(camera minus robot) if you know it", source=s.root)
    err, res, graph = problem.solve(offset, res)
    import gtsam

    marg = gtsam.Marginals(graph, res)
    keys = {c: problem.cam_key[c] for c in s.cameras}
    T_out = {c: problem.pose(res, keys[c]) for c in s.cameras}
    N_out = problem.pose(res, problem.b_key)
    cov = {c: marg.marginalCovariance(keys[c]) for c in s.cameras}
    kstd = {}
    for c in problem.refined:
        kstd[c] = dict(zip(("fx", "fy", "cx", "cy"), np.sqrt(np.diag(marg.marginalCovariance(problem.k_key[c])))
                           .tolist()))
    if mode == "estimate" and problem.link_views:
        h = OFFSET_STEP_S
        offset_std, rp, rm = _offset_std(problem, offset, err, res)
        if np.isfinite(offset_std):
            for c in s.cameras:           # the offset's uncertainty carried into each pose
                g = (_delta(T_out[c], problem.pose(rp, keys[c]))
                     - _delta(T_out[c], problem.pose(rm, keys[c]))) / (2 * h)
                cov[c] = cov[c] + np.outer(g, g) * offset_std ** 2
    # leave one robot capture out: predict it from its logged link pose; jackknife of every pose
    links = problem.link_poses(offset)
    loo_px: dict[str, dict[str, float]] = {c: {} for c in s.cameras}
    loo_mm: dict[str, dict[str, float]] = {c: {} for c in s.cameras}
    thetas: dict[str, list] = {c: [] for c in s.cameras}
    if config.leave_one_out and len(problem.link_views) > handeye.MIN_CAPTURES:
        say(f"leave-one-capture-out over {len(problem.link_views)} robot captures ...")
        for i in problem.link_views:
            v = views[i]
            _, ri, _ = problem.solve(offset, res, skip=i)
            r = problem.residuals(ri, i, L=links[i])[problem.weights[i] > 0]     # rejected corners left out
            Tcb = problem.T_cam_board(ri, i, L=links[i])
            meas = fit_T_cam_board(problem.camera_at(res, v.camera), v.obj, v.uv)
            dmm = transform_points(Tcb, v.obj) - transform_points(meas, v.obj)
            loo_px[v.camera][v.name] = handeye._rms(r)
            loo_mm[v.camera][v.name] = float(1e3 * np.sqrt(np.mean(np.sum(dmm ** 2, axis=1))))
            for c in s.cameras:
                Ti = problem.pose(ri, keys[c])
                thetas[c].append(np.r_[np.rad2deg(rotvec_from_matrix(T_out[c][:3, :3].T @ Ti[:3, :3])),
                                       1e3 * (Ti[:3, 3] - T_out[c][:3, 3])])
    # per camera residuals, cross-camera consistency
    resid = {c: np.concatenate([problem.residuals(res, i)[problem.weights[i] > 0] for i, v in enumerate(views)
                                if v.camera == c]) for c in s.cameras}     # rejected corners left out
    consistency = _cross_camera(problem, res, links)
    date = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    blocks = {}
    for c in s.cameras:
        rc = s.rig.cameras[c]
        n_img = sum(v.n_images for v in views if v.camera == c)
        through = "fk" if rc.mount is not None or s.board_link is not None else "board"
        b = {"method": ("closed form " + tables[c]["best"] if c in tables else "PnP composed with the board's world "
                        "pose") + ", then one gtsam graph for the whole rig (anyview calib rig)",
             "through": through, "date": date, "session": str(s.root.resolve()),
             **({"link": rc.mount} if rc.mount is not None else {}),
             "rms_px": handeye._rms(resid[c]), "std": _std_deg_mm(T_out[c], cov[c]),
             "views": {"images": n_img, "counted": sum(1 for v in views if v.camera == c)},
             "noise_model": {"sigma_px": problem.sigma_px[c], "corners_rejected": problem.corners_rejected(c),
                             "floor_px": BIAS_FLOOR_PX if through == "board" else MIN_SIGMA_PX,
                             "robot_pose_mm": 1e3 * config.prior_trans_m,
                             "robot_pose_deg": float(np.rad2deg(config.prior_rot_rad))},
             "time_offset_included": bool(mode == "estimate"),
             "intrinsics_source": _intrinsics_source(config.intrinsics, c, calibrated, kept)}
        if through == "board":
            b["views"]["note"] = ("a fixed camera looking at a fixed board sees the same frame at every capture: its "
                                  "images are averaged into one view, with a per-view corner bias floor")
        if loo_px[c]:
            px, mm = np.array(list(loo_px[c].values())), np.array(list(loo_mm[c].values()))
            b["leave_one_out"] = {"rms_px": float(np.sqrt(np.mean(px ** 2))),
                                  "rms_mm": float(np.sqrt(np.mean(mm ** 2))),
                                  "per_capture_px": loo_px[c], "per_capture_mm": loo_mm[c]}
        if thetas[c]:
            th = np.array(thetas[c])
            n = len(th)
            jk = np.sqrt((n - 1) / n * np.sum((th - th.mean(0)) ** 2, axis=0))
            b.setdefault("leave_one_out", {})["jackknife_std"] = dict(
                zip(("rx_deg", "ry_deg", "rz_deg", "tx_mm", "ty_mm", "tz_mm"), jk.tolist()))
            b["leave_one_out"]["left_out"] = f"each of the {n} robot captures in turn"
        if c in tables:
            b["closed_forms"] = tables[c]["table"]
        b["captures_rejected"] = {k: v for (cam, k), v in rejected.items() if cam == c}
        if c in kstd:
            b["intrinsics_std"] = kstd[c]
        blocks[c] = b
    board_key = "T_world_board" if s.board_link is None else f"T_{s.board_link}_board"
    sess = {"date": date, "session": str(s.root.resolve()), "board": s.board,
            "time_offset_s": offset, "time_offset_std_s": offset_std,
            "time_offset_source": mode if mode != "static" else "static (robot still at the images: 0)",
            "robot_speed_at_images_rad_s": moving,
            **({"time_offset_check": offset_check} if offset_check is not None else {}),
            board_key: N_out.tolist(),
            "residuals_px": {c: {"rms": handeye._rms(resid[c]), "max": float(np.max(np.linalg.norm(resid[c], axis=1)))}
                             for c in s.cameras},
            "cross_camera": consistency}
    return RigSolution(T_out, cov, N_out, {c: problem.camera_at(res, c) for c in s.cameras}, offset, offset_std,
                       mode, blocks, sess, calibrated)


def _cross_camera(problem: _Problem, res, links: dict[int, np.ndarray]) -> dict:
    """The fixed cameras' predictions of the wrist cameras' corners through the board each of them
    sees on its own (its PnP pose composed with its solved world pose), and back (each wrist
    capture's own PnP board pose, through FK, predicting the fixed camera's corners): rms px per pair.

    With a fixed board a fixed camera has one view, which fixes its pose given the board: its
    prediction of the wrist's corners is then the wrist's residual through the shared board; the
    informative direction is wrist -> fixed (how much the board seen by single captures scatters,
    in the fixed camera's pixels)."""
    s, views = problem.session, problem.views
    if s.board_link is not None:
        return {}
    fixed = [c for c in s.cameras if s.rig.cameras[c].mount is None]
    wrist = [c for c in s.cameras if s.rig.cameras[c].mount is not None]
    T = {c: problem.pose(res, problem.cam_key[c]) for c in s.cameras}

    def world_board(i):
        v = views[i]
        T_cam_board = fit_T_cam_board(problem.camera_at(res, v.camera), v.obj, v.uv)
        T_world_cam = T[v.camera] if v.t_cam_s is None else compose(links[i], T[v.camera])
        return compose(T_world_cam, T_cam_board), T_world_cam

    out = {}
    for f in fixed:
        for w in wrist:
            fi = [i for i, v in enumerate(views) if v.camera == f]
            wi = [i for i, v in enumerate(views) if v.camera == w]
            if not fi or not wi:
                continue
            B_f, _ = world_board(fi[0])
            r_fw = []
            for i in wi:
                T_world_cam = compose(links[i], T[w])
                uv = problem.camera_at(res, w).project(transform_points(invert(T_world_cam) @ B_f, views[i].obj))
                r_fw.append((uv - views[i].uv)[problem.weights[i] > 0])
            r_wf = []
            for i in wi:
                B_w, _ = world_board(i)
                uv = problem.camera_at(res, f).project(transform_points(invert(T[f]) @ B_w, views[fi[0]].obj))
                r_wf.append((uv - views[fi[0]].uv)[problem.weights[fi[0]] > 0])
            out[f"{f}->{w}"] = {"rms_px": handeye._rms(np.concatenate(r_fw)),
                                "what": f"{w}'s corners predicted through the board as {f} alone sees it"}
            out[f"{w}->{f}"] = {"rms_px": handeye._rms(np.concatenate(r_wf)),
                                "what": f"{f}'s corners predicted through the board as each {w} capture alone sees it"}
    return out
