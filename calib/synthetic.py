"""Synthetic calibration sessions with known ground truth (tests, examples, benchmarks, demo)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from rigtools.camera import Camera
from rigtools.se3 import compose, invert, make_transform, transform_points

from .render import RenderSettings, project_points, render_target
from .targets import Target


@dataclass(frozen=True, eq=False)
class SyntheticView:
    name: str
    image: np.ndarray          # (H, W) uint8
    T_cam_board: np.ndarray    # (4, 4) ground truth


# Wide lenses (OpenCV's rational model, 640x480) with known truth, for tests and benchmarks: the
# rational fit (k1 k2 k3 / k4 k5 k6) of an equidistant lens of 110 degrees horizontal field of view
# (0.002 px from the ideal lens) and of an equisolid one of 120 degrees (0.04 px) given small
# tangential and thin-prism terms (s1 0.002, s3 -0.0015: up to 32 px at the image corners). The best
# five-term radial fits of the two ideal lenses leave 30 px and 114 px at the edges. Every pixel of
# both has a ray (the equisolid one folds over just beyond its bottom-left pixel's outer corner).
WIDE_LENSES: dict[str, Camera] = {
    "equidistant_110deg": Camera(640, 480, "opencv", [[333.357, 0.0, 319.5], [0.0, 333.357, 239.5], [0.0, 0.0, 1.0]],
                                 [0.80172, 0.11412, 0.0, 0.0, 0.00145, 1.13495, 0.29316, 0.01305]),
    "equisolid_120deg": Camera(640, 480, "opencv", [[320.0, 0.0, 321.0], [0.0, 320.8, 238.2], [0.0, 0.0, 1.0]],
                               [0.58139, 0.04503, 0.0004, -0.0003, 0.00023, 0.95515, 0.1667, 0.00369,
                                0.002, 0.0, -0.0015, 0.0]),
}


def _board_size(target: Target) -> float:
    x0, x1, y0, y1 = target.extent()
    return float(max(x1 - x0, y1 - y0))


def sample_board_poses(target: Target, camera: Camera, n: int, rng: np.random.Generator, *,
                       fill: tuple[float, float] = (0.35, 0.7), max_tilt_deg: float = 45.0,
                       min_visible: float | None = None, centre_box: tuple[float, float] = (0.1, 0.9),
                       face: Literal["axis", "ray"] = "axis") -> list[np.ndarray]:
    """Board poses ``T_cam_board`` whose centres spread over the whole image.

    Args:
        fill: board width as a fraction of the image width (sets the distance, through ``fx``).
        max_tilt_deg: largest tilt of the board out of the image plane.
        min_visible: fraction of the target points that must land inside the image (default: all
            for a checkerboard, which is only detected whole; 60 % for the others).
        centre_box: board centres are drawn uniformly between these fractions of the image
            width and height ((0, 1) reaches the image corners).
        face: the untilted board faces along the optical axis (``axis``) or back along the ray
            to its centre (``ray``: a wide lens sees boards near its edges tilted, not edge-on),
            and stands at ``distance`` along that ray rather than at depth ``distance``.
    """
    if min_visible is None:
        min_visible = 1.0 if target.kind == "checkerboard" else 0.6
    x0, x1, y0, y1 = target.extent()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    R_face = np.diag([1.0, -1.0, -1.0]) if target.kind == "aprilgrid" else np.eye(3)
    poses: list[np.ndarray] = []
    for _ in range(200 * n):
        if len(poses) == n:
            break
        frac = rng.uniform(*fill)
        dist = camera.fx * _board_size(target) / (frac * camera.width)
        lo, hi = centre_box
        uv = rng.uniform([lo * camera.width, lo * camera.height], [hi * camera.width, hi * camera.height])
        ray = camera.unproject(uv[None])[0]
        if not np.all(np.isfinite(ray)):
            continue
        tilt = Rotation.from_rotvec(np.r_[rng.uniform(-1, 1, 2), 0.0] / np.sqrt(2) * np.deg2rad(max_tilt_deg))
        roll = Rotation.from_euler("z", rng.uniform(-180, 180), degrees=True)
        R = (tilt * roll).as_matrix() @ R_face
        if face == "ray":      # turn the optical axis onto the ray (shortest rotation)
            R = Rotation.align_vectors([ray], [[0.0, 0.0, 1.0]])[0].as_matrix() @ R
            T = make_transform(R, ray * dist - R @ centre)
        else:
            T = make_transform(R, ray * dist / ray[2] - R @ centre)
        pts = project_points(target, camera, T)
        if np.isfinite(pts).all(axis=1).mean() >= min_visible:
            poses.append(T)
    if len(poses) < n:
        raise RuntimeError(f"could only place {len(poses)} of {n} board poses")
    return poses


def synthetic_intrinsics_session(target: Target, camera: Camera, n_views: int, *, seed: int = 0,
                                 settings: RenderSettings = RenderSettings(), **pose_kwargs) -> list[SyntheticView]:
    """Render ``n_views`` exact target images at random poses (deterministic for ``seed``)."""
    rng = np.random.default_rng(seed)
    poses = sample_board_poses(target, camera, n_views, rng, **pose_kwargs)
    return [SyntheticView(f"{k:04d}.png", render_target(target, camera, T, settings=settings, rng=rng), T)
            for k, T in enumerate(poses)]


def write_session(views: list[SyntheticView], folder: str | Path) -> Path:
    """Write the images of a session as PNG files into ``folder`` (created)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    for v in views:
        cv2.imwrite(str(folder / v.name), v.image)
    return folder


