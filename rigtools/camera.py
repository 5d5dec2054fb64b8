"""Camera models (pinhole, OpenCV, OpenCV fisheye): projection, undistortion, resize and crop.

One convention inside the toolkit (CONVENTIONS.md): the OpenCV camera frame (x right, y down,
z forward) and OpenCV pixel coordinates (the centre of the top-left pixel is (0, 0)).

Distortion follows OpenCV exactly:
- ``opencv``: ``dist = (k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x, tau_y]]]])``,
  4, 5, 8, 12 or 14 values (``cv2.projectPoints``).
- ``fisheye``: ``dist = (k1, k2, k3, k4)``, the equidistant Kannala-Brandt model of ``cv2.fisheye``.
- ``pinhole``: no distortion.
Skew is not modelled (``K[0, 1]`` must be 0), as in ``cv2.calibrateCamera``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

CameraModelName = Literal["pinhole", "opencv", "fisheye"]
CAMERA_MODELS: tuple[str, ...] = ("pinhole", "opencv", "fisheye")
DIST_COUNTS: dict[str, tuple[int, ...]] = {"pinhole": (0,), "opencv": (4, 5, 8, 12, 14), "fisheye": (4,)}

_UNDISTORT_ITERS = 40
_UNDISTORT_TOL = 1e-13


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Camera:
    """An intrinsic camera model.

    Attributes:
        width: image width in pixels.
        height: image height in pixels.
        model: ``pinhole`` | ``opencv`` | ``fisheye``.
        K: (3, 3) OpenCV camera matrix ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``.
        dist: (D,) distortion coefficients in OpenCV's order (D = 0 for pinhole).
    """

    width: int
    height: int
    model: CameraModelName
    K: np.ndarray
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        object.__setattr__(self, "K", _readonly(self.K))
        object.__setattr__(self, "dist", _readonly(np.asarray(self.dist, dtype=np.float64).reshape(-1)))
        problem = self.problem()
        if problem is not None:
            key, msg = problem
            raise ValueError(f"{key}: {msg}")

    # -- validation ---------------------------------------------------------------------------
    def problem(self) -> tuple[str, str] | None:
        """(key, message) describing the first thing wrong with this camera, or None."""
        if not isinstance(self.width, (int, np.integer)) or self.width <= 0:
            return "width", f"must be a positive integer, got {self.width!r}"
        if not isinstance(self.height, (int, np.integer)) or self.height <= 0:
            return "height", f"must be a positive integer, got {self.height!r}"
        if self.model not in CAMERA_MODELS:
            return "model", f"must be one of {', '.join(CAMERA_MODELS)}, got {self.model!r}"
        K = self.K
        if K.shape != (3, 3):
            return "K", f"must be 3x3, got shape {K.shape}"
        if not np.all(np.isfinite(K)):
            return "K", "contains NaN or infinity"
        if K[0, 0] <= 0 or K[1, 1] <= 0:
            return "K", f"focal lengths must be positive, got fx={K[0, 0]:g}, fy={K[1, 1]:g}"
        if K[0, 1] != 0 or K[1, 0] != 0 or K[2, 0] != 0 or K[2, 1] != 0 or K[2, 2] != 1:
            return "K", "must have the form [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)"
        if len(self.dist) not in DIST_COUNTS[self.model]:
            want = " or ".join(str(n) for n in DIST_COUNTS[self.model])
            return "dist", f"model {self.model} takes {want} coefficients, got {len(self.dist)}"
        if not np.all(np.isfinite(self.dist)):
            return "dist", "contains NaN or infinity"
        return None

    def principal_point_problem(self) -> tuple[str, str] | None:
        """("K", message) when the principal point lies outside the image, else None.

        Not part of ``problem()``: a crop that leaves out the optical centre, or an optimiser's
        step, legitimately builds such a camera. A camera read from a file has no such reason:
        there it is a K written for another resolution (readers refuse it with this message).
        """
        w, h, cx, cy = self.width, self.height, self.cx, self.cy
        tol = 1e-6                                  # float noise of a resize written to a file
        if -0.5 - tol <= cx <= w - 0.5 + tol and -0.5 - tol <= cy <= h - 0.5 + tol:
            return None
        msg = (f"principal point ({float(round(cx, 3))!r}, {float(round(cy, 3))!r}) lies outside the "
               f"{w}x{h} image")
        size = _resolution_of_principal_point(cx, cy, width=w, height=h)
        if size is None:
            return "K", f"{msg} (cx must be in [-0.5, {w - 0.5:g}], cy in [-0.5, {h - 0.5:g}])"
        return "K", f"{msg}: a K for another resolution ({size[0]}x{size[1]}?)"

    # -- accessors ----------------------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.K[0, 0])

    @property
    def fy(self) -> float:
        return float(self.K[1, 1])

    @property
    def cx(self) -> float:
        return float(self.K[0, 2])

    @property
    def cy(self) -> float:
        return float(self.K[1, 2])

    def __eq__(self, other) -> bool:
        return (isinstance(other, Camera) and (self.width, self.height, self.model)
                == (other.width, other.height, other.model) and np.array_equal(self.K, other.K)
                and np.array_equal(self.dist, other.dist))

    def __repr__(self) -> str:
        return (f"Camera({self.width}x{self.height}, {self.model}, fx={self.fx:.6g}, fy={self.fy:.6g}, "
                f"cx={self.cx:.6g}, cy={self.cy:.6g}, dist={np.round(self.dist, 6).tolist()})")

    def with_intrinsics(self, *, K: np.ndarray | None = None, dist: np.ndarray | None = None) -> "Camera":
        """A copy with a new K and/or distortion."""
        return replace(self, K=self.K if K is None else K, dist=self.dist if dist is None else dist)

    # -- distortion on normalised coordinates -------------------------------------------------
    def distort(self, xy: np.ndarray) -> np.ndarray:
        """Apply the lens distortion to undistorted normalised coordinates.

        Args:
            xy: (..., 2) points ``(x/z, y/z)`` in the ideal image plane.

        Returns:
            (..., 2) distorted normalised coordinates (before K).
        """
        xy = np.asarray(xy, dtype=np.float64)
        if self.model == "pinhole":
            return xy.copy()
        if self.model == "fisheye":
            return _fisheye_distort(xy, self.dist)
        return _opencv_distort(xy, self.dist)

    def undistort(self, xy_d: np.ndarray) -> np.ndarray:
        """Invert ``distort``: distorted normalised coordinates to undistorted ones.

        Solved by Newton's method to ~1e-13; points where the distortion cannot be inverted
        (outside the region where the lens model is one-to-one) come back as NaN, never as a
        plausible wrong point.

        Args:
            xy_d: (..., 2).

        Returns:
            (..., 2), NaN where there is no valid inverse.
        """
        xy_d = np.asarray(xy_d, dtype=np.float64)
        if self.model == "pinhole":
            return xy_d.copy()
        if self.model == "fisheye":
            theta, phi_xy = _fisheye_theta(xy_d, self.dist)
            with np.errstate(invalid="ignore"):
                r = np.where(theta < np.pi / 2, np.tan(theta), np.nan)
            return phi_xy * r[..., None]
        return _newton_undistort(xy_d, lambda p: _opencv_distort(p, self.dist),
                                 jacobian=lambda p: _opencv_distort_jacobian(p, self.dist))

    # -- pixels <-> camera frame ----------------------------------------------------------------
    def project(self, p_cam: np.ndarray) -> np.ndarray:
        """Project points in the camera frame to pixels.

        Args:
            p_cam: (..., 3) points in the OpenCV camera frame (metres).

        Returns:
            uv: (..., 2) pixels; NaN for points that cannot be imaged (z <= 0 for pinhole and
            opencv; behind 180 degrees for fisheye).
        """
        p = np.asarray(p_cam, dtype=np.float64)
        if self.model == "fisheye":
            rho = np.linalg.norm(p[..., :2], axis=-1)
            theta = np.arctan2(rho, p[..., 2])
            with np.errstate(invalid="ignore", divide="ignore"):
                unit = np.where(rho[..., None] > 0, p[..., :2] / rho[..., None], 0.0)
            xy_d = _fisheye_apply(theta, unit, self.dist)
        else:
            z = p[..., 2:3]
            with np.errstate(invalid="ignore", divide="ignore"):
                xy = np.where(z > 0, p[..., :2] / z, np.nan)
            xy_d = self.distort(xy)
        return self.normalized_to_pixels(xy_d)

    def unproject(self, uv: np.ndarray) -> np.ndarray:
        """Unit viewing directions through pixels, through the full lens model.

        Args:
            uv: (..., 2) pixel coordinates (OpenCV convention).

        Returns:
            d_cam: (..., 3) unit directions in the camera frame; NaN where the lens model has no
            inverse.
        """
        xy_d = self.pixels_to_normalized(uv)
        if self.model == "fisheye":
            theta, unit = _fisheye_theta(xy_d, self.dist)
            return np.concatenate([unit * np.sin(theta)[..., None], np.cos(theta)[..., None]], axis=-1)
        xy = self.undistort(xy_d)
        d = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def pixels_to_normalized(self, uv: np.ndarray) -> np.ndarray:
        """(..., 2) pixels to distorted normalised coordinates (``K^-1`` only)."""
        uv = np.asarray(uv, dtype=np.float64)
        return np.stack([(uv[..., 0] - self.cx) / self.fx, (uv[..., 1] - self.cy) / self.fy], axis=-1)

    def normalized_to_pixels(self, xy_d: np.ndarray) -> np.ndarray:
        """(..., 2) distorted normalised coordinates to pixels (``K`` only)."""
        xy_d = np.asarray(xy_d, dtype=np.float64)
        return np.stack([self.fx * xy_d[..., 0] + self.cx, self.fy * xy_d[..., 1] + self.cy], axis=-1)

    # -- image geometry ---------------------------------------------------------------------
    def scaled(self, sx: float, sy: float, *, width: int | None = None, height: int | None = None) -> "Camera":
        """The camera of the image resized by factors (sx, sy) (CONTRACT.md).

        Pixel coordinates map by ``u' = sx*(u+0.5) - 0.5``, so ``fx' = sx*fx`` and
        ``cx' = sx*(cx+0.5) - 0.5`` (same for y). Distortion acts on normalised coordinates and
        does not change.
        """
        if sx <= 0 or sy <= 0:
            raise ValueError(f"scale factors must be positive, got ({sx}, {sy})")
        K = np.array(self.K)
        K[0, 0] *= sx
        K[1, 1] *= sy
        K[0, 2] = sx * (self.cx + 0.5) - 0.5
        K[1, 2] = sy * (self.cy + 0.5) - 0.5
        w = int(round(self.width * sx)) if width is None else int(width)
        h = int(round(self.height * sy)) if height is None else int(height)
        return replace(self, width=w, height=h, K=K)

    def resized(self, width: int, height: int) -> "Camera":
        """The camera of the image stretched to ``width x height`` (no crop, the default)."""
        return self.scaled(width / self.width, height / self.height, width=width, height=height)

    def cropped(self, *, x0: int, y0: int, width: int, height: int) -> "Camera":
        """The camera of the sub-image whose top-left pixel is pixel (x0, y0) of this image."""
        if width <= 0 or height <= 0:
            raise ValueError(f"crop size must be positive, got {width}x{height}")
        if x0 < 0 or y0 < 0 or x0 + width > self.width or y0 + height > self.height:
            raise ValueError(f"crop ({x0}, {y0}, {width}x{height}) leaves the {self.width}x{self.height} image")
        K = np.array(self.K)
        K[0, 2] -= x0
        K[1, 2] -= y0
        return replace(self, width=int(width), height=int(height), K=K)


def _resolution_of_principal_point(cx: float, cy: float, *, width: int, height: int) -> tuple[int, int] | None:
    """The image size (W', H') of the same aspect whose centre is near (cx, cy), or None.

    A principal point lies near the image centre ``((W'-1)/2, (H'-1)/2)``: one scale k with
    ``2cx + 1 ~ k W`` and ``2cy + 1 ~ k H`` names the resolution the K was calibrated at. k is
    rounded to a quarter (2x, 3x, 2.5x are the usual mix-ups) and both axes must agree with it
    within 5 %, else there is no suggestion.
    """
    kx, ky = (2 * cx + 1) / width, (2 * cy + 1) / height
    k = round(2 * (kx + ky)) / 4                    # the mean of kx and ky, to a quarter
    if k <= 1 or abs(kx - k) > 0.05 * k or abs(ky - k) > 0.05 * k:
        return None
    return int(round(k * width)), int(round(k * height))


# ---- OpenCV rational / thin-prism / tilted model ----------------------------------------------

def _tilt_matrix(tau_x: float, tau_y: float) -> np.ndarray:
    """OpenCV's tilted-sensor matrix: the projective map applied after distortion (14 coeffs)."""
    cx_, sx_ = np.cos(tau_x), np.sin(tau_x)
    cy_, sy_ = np.cos(tau_y), np.sin(tau_y)
    rot_x = np.array([[1, 0, 0], [0, cx_, sx_], [0, -sx_, cx_]])
    rot_y = np.array([[cy_, 0, -sy_], [0, 1, 0], [sy_, 0, cy_]])
    R = rot_y @ rot_x
    proj = np.array([[R[2, 2], 0, -R[0, 2]], [0, R[2, 2], -R[1, 2]], [0, 0, 1]])
    return proj @ R


