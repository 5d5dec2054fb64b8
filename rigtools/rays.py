"""Token-aligned Plücker rays (CONTRACT.md, CONVENTIONS.md).

For model input H x W and token stride s (patch 16 x merge 2 = 32), token (i, j), row-major with
i the row, has its centre at ``u = (j + 0.5) s - 0.5``, ``v = (i + 0.5) s - 0.5`` in the resized
image. Its ray is ``r = (d, m)``: ``d`` the unit world-frame direction through the *undistorted*
pixel (the full lens model), ``m = c x d`` with ``c`` the camera centre in the world frame, in
metres (not normalised).

Directions in the camera frame depend only on intrinsics and are computed once per camera in
float64 numpy (``token_directions_cam``); the per-frame part (rotation and moment) is batched in
torch over any leading dims, e.g. views and frames: ``(V, T, N, 6)``.
"""

from __future__ import annotations

import numpy as np
import torch

from .camera import Camera

TOKEN_STRIDE_PX = 32  # Qwen3-VL: patch 16 x spatial merge 2


def token_grid_uv(height: int, width: int, *, stride: int = TOKEN_STRIDE_PX) -> np.ndarray:
    """Pixel centres of the token grid, row-major.

    Args:
        height, width: model input size in pixels (multiples of ``stride``).
        stride: token stride in pixels.

    Returns:
        uv: (N, 2) float64 with N = (height // stride) * (width // stride).
    """
    if height % stride or width % stride or height <= 0 or width <= 0:
        raise ValueError(f"image size {width}x{height} is not a positive multiple of the token stride {stride}")
    i, j = np.meshgrid(np.arange(height // stride), np.arange(width // stride), indexing="ij")
    uv = np.stack([(j + 0.5) * stride - 0.5, (i + 0.5) * stride - 0.5], axis=-1)  # (Hs, Ws, 2)
    return uv.reshape(-1, 2)


def token_directions_cam(camera: Camera, *, image_size: tuple[int, int] = (256, 256),
                         stride: int = TOKEN_STRIDE_PX) -> np.ndarray:
    """Unit camera-frame directions through the token centres of the resized image.

    Args:
        camera: the camera at its native resolution.
        image_size: (height, width) of the model input; the image is stretched to it.
        stride: token stride in pixels.

    Returns:
        d_cam: (N, 3) float64.

    Raises:
        ValueError: the lens model has no inverse at some token centre.
    """
    height, width = image_size
    resized = camera.resized(width, height)
    d_cam = resized.unproject(token_grid_uv(height, width, stride=stride))
    if not np.all(np.isfinite(d_cam)):
        raise ValueError("the distortion model cannot be inverted at some token centres "
                         "(distortion coefficients outside their valid range?)")
    return d_cam


def plucker_rays(d_cam: torch.Tensor | np.ndarray, T_world_cam: torch.Tensor | np.ndarray) -> torch.Tensor:
    """World-frame Plücker rays from camera-frame directions and camera poses.

    Args:
        d_cam: (..., N, 3) unit directions in the camera frame.
        T_world_cam: (..., 4, 4) camera poses; leading dims broadcast against d_cam's.

    Returns:
        rays: (..., N, 6) as ``(d, m)`` in the dtype of the inputs (float64 for numpy inputs).
    """
    # numpy inputs may be read-only (rig poses are): copy rather than alias them
    d_cam = torch.tensor(d_cam) if isinstance(d_cam, np.ndarray) else torch.as_tensor(d_cam)
    T = torch.tensor(T_world_cam) if isinstance(T_world_cam, np.ndarray) else torch.as_tensor(T_world_cam)
    dtype = torch.promote_types(d_cam.dtype, T.dtype)
    d_cam, T = d_cam.to(dtype), T.to(dtype)
    R = T[..., :3, :3]                       # (..., 3, 3)
    c = T[..., None, :3, 3]                  # (..., 1, 3) camera centre in world
    d = torch.einsum("...ij,...nj->...ni", R, d_cam)
    m = torch.linalg.cross(c.expand_as(d), d, dim=-1)
    return torch.cat([d, m], dim=-1)


def camera_token_rays(camera: Camera, T_world_cam: np.ndarray, *, image_size: tuple[int, int] = (256, 256),
                      stride: int = TOKEN_STRIDE_PX, dtype: torch.dtype = torch.float32) -> torch.Tensor:
    """Token rays of one camera at one or many poses.

    Args:
        camera: intrinsics at native resolution.
        T_world_cam: (4, 4) or (T, 4, 4).
        image_size: (height, width) of the model input.

    Returns:
        (N, 6) or (T, N, 6) rays, computed in float64, returned in ``dtype``.
    """
    d_cam = torch.from_numpy(token_directions_cam(camera, image_size=image_size, stride=stride))
    return plucker_rays(d_cam, np.asarray(T_world_cam, dtype=np.float64)).to(dtype)


def reciprocal_product(r_i: torch.Tensor, r_j: torch.Tensor) -> torch.Tensor:
    """Reciprocal product of Plücker lines ``R(r_i, r_j) = d_i . m_j + m_i . d_j``.

    Zero exactly when the two lines are coplanar (they intersect or are parallel); for unit
    directions its magnitude is ``|sin(angle)| * distance`` between the lines.

    Args:
        r_i, r_j: (..., 6) rays ``(d, m)``, broadcast against each other.

    Returns:
        (...) values.
    """
    r_i, r_j = torch.as_tensor(r_i), torch.as_tensor(r_j)
    return (r_i[..., :3] * r_j[..., 3:]).sum(-1) + (r_i[..., 3:] * r_j[..., :3]).sum(-1)