# ---- hand-eye sessions -------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class HandEyeSession:
    """A simulated Panda hand-eye session with its ground truth.

    Attributes:
        mode: ``eye-in-hand`` (camera on ``link``, board fixed) or ``eye-to-hand``.
        T_true: ``T_link_cam`` (eye-in-hand) or ``T_world_cam`` (eye-to-hand).
        T_nuisance_true: ``T_world_board`` or ``T_link_board``.
        q_true: (N, 7) joint positions the images were rendered at.
        q_logged: (N, 7) what the encoders report (with noise).
        views: rendered images, one per capture.
    """

    mode: str
    link: str
    joint_names: tuple[str, ...]
    T_true: np.ndarray
    T_nuisance_true: np.ndarray
    q_true: np.ndarray
    q_logged: np.ndarray
    views: list


def default_handeye_geometry(target: Target, mode: str) -> tuple[np.ndarray, np.ndarray]:
    """A plausible (T, T_nuisance) for each mode: a wrist camera 6 cm off the flange axis looking
    along it, a board on the table; or a fixed camera 1.1 m in front and a board on the flange."""
    x0, x1, y0, y1 = target.extent()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    faces_z = target.kind == "aprilgrid"           # Kalibr boards' z comes out of the printed side
    if mode == "eye-in-hand":
        T = make_transform(Rotation.from_euler("z", 90, degrees=True).as_matrix(), [0.06, 0.0, 0.035])
        R_board = np.eye(3) if faces_z else np.diag([1.0, -1.0, -1.0])   # printed side up
        N = make_transform(R_board, np.array([0.5, 0.0, 0.0]) - R_board @ centre)
        return T, N
    c = np.array([1.15, 0.1, 0.55])
    look = np.array([0.45, 0.0, 0.35]) - c
    z = look / np.linalg.norm(look)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    T = make_transform(np.stack([x, np.cross(z, x), z], axis=1), c)
    R_board = np.diag([1.0, -1.0, -1.0]) if faces_z else np.eye(3)        # printed side along flange z
    N = make_transform(R_board, np.array([0.0, 0.0, 0.03]) - R_board @ centre)
    return T, N