def _opencv_coefficients(dist: np.ndarray) -> np.ndarray:
    """OpenCV's 4-14 distortion coefficients padded with zeros to all 14."""
    c = np.zeros(14)
    c[: len(dist)] = dist
    return c


def _opencv_distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    c = _opencv_coefficients(dist)
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tx, ty = c
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + k1 * r2 + k2 * r4 + k3 * r6) / (1 + k4 * r2 + k5 * r4 + k6 * r6)
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    if tx != 0 or ty != 0:
        M = _tilt_matrix(tx, ty)
        h = np.stack([xd, yd, np.ones_like(xd)], axis=-1) @ M.T
        return h[..., :2] / h[..., 2:3]
    return np.stack([xd, yd], axis=-1)


def _opencv_distort_jacobian(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """d distort / d xy of ``_opencv_distort``, analytically: (N, 2) -> (N, 2, 2), [i, j] = d out_i / d xy_j."""
    c = _opencv_coefficients(dist)
    k1, k2, p1, p2, k3, k4, k5, k6, s1, s2, s3, s4, tx, ty = c
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    num = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    den = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    radial = num / den
    d_radial = ((k1 + r2 * (2 * k2 + 3 * k3 * r2)) * den - num * (k4 + r2 * (2 * k5 + 3 * k6 * r2))) / (den * den)
    sx = s1 + 2 * s2 * r2                                         # d(s1 r2 + s2 r4) / d r2
    sy = s3 + 2 * s4 * r2
    J = np.empty(x.shape + (2, 2))
    J[..., 0, 0] = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x + 2 * x * sx
    J[..., 0, 1] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * y * sx
    J[..., 1, 0] = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * x * sy
    J[..., 1, 1] = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x + 2 * y * sy
    if tx != 0 or ty != 0:
        # out = h[:2] / h[2] with h = M (xd, yd, 1): chain through the projective map
        M = _tilt_matrix(tx, ty)
        xyd = _opencv_distort(xy, c[:12])                                         # before the tilt
        h = np.concatenate([xyd, np.ones(xyd.shape[:-1] + (1,))], axis=-1) @ M.T   # (..., 3)
        w = h[..., 2:3, None]                                                     # (..., 1, 1)
        P = (M[None, :2, :2] * w - h[..., :2, None] * M[None, 2:3, :2]) / (w * w)  # (..., 2, 2)
        J = P @ J
    return J


def _newton_undistort(xy_d: np.ndarray, distort, jacobian=None) -> np.ndarray:
    """Solve distort(xy) = xy_d per point by Newton's method, with ``jacobian`` (analytic) when
    given, else a central-difference Jacobian."""
    shape = xy_d.shape
    target = xy_d.reshape(-1, 2)
    xy = target.copy()
    h = 1e-7
    ok = np.all(np.isfinite(target), axis=-1)
    ex = np.array([h, 0.0])
    ey = np.array([0.0, h])
    det = np.ones(len(xy))
    for _ in range(_UNDISTORT_ITERS):
        f = distort(xy) - target
        if jacobian is not None:
            J = jacobian(xy)                                                        # (N, 2, 2)
        else:
            J = np.stack([(distort(xy + ex) - distort(xy - ex)) / (2 * h),
                          (distort(xy + ey) - distort(xy - ey)) / (2 * h)], axis=-1)  # (N, 2, 2)
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        with np.errstate(invalid="ignore", divide="ignore"):
            step = np.stack([(J[:, 1, 1] * f[:, 0] - J[:, 0, 1] * f[:, 1]) / det,
                             (-J[:, 1, 0] * f[:, 0] + J[:, 0, 0] * f[:, 1]) / det], axis=-1)
        xy = xy - step
        if np.all(~ok | (np.max(np.abs(step), axis=-1) < _UNDISTORT_TOL)):
            break
    resid = np.max(np.abs(distort(xy) - target), axis=-1)
    # a fold-over (det <= 0) means a second, wrong preimage: reject it
    good = ok & np.isfinite(resid) & (resid < 1e-9) & (det > 0)
    xy[~good] = np.nan
    return xy.reshape(shape)


# ---- fisheye (equidistant Kannala-Brandt, cv2.fisheye) ---------------------------------------

def _fisheye_apply(theta: np.ndarray, unit: np.ndarray, dist: np.ndarray) -> np.ndarray:
    k1, k2, k3, k4 = dist
    t2 = theta * theta
    theta_d = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    return unit * theta_d[..., None]


def _fisheye_distort(xy: np.ndarray, dist: np.ndarray) -> np.ndarray:
    r = np.linalg.norm(xy, axis=-1)
    theta = np.arctan(r)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(r[..., None] > 0, xy / r[..., None], 0.0)
    return _fisheye_apply(theta, unit, dist)


def _fisheye_theta(xy_d: np.ndarray, dist: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angle from the optical axis and unit in-plane direction for distorted normalised points."""
    k1, k2, k3, k4 = dist
    theta_d = np.linalg.norm(xy_d, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        unit = np.where(theta_d[..., None] > 0, xy_d / theta_d[..., None], 0.0)
    theta = theta_d.copy()
    for _ in range(_UNDISTORT_ITERS):
        t2 = theta * theta
        f = theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d
        df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
        step = f / df
        theta = theta - step
        if np.all(~np.isfinite(step) | (np.abs(step) < _UNDISTORT_TOL)):
            break
    t2 = theta * theta
    df = 1 + t2 * (3 * k1 + t2 * (5 * k2 + t2 * (7 * k3 + t2 * 9 * k4)))
    resid = np.abs(theta * (1 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4)))) - theta_d)
    bad = ~np.isfinite(theta) | (resid > 1e-9) | (df <= 0) | (theta < 0) | (theta > np.pi)
    theta = np.where(bad, np.nan, theta)
    return theta, unit
