"""Rigid transforms in SE(3), rotation conversions and pose interpolation.

Conventions (CONVENTIONS.md): ``T_a_b`` is a (4, 4) float64 matrix with ``p_a = T_a_b @ p_b``.
Quaternions always carry their order in the name: ``qxyzw`` (scalar last, ROS/TUM/scipy) or
``qwxyz`` (scalar first). Rotation vectors (axis * angle) are in radians.
All functions broadcast over leading batch dimensions ``(..., 4, 4)``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

ORTHONORMAL_TOL = 1e-6


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Stack a rotation and a translation into a homogeneous transform.

    Args:
        R: (..., 3, 3) rotation matrices.
        t: (..., 3) translations.

    Returns:
        (..., 4, 4) float64 transforms.
    """
    R = np.asarray(R, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)
    batch = np.broadcast_shapes(R.shape[:-2], t.shape[:-1])
    T = np.zeros(batch + (4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def invert(T_a_b: np.ndarray) -> np.ndarray:
    """Invert rigid transforms exactly (R^T, -R^T t), not by a general matrix inverse.

    Args:
        T_a_b: (..., 4, 4).

    Returns:
        T_b_a: (..., 4, 4).
    """
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    R_b_a = np.swapaxes(T_a_b[..., :3, :3], -1, -2)
    t_b_a = -np.einsum("...ij,...j->...i", R_b_a, T_a_b[..., :3, 3])
    return make_transform(R_b_a, t_b_a)


def compose(*transforms: np.ndarray) -> np.ndarray:
    """Compose transforms left to right: ``compose(T_a_b, T_b_c) == T_a_c``.

    Args:
        *transforms: each (..., 4, 4), broadcast against each other.

    Returns:
        (..., 4, 4).
    """
    if not transforms:
        raise ValueError("compose needs at least one transform")
    out = np.asarray(transforms[0], dtype=np.float64)
    for T in transforms[1:]:
        out = out @ np.asarray(T, dtype=np.float64)
    return out


def transform_points(T_a_b: np.ndarray, p_b: np.ndarray) -> np.ndarray:
    """Map points from frame b to frame a.

    Args:
        T_a_b: (..., 4, 4).
        p_b: (..., N, 3) points in frame b.

    Returns:
        p_a: (..., N, 3).
    """
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    p_b = np.asarray(p_b, dtype=np.float64)
    return np.einsum("...ij,...nj->...ni", T_a_b[..., :3, :3], p_b) + T_a_b[..., None, :3, 3]


def transform_problem(T: np.ndarray, *, tol: float = ORTHONORMAL_TOL) -> str | None:
    """Say what makes ``T`` not a rigid transform, or None when it is one.

    Checks shape (4, 4), finiteness, the last row (0, 0, 0, 1), orthonormality of the rotation
    (``|R^T R - I|_max <= tol``) and ``det(R) = +1`` (a reflection is the classic silent
    convention error).
    """
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        return f"must be a 4x4 matrix, got shape {T.shape}"
    if not np.all(np.isfinite(T)):
        return "contains NaN or infinity"
    if np.max(np.abs(T[3] - [0.0, 0.0, 0.0, 1.0])) > tol:
        return f"last row must be [0, 0, 0, 1], got {T[3].tolist()}"
    R = T[:3, :3]
    err = np.max(np.abs(R.T @ R - np.eye(3)))
    if err > tol:
        return f"rotation is not orthonormal (max |R^T R - I| = {err:.3g} > {tol:g})"
    det = np.linalg.det(R)
    if det < 0:
        return f"rotation has det {det:+.6f}: a reflection, not a rotation (axis convention flipped?)"
    return None


def check_transform(T: np.ndarray, *, tol: float = ORTHONORMAL_TOL, name: str = "T") -> np.ndarray:
    """Return ``T`` as float64 (4, 4) or raise ValueError saying what is wrong with it."""
    problem = transform_problem(T, tol=tol)
    if problem is not None:
        raise ValueError(f"{name} {problem}")
    return np.asarray(T, dtype=np.float64).copy()


def project_to_so3(R: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (Frobenius norm) via SVD, for (..., 3, 3)."""
    U, _, Vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    d = np.sign(np.linalg.det(U @ Vt))
    U[..., :, 2] *= d[..., None]
    return U @ Vt


# ---- rotation conversions (quaternion order always in the name) -----------------------------

def _canonical_qxyzw(q: np.ndarray) -> np.ndarray:
    # one of the two antipodal quaternions: qw >= 0 (at qw = 0 both are kept as given: a half turn)
    q = np.array(q, dtype=np.float64)
    flip = q[..., 3] < 0
    q[flip] *= -1.0
    return q


def matrix_from_qxyzw(qxyzw: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w), normalised first, to (..., 3, 3) rotation matrices."""
    q = np.asarray(qxyzw, dtype=np.float64)
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(n < 1e-12) or not np.all(np.isfinite(q)):
        raise ValueError("quaternion has zero norm or is not finite")
    flat = (q / n).reshape(-1, 4)
    return Rotation.from_quat(flat).as_matrix().reshape(q.shape[:-1] + (3, 3))


def qxyzw_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotation matrices to unit quaternions (x, y, z, w) with w >= 0."""
    R = np.asarray(R, dtype=np.float64)
    flat = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat()
    return _canonical_qxyzw(flat).reshape(R.shape[:-2] + (4,))


def qwxyz_from_qxyzw(qxyzw: np.ndarray) -> np.ndarray:
    """Reorder (x, y, z, w) -> (w, x, y, z)."""
    q = np.asarray(qxyzw, dtype=np.float64)
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def qxyzw_from_qwxyz(qwxyz: np.ndarray) -> np.ndarray:
    """Reorder (w, x, y, z) -> (x, y, z, w)."""
    q = np.asarray(qwxyz, dtype=np.float64)
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


def matrix_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """(..., 3) rotation vectors (axis * angle, rad) to (..., 3, 3)."""
    rv = np.asarray(rotvec, dtype=np.float64)
    return Rotation.from_rotvec(rv.reshape(-1, 3)).as_matrix().reshape(rv.shape[:-1] + (3, 3))


def rotvec_from_matrix(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations to (..., 3) rotation vectors, angle in [0, pi]."""
    R = np.asarray(R, dtype=np.float64)
    return Rotation.from_matrix(R.reshape(-1, 3, 3)).as_rotvec().reshape(R.shape[:-2] + (3,))


def rotation_angle(R: np.ndarray) -> np.ndarray:
    """Angle (rad, in [0, pi]) of (..., 3, 3) rotations, accurate near 0 and near pi."""
    R = np.asarray(R, dtype=np.float64)
    # atan2(|axis part|, cos part) avoids arccos's loss of precision at small angles
    s = 0.5 * np.linalg.norm(np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0],
                                       R[..., 1, 0] - R[..., 0, 1]], axis=-1), axis=-1)
    c = 0.5 * (np.trace(R, axis1=-2, axis2=-1) - 1.0)
    return np.arctan2(s, c)