def sample_handeye_configurations(target: Target, camera: Camera, *, mode: str, n: int, rng: np.random.Generator,
                                  T: np.ndarray, T_nuisance: np.ndarray, link: str = "panda_link8",
                                  min_visible: float | None = None, min_span: float = 0.45
                                  ) -> tuple[np.ndarray, list[np.ndarray]]:
    """Random joint configurations within the limits that keep the board in view, facing the
    camera and large enough (its diagonal at least ``min_span`` of the image width).

    Returns:
        q (n, J) joint positions and the n board poses ``T_cam_board`` they give.
    """
    from rigtools.robot import load_robot

    robot = load_robot("builtin:franka_panda")
    lim = robot.joint_limits(link)
    N = T_nuisance
    if min_visible is None:
        min_visible = 1.0 if target.kind == "checkerboard" else 0.7
    x0, x1, y0, y1 = target.extent()
    probe = np.array([[x0, y0, 0], [x1, y0, 0], [x0, y1, 0], [x1, y1, 0], [(x0 + x1) / 2, (y0 + y1) / 2, 0]])
    chosen = []
    for _ in range(50):
        q = rng.uniform(lim[:, 0], lim[:, 1], (4000, len(lim)))
        L = robot.fk(q, link)                                        # (B, 4, 4)
        if mode == "eye-in-hand":
            T_cam_board = compose(invert(T), invert(L), N)
        else:
            T_cam_board = compose(invert(T), L, N)
        p = np.einsum("bij,nj->bni", T_cam_board[:, :3, :3], probe) + T_cam_board[:, None, :3, 3]
        uv = camera.project(p)
        inside = np.all(np.isfinite(uv), axis=-1) & (uv[..., 0] > 5) & (uv[..., 0] < camera.width - 6) \
            & (uv[..., 1] > 5) & (uv[..., 1] < camera.height - 6)
        normal = T_cam_board[:, :3, 2] * (-1 if target.kind == "aprilgrid" else 1)  # into the board
        view = p[:, 4] / np.linalg.norm(p[:, 4], axis=-1, keepdims=True)
        facing = np.einsum("bi,bi->b", normal, view) > 0.45            # within ~63 deg of head-on
        dist = p[:, 4, 2]
        span = np.nan_to_num(np.linalg.norm(uv[:, 0] - uv[:, 3], axis=-1))   # board diagonal, px
        big = span > min_span * camera.width
        ok = (inside.mean(axis=1) >= min(min_visible, 0.8)) & inside[:, 4] & facing & (dist > 0.2) & (dist < 1.5) & big
        ok &= L[:, 2, 3] > 0.15                                          # the link stays above the table
        for b in np.nonzero(ok)[0]:
            pts = project_points(target, camera, T_cam_board[b])
            if np.isfinite(pts).all(axis=1).mean() >= min_visible:
                chosen.append((q[b], T_cam_board[b]))
            if len(chosen) == n:
                break
        if len(chosen) == n:
            break
    if len(chosen) < n:
        raise RuntimeError(f"found only {len(chosen)} of {n} configurations that see the board")
    return np.stack([c[0] for c in chosen]), [c[1] for c in chosen]


def synthetic_handeye_session(target: Target, camera: Camera, *, mode: str, n_captures: int = 20, seed: int = 0,
                              link: str = "panda_link8", encoder_noise_rad: float = 1e-4,
                              T: np.ndarray | None = None, T_nuisance: np.ndarray | None = None,
                              settings: RenderSettings = RenderSettings(supersample=2),
                              min_visible: float | None = None, min_span: float = 0.45) -> HandEyeSession:
    """Simulate a Panda hand-eye session: configurations from ``sample_handeye_configurations``,
    FK, exact renders, noisy encoder readings."""
    from rigtools.robot import load_robot

    names = load_robot("builtin:franka_panda").joint_names(link)
    rng = np.random.default_rng(seed)
    T0, N0 = default_handeye_geometry(target, mode)
    T = T0 if T is None else T
    N = N0 if T_nuisance is None else T_nuisance
    q_true, poses = sample_handeye_configurations(target, camera, mode=mode, n=n_captures, rng=rng, T=T,
                                                  T_nuisance=N, link=link, min_visible=min_visible, min_span=min_span)
    views = [SyntheticView(f"{k:04d}.png", render_target(target, camera, Tb, settings=settings, rng=rng), Tb)
             for k, Tb in enumerate(poses)]
    q_logged = q_true + rng.normal(0.0, encoder_noise_rad, q_true.shape)
    return HandEyeSession(mode, link, tuple(names), T, N, q_true, q_logged, views)


def write_handeye_session(session: HandEyeSession, folder: str | Path) -> tuple[Path, Path]:
    """Write ``folder/images/*.png`` and ``folder/captures.csv`` (image + logged joints)."""
    folder = Path(folder)
    images = write_session(session.views, folder / "images")
    lines = ["image," + ",".join(session.joint_names)]
    for v, q in zip(session.views, session.q_logged):
        lines.append(v.name + "," + ",".join(f"{x:.9f}" for x in q))
    csv = folder / "captures.csv"
    csv.write_text("\n".join(lines) + "\n")
    return images, csv


# ---- hand-eye sessions with real sessions' errors (issue 22 item 3) ----------------------------

