"""Synthetic calibration sessions with known ground truth (tests, examples, benchmarks, demo)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from rigtools.camera import Camera
from rigtools.se3 import make_transform

from .render import RenderSettings, project_points, render_target
from .targets import Target


@dataclass(frozen=True, eq=False)
class SyntheticView:
    name: str
    image: np.ndarray          # (H, W) uint8
    T_cam_board: np.ndarray    # (4, 4) ground truth


def _board_size(target: Target) -> float:
    x0, x1, y0, y1 = target.extent()
    return float(max(x1 - x0, y1 - y0))


def sample_board_poses(target: Target, camera: Camera, n: int, rng: np.random.Generator, *,
                       fill: tuple[float, float] = (0.35, 0.7), max_tilt_deg: float = 45.0,
                       min_visible: float | None = None) -> list[np.ndarray]:
    """Board poses ``T_cam_board`` whose centres spread over the whole image.

    Args:
        fill: board width as a fraction of the image width (sets the distance).
        max_tilt_deg: largest tilt of the board out of the image plane.
        min_visible: fraction of the target points that must land inside the image (default: all
            for a checkerboard, which is only detected whole; 60 % for the others).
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
        uv = rng.uniform([0.1 * camera.width, 0.1 * camera.height], [0.9 * camera.width, 0.9 * camera.height])
        ray = camera.unproject(uv[None])[0]
        tilt = Rotation.from_rotvec(np.r_[rng.uniform(-1, 1, 2), 0.0] / np.sqrt(2) * np.deg2rad(max_tilt_deg))
        roll = Rotation.from_euler("z", rng.uniform(-180, 180), degrees=True)
        R = (tilt * roll).as_matrix() @ R_face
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
