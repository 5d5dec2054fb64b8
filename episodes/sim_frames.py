"""The one place where the simulator's frames meet ours (ManiSkill 3 / SAPIEN 3).

Ours (CONVENTIONS.md): ``world`` is the robot base, cameras are OpenCV (x right, y down, z forward).
ManiSkill: poses live in the simulator's scene frame ``sim`` (the Panda's base sits at
``T_sim_world``, e.g. x = -0.615 m on the tabletop tasks), and a SAPIEN camera's own axes are x
forward, y left, z up. Its reported ``extrinsic_cv`` is ``T_cam_sim`` with OpenCV camera axes.
Poses are 4x4 float64; SAPIEN quaternions are ``qwxyz``.
"""

from __future__ import annotations

import numpy as np

from rigtools.se3 import compose, invert, make_transform, matrix_from_qxyzw, project_to_so3, qxyzw_from_qwxyz, \
    transform_points

# Columns: the SAPIEN camera axes (forward, left, up) written in OpenCV camera coordinates.
R_CV_SAPIEN = np.array([[0.0, -1.0, 0.0],
                        [0.0, 0.0, -1.0],
                        [1.0, 0.0, 0.0]])
T_CV_SAPIEN = make_transform(R_CV_SAPIEN, np.zeros(3))


def sapien_intrinsic(K: np.ndarray) -> np.ndarray:
    """The 3x3 intrinsic matrix to give SAPIEN (ManiSkill's ``CameraConfig(intrinsic=...)``) for an
    OpenCV camera matrix ``K``.

    OpenCV puts pixel (0, 0)'s centre at (0, 0); SAPIEN's renderer puts the image's top-left corner
    there (measured: a sphere on the optical axis is imaged centred on (cx - 0.5, cy - 0.5) when given
    K as is). So the principal point moves by +0.5 px on both axes, the same shift COLMAP's pixel
    convention takes; the focal lengths and skew are unchanged.
    """
    K_sapien = np.array(K, dtype=np.float64, copy=True)
    K_sapien[0, 2] += 0.5
    K_sapien[1, 2] += 0.5
    return K_sapien


def T_from_pq_wxyz(raw_pose: np.ndarray) -> np.ndarray:
    """(..., 7) SAPIEN raw poses ``(x, y, z, qw, qx, qy, qz)`` to (..., 4, 4) transforms."""
    raw = np.asarray(raw_pose, dtype=np.float64)
    q = qxyzw_from_qwxyz(raw[..., 3:7])
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return make_transform(matrix_from_qxyzw(q), raw[..., :3])


def sapien_camera_pose(T_parent_cam: np.ndarray) -> np.ndarray:
    """Pose to give SAPIEN for an OpenCV camera ``T_parent_cam`` (parent: scene or a mount link).

    Returns:
        T_parent_sapiencam: (4, 4), the same optical centre with SAPIEN's camera axes.
    """
    return compose(np.asarray(T_parent_cam, dtype=np.float64), T_CV_SAPIEN)


def T_sim_cam_for_fixed(T_sim_world: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """Scene-frame SAPIEN pose of a fixed camera given in our world (robot base) frame."""
    return sapien_camera_pose(compose(T_sim_world, T_world_cam))


def T_world_cam_from_extrinsic_cv(extrinsic_cv: np.ndarray, T_sim_world: np.ndarray) -> np.ndarray:
    """The camera pose ManiSkill reports, in our world frame.

    Args:
        extrinsic_cv: (..., 3, 4) or (..., 4, 4) ``T_cam_sim`` with OpenCV camera axes.
        T_sim_world: (4, 4) robot base in the scene frame.

    Returns:
        T_world_cam: (..., 4, 4).
    """
    E = np.array(extrinsic_cv, dtype=np.float64)
    if E.shape[-2:] == (3, 4):
        bottom = np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), E.shape[:-2] + (1, 4))
        E = np.concatenate([E, bottom], axis=-2)
    # The simulator reports float32: its rotation can miss orthonormality by more than the rig
    # reader's 1e-6 (seen: 1.05e-6 on a wrist camera), so it is projected back onto SO(3).
    E[..., :3, :3] = project_to_so3(E[..., :3, :3])
    return compose(invert(T_sim_world), invert(E))


def points_world_from_sim(p_sim: np.ndarray, T_sim_world: np.ndarray) -> np.ndarray:
    """(..., 3) scene-frame points to the world (robot base) frame."""
    p = np.asarray(p_sim, dtype=np.float64)
    return transform_points(invert(T_sim_world), p.reshape(-1, 3)).reshape(p.shape)  # (3,) too