@dataclass(frozen=True)
class SessionErrors:
    """What a real Franka eye-in-hand session carries that an exact simulation does not.

    Attributes:
        joint_offset_deg: range of each joint's angle offset (magnitude drawn uniformly in it,
            random sign), fixed for the session: the arm's kinematic calibration error, not noise.
        link_length_mm: rms length of a random error vector added to each joint origin's
            translation (the real arm's link lengths against the nominal model).
        given_distortion: the intrinsics given to the calibration: ``true``; ``none`` (the true K
            without any distortion, as one real session had); ``k1-off`` (k1 off by ``k1_error``).
        k1_error: the error of the given k1 with ``k1-off``.
        board_sag_mm: the board bent into a paraboloid that sags this much at its centre (the
            calibration is given the flat board).
        corner_noise_px: 1-sigma per coordinate of the detected corners (0.10 px: the 0.145 px rms
            of OpenCV's detector on the real KUKA photos, bench/RESULTS.md, over sqrt(2)).
        encoder_noise_rad: per-capture joint-encoder noise (independent per capture).
        captures: range of the number of captures (inclusive).
    """

    joint_offset_deg: tuple[float, float] = (0.0, 0.0)
    link_length_mm: float = 0.0
    given_distortion: Literal["true", "none", "k1-off"] = "true"
    k1_error: float = 0.0
    board_sag_mm: float = 0.0
    corner_noise_px: float = 0.10
    encoder_noise_rad: float = 1e-4
    captures: tuple[int, int] = (8, 15)


@dataclass(frozen=True, eq=False)
class FrankaSession:
    """A simulated eye-in-hand Franka session with real sessions' errors and its truth.

    Attributes:
        camera_true, camera_given: the lens that made the corners; the intrinsics the calibration gets.
        captures: ``calib.handeye.Capture`` per capture: nominal FK of the logged joints, flat board
            points, the corners as the real (perturbed) arm, lens and board made them.
        T_link_cam: the true ``T_link_cam`` (the flange ``panda_link8``).
        T_world_board: the true board pose.
        q_logged: (N, 7) the joints the calibration is given.
        q_true: (N, 7) the joints of the real arm (logged + offsets + encoder noise).
        joint_offset_rad: (7,) the session's fixed offsets.
        origin_offsets_m: (J, 3) the real arm's joint-origin errors (``fk_with_errors``, base first).
        T_link_cam_identifiable: the hand-eye transform the data determine: the part of the arm's
            error that is a constant transform of the link (the last joint's offset, its origin's
            error along its axis, the origin error of the fixed joints after it) moves the camera exactly as ``T_link_cam`` would, so
            ``E @ T_link_cam`` with ``E = inv(FK_nominal(q)) FK_real(q)`` (the same for every q) predicts
            every capture through the nominal FK; no session can tell it from ``T_link_cam``.
    """

    camera_true: Camera
    camera_given: Camera
    captures: list
    T_link_cam: np.ndarray
    T_world_board: np.ndarray
    q_logged: np.ndarray
    q_true: np.ndarray
    joint_offset_rad: np.ndarray
    T_link_cam_identifiable: np.ndarray
    origin_offsets_m: np.ndarray


def fk_with_errors(robot, q: np.ndarray, link: str, *, origin_offsets_m: np.ndarray) -> np.ndarray:
    """Forward kinematics of ``robot`` with each joint origin on the chain to ``link`` moved
    (``Robot.fk_with_origin_offsets``).

    Args:
        q: (B, n) joint positions for ``robot.joint_names(link)``.
        origin_offsets_m: (J, 3) added to the translation of each joint origin of ``robot.chain(link)``
            (fixed joints included), base first.

    Returns:
        T_world_link: (B, 4, 4).
    """
    return robot.fk_with_origin_offsets(q, link, origin_offsets_m)


def sagged_board_points(target: Target, sag_m: float) -> np.ndarray:
    """(M, 3) the target's points on a board bent into a paraboloid: ``z = sag (1 - (r / r_max)^2)``
    about the pattern's centre (r_max: the farthest point), so the centre sags ``sag_m`` (board z)."""
    p = target.object_points().copy()
    r2 = np.sum((p[:, :2] - p[:, :2].mean(axis=0)) ** 2, axis=1)
    p[:, 2] += sag_m * (1.0 - r2 / r2.max())
    return p


