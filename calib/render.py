"""Exact synthetic images of calibration targets, for ground truth in tests, examples, the demo.

Each supersampled pixel is undistorted through the full lens model, intersected with the board
plane (z = 0 in the board frame) and the target's analytic pattern is sampled there; samples are
box-averaged into pixels, then optional Gaussian blur and noise are applied. Corner positions in
such an image are known exactly (``project_points``), so a detector can be judged on them; never
judge accuracy on images the detector itself produced.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

from rigtools.camera import Camera
from rigtools.se3 import transform_points

from .targets import Target


@dataclass(frozen=True)
class RenderSettings:
    """Image formation. Levels are fractions of 255."""

    supersample: int = 3
    blur_sigma_px: float = 0.6
    noise_sigma: float = 2.0       # grey levels (of 255)
    black: float = 0.08
    white: float = 0.92
    background: float = 0.45        # beyond the printed sheet
    margin: float = 1.0             # white paper around the pattern, in pattern units (squares/gaps)


@functools.lru_cache(maxsize=4)
def _sample_directions(camera_key, supersample: int) -> np.ndarray:
    camera = _CAMERAS[camera_key]
    s = supersample
    off = (np.arange(s) + 0.5) / s - 0.5
    u = (np.arange(camera.width)[:, None] + off[None, :]).reshape(-1)    # (W*s,)
    v = (np.arange(camera.height)[:, None] + off[None, :]).reshape(-1)   # (H*s,)
    uu, vv = np.meshgrid(u, v)
    return camera.unproject(np.stack([uu, vv], axis=-1)).astype(np.float64)  # (H*s, W*s, 3)


_CAMERAS: dict = {}


def _camera_key(camera: Camera):
    key = (camera.width, camera.height, camera.model, camera.K.tobytes(), camera.dist.tobytes())
    _CAMERAS[key] = camera
    return key


def render_target(target: Target, camera: Camera, T_cam_board: np.ndarray, *,
                  settings: RenderSettings = RenderSettings(), rng: np.random.Generator | None = None) -> np.ndarray:
    """Render an 8-bit grey image of ``target`` seen by ``camera`` at ``T_cam_board``.

    Args:
        target: the calibration target.
        camera: intrinsics (with distortion).
        T_cam_board: (4, 4) board pose in the camera frame.
        settings: supersampling, blur, noise, grey levels.
        rng: noise generator (required when ``settings.noise_sigma > 0``).

    Returns:
        (H, W) uint8 image.
    """
    s = settings.supersample
    d = _sample_directions(_camera_key(camera), s)               # (H*s, W*s, 3)
    R, t = T_cam_board[:3, :3], T_cam_board[:3, 3]
    n = R[:, 2]                                                    # board normal in camera frame
    denom = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        lam = (n @ t) / denom                                      # ray parameter to the plane
        hit = np.isfinite(lam) & (lam > 0) & np.all(np.isfinite(d), axis=-1)
        p_cam = d * np.where(hit, lam, 0.0)[..., None]
    xy = ((p_cam - t) @ R)[..., :2]                                # board frame (R^T (p - t))
    x0, x1, y0, y1 = target.extent()
    pad = settings.margin * _pattern_unit(target)
    on_sheet = hit & (xy[..., 0] >= x0 - pad) & (xy[..., 0] <= x1 + pad) & (xy[..., 1] >= y0 - pad) \
        & (xy[..., 1] <= y1 + pad)
    on_pattern = on_sheet & (xy[..., 0] >= x0) & (xy[..., 0] < x1) & (xy[..., 1] >= y0) & (xy[..., 1] < y1)
    img = np.full(d.shape[:2], settings.background)
    img[on_sheet] = settings.white
    vals = target.intensity(xy[on_pattern])
    img[on_pattern] = settings.black + (settings.white - settings.black) * vals
    H, W = camera.height, camera.width
    img = img.reshape(H, s, W, s).mean(axis=(1, 3)) * 255.0
    if settings.blur_sigma_px > 0:
        img = cv2.GaussianBlur(img, (0, 0), settings.blur_sigma_px)
    if settings.noise_sigma > 0:
        if rng is None:
            raise ValueError("rng is required for noise")
        img = img + rng.normal(0.0, settings.noise_sigma, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def _pattern_unit(target: Target) -> float:
    kind = target.kind
    if kind == "checkerboard":
        return max(target.col_spacing_m, target.row_spacing_m)
    if kind == "aprilgrid":
        return target.tag_size_m * max(target.tag_spacing, 0.25)
    return target.square_size_m * 0.5


def project_points(target: Target, camera: Camera, T_cam_board: np.ndarray) -> np.ndarray:
    """Exact pixel positions of every target point: (M, 2), NaN where not imaged.

    A point is imaged when it projects inside the image and its pixel unprojects back onto its
    own direction: beyond the radius where a wide lens's polynomial folds over, the model sends
    points to pixels whose ray is another one, and ``render_target`` never draws them there.
    """
    p_cam = transform_points(T_cam_board, target.object_points())        # (M, 3)
    uv = camera.project(p_cam)
    with np.errstate(invalid="ignore"):
        d_back = camera.unproject(uv)                                    # (M, 3), NaN without an inverse
        cos = np.sum(d_back * p_cam, axis=1) / np.linalg.norm(p_cam, axis=1)
    uv[~(cos > 1.0 - 1e-9)] = np.nan
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= camera.width - 0.5) & (uv[:, 1] >= -0.5) \
        & (uv[:, 1] <= camera.height - 0.5)
    uv[~inside] = np.nan
    return uv


def look_at_board(target: Target, *, distance_m: float, yaw_deg: float = 0.0, pitch_deg: float = 0.0,
                  roll_deg: float = 0.0, offset_m: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """A ``T_cam_board`` that puts the pattern's centre ``distance_m`` ahead, tilted by yaw/pitch/roll.

    The board faces the camera (its normal points back at it); ``offset_m`` moves the board
    centre in the camera's x/y plane.
    """
    from rigtools.se3 import make_transform
    from scipy.spatial.transform import Rotation
    x0, x1, y0, y1 = target.extent()
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2, 0.0])
    # board axes in camera: x right, y down, board z away from the camera (facing it)
    R0 = np.eye(3)
    if target.kind == "aprilgrid":  # Kalibr's y is up as printed and z comes out of the board
        R0 = np.diag([1.0, -1.0, -1.0])
    R_tilt = Rotation.from_euler("yxz", [yaw_deg, pitch_deg, roll_deg], degrees=True).as_matrix()
    R = R_tilt @ R0
    t = np.array([offset_m[0], offset_m[1], distance_m]) - R @ centre
    return make_transform(R, t)
