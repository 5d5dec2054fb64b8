"""Calibration-noise injection for sensitivity studies (CONTRACT.md ``anyview rig perturb``).

Three modes, all deterministic for a given ``numpy.random.Generator`` state:

- ``exact``: each option is an exact magnitude in a uniformly random direction. The camera is
  rotated by exactly ``rot_deg`` about a random axis through its centre; its centre moves by
  exactly ``trans_mm`` along a random direction; fx and fy are both scaled by
  ``(1 + s * focal_pct / 100)`` with the sign s drawn at random; (cx, cy) shifts by
  ``principal_px`` along a random image direction.
- ``gaussian``: each option is a standard deviation: rotation vector ~ N(0, rot_deg^2 I3),
  centre offset ~ N(0, trans_mm^2 I3), one focal scale 1 + N(0, (focal_pct/100)^2) for fx and fy,
  principal offset ~ N(0, principal_px^2 I2).
- ``covariance``: a draw from the camera's own ``calibration.covariance`` (CONVENTIONS.md),
  scaled by ``scale`` (in standard deviations).

A mounted camera is perturbed in ``T_link_cam``, a fixed one in ``T_world_cam``; rotation and
centre offsets are expressed in that parent frame. Random numbers are drawn in the same order
whatever the magnitudes, so one seed gives the same directions at every magnitude of a sweep.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from .camera import Camera
from .rig import Rig, RigCamera
from .se3 import make_transform, matrix_from_rotvec, se3_exp

PerturbMode = Literal["exact", "gaussian"]
POSE_NAMES = ("rx", "ry", "rz", "tx", "ty", "tz")
INTRINSIC_NAMES = ("fx", "fy", "cx", "cy")


@dataclass(frozen=True)
class Perturbation:
    """Magnitudes (exact mode) or standard deviations (gaussian mode) of a perturbation."""

    rot_deg: float = 0.0
    trans_mm: float = 0.0
    focal_pct: float = 0.0
    principal_px: float = 0.0
    mode: PerturbMode = "exact"

    def __post_init__(self):
        for key in ("rot_deg", "trans_mm", "focal_pct", "principal_px"):
            v = getattr(self, key)
            if not np.isfinite(v) or v < 0:
                raise ValueError(f"{key} must be a finite number >= 0, got {v}")
        if self.mode not in ("exact", "gaussian"):
            raise ValueError(f"mode must be exact or gaussian, got {self.mode!r}")
        if self.mode == "exact" and self.rot_deg > 180:
            # a rotation by 400 deg is one by 40 deg: the record would name an angle the rig does not have
            raise ValueError(f"rot_deg must be at most 180 in exact mode (a rotation's angle), got {self.rot_deg}")
        if self.mode == "exact" and self.focal_pct >= 100:
            raise ValueError("focal_pct must be below 100 (the focal length must stay positive)")


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _apply(rc: RigCamera, *, R_delta: np.ndarray, dc_parent: np.ndarray, focal_scale: float,
           dpp: np.ndarray, record: dict[str, Any]) -> RigCamera:
    """Rotate about the camera centre (R_parent_cam <- R_delta @ R_parent_cam), move the centre,
    scale focal lengths, shift the principal point."""
    T = rc.T_parent_cam
    T_new = make_transform(R_delta @ T[:3, :3], T[:3, 3] + dc_parent)
    K = np.array(rc.camera.K)
    K[0, 0] *= focal_scale
    K[1, 1] *= focal_scale
    K[0, 2] += dpp[0]
    K[1, 2] += dpp[1]
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"camera '{rc.name}': the perturbation makes a focal length non-positive")
    camera = rc.camera.with_intrinsics(K=K)
    calibration = dict(rc.calibration)
    calibration["perturbation"] = record
    return replace(rc.with_pose(T_new), camera=camera, calibration=calibration)


def perturb_camera(rc: RigCamera, p: Perturbation, rng: np.random.Generator) -> RigCamera:
    """Perturb one camera (see the module docstring for the semantics)."""
    # fixed draw order: rotation (3), translation (3), focal (1), principal point (1)
    g_rot, g_trans, g_focal, g_pp = rng.standard_normal(3), rng.standard_normal(3), rng.standard_normal(), \
        rng.uniform(0.0, 2 * np.pi)
    if p.mode == "exact":
        axis, direction = _unit(g_rot), _unit(g_trans)
        rotvec = axis * np.deg2rad(p.rot_deg)
        dc = direction * p.trans_mm * 1e-3
        focal_scale = 1.0 + np.sign(g_focal or 1.0) * p.focal_pct / 100.0
        dpp = p.principal_px * np.array([np.cos(g_pp), np.sin(g_pp)])
    else:
        rotvec = g_rot * np.deg2rad(p.rot_deg)
        dc = g_trans * p.trans_mm * 1e-3
        focal_scale = 1.0 + g_focal * p.focal_pct / 100.0
        # gaussian principal offset: two normals from the same angle-free stream
        dpp = p.principal_px * rng.standard_normal(2)
    record = {"mode": p.mode, "frame": "T_link_cam" if rc.is_mounted else "T_world_cam",
              "rot_deg": float(np.rad2deg(np.linalg.norm(rotvec))),
              "rot_axis": (_unit(rotvec) if np.linalg.norm(rotvec) > 0 else np.zeros(3)).tolist(),
              "trans_mm": float(np.linalg.norm(dc) * 1e3), "trans_parent_m": dc.tolist(),
              "focal_scale": float(focal_scale), "principal_shift_px": dpp.tolist()}
    return _apply(rc, R_delta=matrix_from_rotvec(rotvec), dc_parent=dc, focal_scale=focal_scale, dpp=dpp,
                  record=record)


def covariance_of(rc: RigCamera) -> tuple[list[str], np.ndarray] | None:
    """The (names, matrix) covariance a camera's calibration block carries, or None."""
    cov = rc.calibration.get("covariance") if isinstance(rc.calibration, dict) else None
    if not isinstance(cov, dict) or "names" not in cov or "matrix" not in cov:
        return None
    names = [str(n) for n in cov["names"]]
    M = np.array(cov["matrix"], dtype=np.float64)
    if M.shape != (len(names), len(names)) or not np.all(np.isfinite(M)):
        raise ValueError(f"camera '{rc.name}': calibration.covariance.matrix must be "
                         f"{len(names)}x{len(names)} numbers")
    if np.abs(M - M.T).max() > 1e-9 * max(np.abs(M).max(), 1e-300):
        raise ValueError(f"camera '{rc.name}': calibration.covariance.matrix is not symmetric")
    if np.linalg.eigvalsh(0.5 * (M + M.T)).min() < -1e-12 * max(1.0, np.abs(M).max()):
        raise ValueError(f"camera '{rc.name}': calibration.covariance.matrix is not positive semi-definite")
    known = set(POSE_NAMES) | set(INTRINSIC_NAMES) | {f"dist{i}" for i in range(len(rc.camera.dist))}
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ValueError(f"camera '{rc.name}': calibration.covariance has unknown parameter names {unknown}")
    return names, M