def franka_session_with_errors(target: Target, camera: Camera, *, errors: SessionErrors, seed: int,
                               link: str = "panda_link8", T_link_cam: np.ndarray | None = None,
                               T_world_board: np.ndarray | None = None) -> FrankaSession:
    """An eye-in-hand Franka session with real sessions' errors (``SessionErrors``), corners
    projected (no render: the detector's noise is ``errors.corner_noise_px``). Configurations
    from ``sample_handeye_configurations`` on the nominal arm (the board in view); the real arm is
    the builtin Panda with the session's joint offsets and joint-origin errors. Deterministic for ``seed``.
    """
    from rigtools.robot import load_robot

    from .handeye import Capture

    rng = np.random.default_rng(seed)
    robot = load_robot("builtin:franka_panda")
    T0, N0 = default_handeye_geometry(target, "eye-in-hand")
    T = T0 if T_link_cam is None else T_link_cam
    N = N0 if T_world_board is None else T_world_board
    n = int(rng.integers(errors.captures[0], errors.captures[1] + 1))
    q_true, _ = sample_handeye_configurations(target, camera, mode="eye-in-hand", n=n, rng=rng, T=T, T_nuisance=N,
                                              link=link)
    names = robot.joint_names(link)
    lo, hi = np.deg2rad(errors.joint_offset_deg)
    offset = rng.uniform(lo, hi, len(names)) * rng.choice([-1.0, 1.0], len(names))
    chain = robot.chain(link)
    origins = rng.normal(0.0, 1e-3 * errors.link_length_mm / np.sqrt(3), (len(chain), 3))
    q_logged = q_true - offset + rng.normal(0.0, errors.encoder_noise_rad, q_true.shape)
    L_true = fk_with_errors(robot, q_true, link, origin_offsets_m=origins)
    L_logged = robot.fk(q_logged, link)
    J_logged = robot.body_jacobian(q_logged, link)
    A_logged = robot.origin_jacobian(q_logged, link)
    p_board = sagged_board_points(target, 1e-3 * errors.board_sag_mm)
    flat = target.object_points()
    captures = []
    for k in range(n):
        p_cam = transform_points(compose(invert(T), invert(L_true[k]), N), p_board)
        uv = camera.project(p_cam)
        ok = np.all(np.isfinite(uv), axis=1) & (p_cam[:, 2] > 0) & np.all(uv >= -0.5, axis=1) \
            & (uv[:, 0] <= camera.width - 0.5) & (uv[:, 1] <= camera.height - 0.5)
        captures.append(Capture(f"{k:02d}", L_logged[k], flat[ok],
                                uv[ok] + rng.normal(0.0, errors.corner_noise_px, (int(ok.sum()), 2)),
                                J_link_q=J_logged[k], J_link_origins=A_logged[k]))
    dist = np.array(camera.dist, dtype=np.float64)
    if errors.given_distortion == "none":
        dist = np.zeros_like(dist)
    elif errors.given_distortion == "k1-off":
        dist[0] += errors.k1_error
    # the constant part of the arm's error: the last movable joint's offset and its origin's error along
    # its axis (a translation along the axis commutes with the rotation about it), the fixed origins after it
    last = max(j for j, joint in enumerate(chain) if joint.movable)
    a = np.asarray(chain[last].axis, dtype=np.float64)
    along = float((chain[last].T_parent_child0[:3, :3].T @ origins[last]) @ a)     # in the joint's own frame
    E = make_transform(Rotation.from_rotvec(offset[-1] * a).as_matrix(), along * a)
    nominal_tail, real_tail = np.eye(4), np.eye(4)
    for j, joint in enumerate(chain[last + 1:], start=last + 1):
        O = joint.T_parent_child0.copy()
        nominal_tail = nominal_tail @ O
        O[:3, 3] += origins[j]
        real_tail = real_tail @ O
    E = compose(invert(nominal_tail), E, real_tail)
    return FrankaSession(camera, camera.with_intrinsics(dist=dist), captures, T, N, q_logged, q_true, offset,
                         compose(E, T), origins)


# ---- whole-rig sessions (anyview calib rig) -------------------------------------------------------