def matrix_from_rpy(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (rad, fixed axes x then y then z: R = Rz(y) Ry(p) Rx(r)) to (..., 3, 3)."""
    rpy = np.asarray(rpy, dtype=np.float64)
    r, p, y = rpy[..., 0], rpy[..., 1], rpy[..., 2]
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    R = np.empty(rpy.shape[:-1] + (3, 3))
    R[..., 0, 0] = cy * cp
    R[..., 0, 1] = cy * sp * sr - sy * cr
    R[..., 0, 2] = cy * sp * cr + sy * sr
    R[..., 1, 0] = sy * cp
    R[..., 1, 1] = sy * sp * sr + cy * cr
    R[..., 1, 2] = sy * sp * cr - cy * sr
    R[..., 2, 0] = -sp
    R[..., 2, 1] = cp * sr
    R[..., 2, 2] = cp * cr
    return R


# ---- TUM pose rows -------------------------------------------------------------------------

def tum_row_from_transform(T_a_b: np.ndarray) -> np.ndarray:
    """(..., 4, 4) -> (..., 7) ``x y z qx qy qz qw`` (the TUM trajectory order)."""
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    return np.concatenate([T_a_b[..., :3, 3], qxyzw_from_matrix(T_a_b[..., :3, :3])], axis=-1)


def transform_from_tum_row(row: np.ndarray) -> np.ndarray:
    """(..., 7) ``x y z qx qy qz qw`` -> (..., 4, 4)."""
    row = np.asarray(row, dtype=np.float64)
    return make_transform(matrix_from_qxyzw(row[..., 3:7]), row[..., :3])


# ---- interpolation -------------------------------------------------------------------------

def interpolate_transforms(t_query_s: np.ndarray, t_s: np.ndarray, T_a_b: np.ndarray) -> np.ndarray:
    """Interpolate a pose track at arbitrary timestamps: slerp for rotation, linear for translation.

    Args:
        t_query_s: (M,) query times, each within ``[t_s[0], t_s[-1]]`` (no extrapolation).
        t_s: (N,) strictly increasing sample times, N >= 1.
        T_a_b: (N, 4, 4) poses at ``t_s``.

    Returns:
        (M, 4, 4) interpolated poses; a query equal to a sample time returns that sample exactly.

    Raises:
        ValueError: non-increasing sample times or a query outside the sampled interval.
    """
    t_query_s = np.atleast_1d(np.asarray(t_query_s, dtype=np.float64))
    t_s = np.asarray(t_s, dtype=np.float64)
    T_a_b = np.asarray(T_a_b, dtype=np.float64)
    if t_s.ndim != 1 or T_a_b.shape != (len(t_s), 4, 4):
        raise ValueError(f"need t_s (N,) and T_a_b (N, 4, 4), got {t_s.shape} and {T_a_b.shape}")
    if len(t_s) == 0:
        raise ValueError("no poses to interpolate")
    if np.any(np.diff(t_s) <= 0):
        raise ValueError("sample times must be strictly increasing")
    lo, hi = t_s[0], t_s[-1]
    if np.any(t_query_s < lo) or np.any(t_query_s > hi) or not np.all(np.isfinite(t_query_s)):
        raise ValueError(f"query times must lie within [{lo}, {hi}] (no extrapolation)")
    if len(t_s) == 1:
        return np.repeat(T_a_b, len(t_query_s), axis=0)
    R = Slerp(t_s, Rotation.from_matrix(T_a_b[:, :3, :3]))(t_query_s).as_matrix()
    trans = np.stack([np.interp(t_query_s, t_s, T_a_b[:, k, 3]) for k in range(3)], axis=-1)
    out = make_transform(R, trans)
    # exact samples at exact sample times (slerp is exact only to rounding)
    idx = np.searchsorted(t_s, t_query_s)
    hit = (idx < len(t_s)) & (t_s[np.minimum(idx, len(t_s) - 1)] == t_query_s)
    out[hit] = T_a_b[idx[hit]]
    return out


def se3_exp(xi: np.ndarray) -> np.ndarray:
    """SE(3) exponential of tangent vectors in gtsam's order ``(wx, wy, wz, vx, vy, vz)``.

    ``T @ se3_exp(xi)`` is gtsam's ``Pose3.retract`` (Expmap) of ``xi`` in T's own (body) frame,
    so marginal covariances from gtsam sample poses through this function.

    Args:
        xi: (..., 6).

    Returns:
        (..., 4, 4).
    """
    xi = np.asarray(xi, dtype=np.float64)
    w, v = xi[..., :3], xi[..., 3:]
    R = matrix_from_rotvec(w)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    W = np.zeros(xi.shape[:-1] + (3, 3))
    W[..., 0, 1], W[..., 0, 2], W[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    W[..., 1, 0], W[..., 2, 0], W[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    small = theta < 1e-8
    th = np.where(small, 1.0, theta)
    a = np.where(small, 0.5, (1 - np.cos(th)) / th**2)
    b = np.where(small, 1.0 / 6.0, (th - np.sin(th)) / th**3)
    V = np.eye(3) + a * W + b * (W @ W)
    return make_transform(R, np.einsum("...ij,...j->...i", V, v))