def sample_camera_from_covariance(rc: RigCamera, rng: np.random.Generator, *, scale: float = 1.0) -> RigCamera:
    """Draw a camera from its calibration covariance (``scale`` multiplies the standard deviation).

    Pose parameters ``rx ry rz tx ty tz`` are gtsam Pose3 local coordinates of the stored pose:
    ``T' = T @ se3_exp(xi)``. Intrinsic parameters ``fx fy cx cy dist0..`` are additive.
    """
    got = covariance_of(rc)
    if got is None:
        raise ValueError(f"camera '{rc.name}' has no calibration.covariance to sample from")
    names, M = got
    # eigen-decomposition rather than Cholesky: covariances from marginals are often singular
    w, U = np.linalg.eigh(0.5 * (M + M.T))
    delta = U @ (np.sqrt(np.clip(w, 0, None)) * rng.standard_normal(len(names))) * scale
    by_name = dict(zip(names, delta))
    xi = np.array([by_name.get(n, 0.0) for n in POSE_NAMES])
    T_new = rc.T_parent_cam @ se3_exp(xi)
    K = np.array(rc.camera.K)
    K[0, 0] += by_name.get("fx", 0.0)
    K[1, 1] += by_name.get("fy", 0.0)
    K[0, 2] += by_name.get("cx", 0.0)
    K[1, 2] += by_name.get("cy", 0.0)
    dist = np.array(rc.camera.dist)
    for i in range(len(dist)):
        dist[i] += by_name.get(f"dist{i}", 0.0)
    if K[0, 0] <= 0 or K[1, 1] <= 0:
        raise ValueError(f"camera '{rc.name}': the sample at --scale {scale:g} makes a focal length non-positive")
    camera = Camera(rc.camera.width, rc.camera.height, rc.camera.model, K, dist)
    calibration = dict(rc.calibration)
    calibration["perturbation"] = {"mode": "covariance", "scale": float(scale),
                                   "delta": {n: float(v) for n, v in by_name.items()}}
    return replace(rc.with_pose(T_new), camera=camera, calibration=calibration)


def perturb_rig(rig: Rig, *, seed: int, perturbation: Perturbation | None = None, from_covariance: bool = False,
                scale: float = 1.0, cameras: list[str] | None = None) -> Rig:
    """Perturb some or all cameras of a rig, deterministically for ``seed``.

    Each camera gets its own random stream (seeded by ``seed`` and its position in the rig), so
    perturbing one camera or all of them gives that camera the same draw.

    Args:
        rig: the rig.
        seed: random seed.
        perturbation: magnitudes (exact/gaussian mode); ignored with ``from_covariance``.
        from_covariance: sample from each camera's calibration covariance instead.
        scale: standard deviations for covariance sampling.
        cameras: names to perturb (default: all).
    """
    names = list(rig.cameras) if cameras is None else cameras
    for name in names:
        rig.camera(name)
    out = rig
    for index, name in enumerate(rig.cameras):
        if name not in names:
            continue
        rng = np.random.default_rng([seed, index])
        rc = rig.cameras[name]
        if from_covariance:
            new = sample_camera_from_covariance(rc, rng, scale=scale)
        else:
            new = perturb_camera(rc, perturbation or Perturbation(), rng)
        new.calibration["perturbation"]["seed"] = int(seed)
        out = out.with_camera(new)
    return out