def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """``T_world_cam`` of a camera at ``eye`` looking at ``target`` (OpenCV axes, image x level with world z up)."""
    z = np.asarray(target, dtype=np.float64) - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, [0, 0, 1.0])
    x /= np.linalg.norm(x)
    return make_transform(np.stack([x, np.cross(z, x), z], axis=1), eye)


@dataclass(frozen=True, eq=False)
class RigSessionTruth:
    """The ground truth of a simulated whole-rig session folder.

    Attributes:
        T_parent_cam: camera -> ``T_link_cam`` (wrist) or ``T_world_cam`` (fixed).
        T_world_board: the fixed board's pose.
        time_offset_s: the camera clock minus the robot clock used for the file names.
        q_captures: (N, 7) the joints at each capture.
    """

    T_parent_cam: dict
    T_world_board: np.ndarray
    time_offset_s: float
    q_captures: np.ndarray


def _hermite(t: np.ndarray, knots_t: np.ndarray, knots_q: np.ndarray, knots_v: np.ndarray) -> np.ndarray:
    """(T, n) cubic Hermite through (time, position, velocity) knots; linear outside (the end velocities)."""
    k = np.clip(np.searchsorted(knots_t, t, side="right") - 1, 0, len(knots_t) - 2)
    h = knots_t[k + 1] - knots_t[k]
    s = np.clip((t - knots_t[k]) / h, 0, 1)[:, None]
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    q = (h00 * knots_q[k] + h10 * h[:, None] * knots_v[k] + h01 * knots_q[k + 1]
         + h11 * h[:, None] * knots_v[k + 1])
    before, after = t < knots_t[0], t > knots_t[-1]
    q[before] = knots_q[0] + (t[before] - knots_t[0])[:, None] * knots_v[0]
    q[after] = knots_q[-1] + (t[after] - knots_t[-1])[:, None] * knots_v[-1]
    return q


def write_rig_session(root: str | Path, *, streaming: bool, time_offset_s: float = 0.04, n_captures: int = 12,
                      seed: int = 0, size: tuple[int, int] = (400, 300), t0_unix: str = "1712345678.250000",
                      speed_rad_s: float = 0.15, encoder_noise_rad: float = 5e-5, board: str = "fixed",
                      settings: RenderSettings = RenderSettings(supersample=2)) -> RigSessionTruth:
    """A simulated Panda session folder (CONTRACT.md "Calibration session"): a wrist camera on
    ``panda_hand`` and two fixed cameras, a fixed 9x6 checkerboard on the table, joints.csv at
    200 Hz in Unix time, images named by the camera clock (robot time + ``time_offset_s``).

    ``streaming``: the robot passes each capture at ``speed_rad_s`` per joint (random directions);
    else it stands still for 0.6 s around each. Images are exact renders at the true joints.
    ``board="panda_hand"``: the board rides on the hand and only the two fixed cameras see it
    (``T_world_board`` is then ``T_panda_hand_board``)."""
    from decimal import Decimal

    import yaml

    from rigtools.robot import load_robot
    from rigtools.se3 import compose

    from .targets import load_target

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    tdict = {"target_type": "checkerboard", "targetCols": 9, "targetRows": 6,
             "rowSpacingMeters": 0.035, "colSpacingMeters": 0.035}
    (root / "target.yaml").write_text(yaml.safe_dump(tdict))
    target = load_target(root / "target.yaml")
    W, H = size
    wrist = Camera(width=W, height=H, model="opencv",
                   K=np.array([[0.95 * W, 0, W / 2 - 1.5], [0, 0.95 * W, H / 2 + 2.0], [0, 0, 1.0]]),
                   dist=np.array([0.02, -0.04, 0.0, 0.0, 0.0]))
    fixed = Camera(width=W, height=H, model="opencv",
                   K=np.array([[1.4 * W, 0, W / 2 + 1.0], [0, 1.4 * W, H / 2 - 1.0], [0, 0, 1.0]]),
                   dist=np.array([-0.05, 0.08, 0.0, 0.0, 0.0]))
    T_link_cam = make_transform(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), [0.05, 0.0, 0.04])
    on_link = board != "fixed"
    _, T_world_board = default_handeye_geometry(target, "eye-to-hand" if on_link else "eye-in-hand")
    centre = (np.array([0.45, 0.0, 0.35]) if on_link else
              T_world_board[:3, 3] + T_world_board[:3, :3] @ np.r_[target.object_points().mean(axis=0)[:2], 0])
    truth = {"wrist": T_link_cam, "left": look_at(np.array([1.05, 0.45, 0.75]), centre),
             "right": look_at(np.array([1.0, -0.5, 0.8]), centre)}
    cams = {"wrist": wrist, "left": fixed, "right": fixed}
    if on_link:             # both facing the hand's workspace, 30 deg apart: a board on the hand faces both
        del cams["wrist"], truth["wrist"]
        truth["left"], truth["right"] = (look_at(np.array([1.15, 0.25, 0.6]), centre),
                                         look_at(np.array([1.15, -0.15, 0.65]), centre))
    rig = {"version": 1, "robot": {"urdf": "builtin:franka_panda"}, "cameras": {}}
    for name, cam in cams.items():
        entry = {"width": W, "height": H, "model": "opencv", "K": cam.K.tolist(), "dist": cam.dist.tolist()}
        if name == "wrist":
            entry["mount"] = "panda_hand"
        rig["cameras"][name] = entry
    (root / "rig.yaml").write_text(yaml.safe_dump(rig))
    (root / "session.yaml").write_text(yaml.safe_dump({"version": 1, "rig": "rig.yaml", "target": "target.yaml",
                                                       "board": board, "cameras": list(cams)}))
    if on_link:             # configurations that show the whole board to both fixed cameras
        from rigtools.se3 import compose as _compose
        q_all, _ = sample_handeye_configurations(target, fixed, mode="eye-to-hand", n=6 * n_captures, rng=rng,
                                                 T=truth["left"], T_nuisance=T_world_board, link=board, min_span=0.3)
        L_all = load_robot("builtin:franka_panda").fk(q_all, board)
        both = [k for k in range(len(q_all)) if np.isfinite(project_points(
            target, fixed, _compose(np.linalg.inv(truth["right"]), L_all[k], T_world_board))).all()]
        if len(both) < n_captures:
            raise RuntimeError(f"only {len(both)} configurations show the board to both fixed cameras")
        q_cap = q_all[both[:n_captures]]
    else:
        q_cap, _ = sample_handeye_configurations(target, wrist, mode="eye-in-hand", n=n_captures, rng=rng,
                                                 T=T_link_cam, T_nuisance=T_world_board, link="panda_hand")
    robot = load_robot("builtin:franka_panda")
    names = robot.joint_names("panda_hand")
    lim = robot.joint_limits("panda_hand")
    t_cap = 1.0 + 2.0 * np.arange(n_captures) + 0.00137
    if streaming:
        v = rng.normal(0.0, 1.0, q_cap.shape)
        v = speed_rad_s * v / np.abs(v).max(axis=1, keepdims=True)
        kt, kq, kv = t_cap, q_cap, v
    else:
        kt = np.stack([t_cap - 0.3, t_cap + 0.3], axis=1).reshape(-1)
        kq, kv = np.repeat(q_cap, 2, axis=0), np.zeros((2 * n_captures, q_cap.shape[1]))
    t_log = np.arange(0, int(round((t_cap[-1] + 1.0) * 200)) + 1) / 200.0
    q_log = np.clip(_hermite(t_log, kt, kq, kv) + rng.normal(0, encoder_noise_rad, (len(t_log), len(names))),
                    lim[:, 0] + 1e-6, lim[:, 1] - 1e-6)
    t0 = Decimal(t0_unix)
    lines = ["t," + ",".join(names)]
    lines += [f"{t0 + Decimal(f'{t:.6f}')}," + ",".join(f"{x:.10f}" for x in row) for t, row in zip(t_log, q_log)]
    (root / "joints.csv").write_text("\n".join(lines) + "\n")
    L = robot.fk(q_cap, "panda_hand" if not on_link else board)
    for name, cam in cams.items():
        (root / name).mkdir(exist_ok=True)
        for k, t in enumerate(t_cap):
            T_world_cam = compose(L[k], truth[name]) if name == "wrist" else truth[name]
            B = compose(L[k], T_world_board) if on_link else T_world_board
            img = render_target(target, cam, np.linalg.inv(T_world_cam) @ B, settings=settings, rng=rng)
            cv2.imwrite(str(root / name / f"{t0 + Decimal(f'{t + time_offset_s:.6f}'):.6f}.png"), img)
    return RigSessionTruth(truth, T_world_board, time_offset_s, q_cap)
