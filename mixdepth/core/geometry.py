"""Camera geometry for view synthesis (paper Section 3.2, "reprojection").

Conventions used throughout mixdepth:

* Pixel centres sit at integer coordinates: the centre of the top-left pixel is ``(0, 0)`` and the bottom-right is
  ``(W - 1, H - 1)`` (the ``align_corners=True`` convention of ``grid_sample``).
* Cameras are OpenCV-style (x right, y down, z forward).
* ``T_src_from_tgt`` maps a point in the target camera frame to the source camera frame: ``X_src = T @ X_tgt``.
* Disparity ``d`` is inverse depth, ``depth = 1 / d``.

For a target pixel ``p = [u, v, 1]^T`` with disparity ``d`` the source pixel is obtained from the homogeneous point

    q = r + d t',     r = K_s R K_t^{-1} p,     t' = K_s t,

as ``(q_x / q_z, q_y / q_z)``; multiplying by ``d`` removes the division by disparity, so ``q`` is linear in ``d``
and its derivative is analytic (:func:`pixel_derivative_wrt_disparity`).
"""

from __future__ import annotations

import torch
from kornia.geometry.conversions import axis_angle_to_rotation_matrix
from kornia.utils import create_meshgrid

__all__ = [
    "check_intrinsics",
    "check_transform",
    "pose_vec_to_matrix",
    "invert_transform",
    "homogeneous_pixel_grid",
    "backproject",
    "project",
    "reprojection_terms",
    "project_disparity",
    "pixel_derivative_wrt_disparity",
    "scale_intrinsics",
]

# Homogeneous depth below this counts as "behind the camera"; also keeps q_z away from 0 in divisions.
MIN_HOMOGENEOUS_DEPTH = 1e-3


def check_intrinsics(K: torch.Tensor, batch: int | None = None) -> None:
    """Raise ``ValueError`` unless ``K`` is a ``(B, 3, 3)`` floating tensor (with ``B == batch`` if given)."""
    if not isinstance(K, torch.Tensor) or K.ndim != 3 or K.shape[-2:] != (3, 3):
        raise ValueError(f"K must be a (B, 3, 3) tensor, got {_describe(K)}")
    if not K.is_floating_point():
        raise ValueError(f"K must be floating point, got dtype {K.dtype}")
    if batch is not None and K.shape[0] != batch:
        raise ValueError(f"K has batch size {K.shape[0]}, expected {batch}")


def check_transform(T: torch.Tensor, batch: int | None = None, name: str = "T_src_from_tgt") -> None:
    """Raise ``ValueError`` unless ``T`` is a ``(B, 4, 4)`` floating tensor (with ``B == batch`` if given)."""
    if not isinstance(T, torch.Tensor) or T.ndim != 3 or T.shape[-2:] != (4, 4):
        raise ValueError(f"{name} must be a (B, 4, 4) tensor, got {_describe(T)}")
    if not T.is_floating_point():
        raise ValueError(f"{name} must be floating point, got dtype {T.dtype}")
    if batch is not None and T.shape[0] != batch:
        raise ValueError(f"{name} has batch size {T.shape[0]}, expected {batch}")


def _describe(x: object) -> str:
    if isinstance(x, torch.Tensor):
        return f"tensor of shape {tuple(x.shape)}"
    return type(x).__name__


def pose_vec_to_matrix(axisangle: torch.Tensor, translation: torch.Tensor, invert: bool = False) -> torch.Tensor:
    """Rigid transform ``[R | t]`` from an axis-angle rotation and a translation.

    Args:
        axisangle: ``(B, 3)`` rotation vector (axis times angle in radians).
        translation: ``(B, 3)`` translation.
        invert: return the inverse transform ``[R^T | -R^T t]`` instead (Monodepth2 convention for a source frame
            that precedes the target: the pose network sees ``(source, target)`` and the result is inverted).

    Returns:
        ``(B, 4, 4)`` homogeneous transform.
    """
    if axisangle.ndim != 2 or axisangle.shape[-1] != 3:
        raise ValueError(f"axisangle must be (B, 3), got {tuple(axisangle.shape)}")
    if translation.shape != axisangle.shape:
        raise ValueError(f"translation must be (B, 3) like axisangle, got {tuple(translation.shape)}")
    rotation = axis_angle_to_rotation_matrix(axisangle)
    t = translation.unsqueeze(-1)
    if invert:
        rotation = rotation.transpose(1, 2)
        t = -rotation @ t
    bottom = torch.zeros_like(axisangle[:, None, :1]).expand(-1, 1, 4).clone()
    bottom[..., 3] = 1.0
    return torch.cat([torch.cat([rotation, t], dim=2), bottom], dim=1)


def invert_transform(T: torch.Tensor) -> torch.Tensor:
    """Inverse of a rigid ``(B, 4, 4)`` transform, computed as ``[R^T | -R^T t]``."""
    check_transform(T, name="T")
    rotation_t = T[:, :3, :3].transpose(1, 2)
    t = -rotation_t @ T[:, :3, 3:]
    out = torch.zeros_like(T)
    out[:, :3, :3] = rotation_t
    out[:, :3, 3:] = t
    out[:, 3, 3] = 1.0
    return out


def homogeneous_pixel_grid(
    height: int, width: int, device: torch.device | None = None, dtype: torch.dtype = torch.float32
) -> torch.Tensor:
    """Pixel centres as homogeneous coordinates.

    Returns:
        ``(1, 3, H, W)`` tensor with channels ``(u, v, 1)``, ``u`` in ``[0, W - 1]``, ``v`` in ``[0, H - 1]``.
    """
    grid = create_meshgrid(height, width, normalized_coordinates=False, device=device, dtype=dtype)  # (1,H,W,2)
    grid = grid.permute(0, 3, 1, 2)
    return torch.cat([grid, torch.ones_like(grid[:, :1])], dim=1)


def backproject(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """Lift every pixel to a 3-D point in its camera frame: ``X = depth * K^{-1} [u, v, 1]^T``.

    Args:
        depth: ``(B, 1, H, W)`` depth along the optical axis.
        K: ``(B, 3, 3)`` intrinsics.

    Returns:
        ``(B, 3, H, W)`` camera-frame points.
    """
    if depth.ndim != 4 or depth.shape[1] != 1:
        raise ValueError(f"depth must be (B, 1, H, W), got {tuple(depth.shape)}")
    batch, _, height, width = depth.shape
    check_intrinsics(K, batch)
    pixels = homogeneous_pixel_grid(height, width, depth.device, depth.dtype).flatten(2)  # (1, 3, N)
    rays = torch.linalg.inv(K.to(depth.dtype)) @ pixels
    return rays.view(batch, 3, height, width) * depth


def project(points: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pinhole projection ``u = K X / z``.

    Args:
        points: ``(B, 3, H, W)`` camera-frame points.
        K: ``(B, 3, 3)`` intrinsics.

    Returns:
        ``(B, 2, H, W)`` pixel coordinates and ``(B, 1, H, W)`` depths ``z``. Points with
        ``z < MIN_HOMOGENEOUS_DEPTH`` get their ``z`` clamped for the division; mask them with the returned depth.
    """
    if points.ndim != 4 or points.shape[1] != 3:
        raise ValueError(f"points must be (B, 3, H, W), got {tuple(points.shape)}")
    batch, _, height, width = points.shape
    check_intrinsics(K, batch)
    q = (K.to(points.dtype) @ points.flatten(2)).view(batch, 3, height, width)
    z = q[:, 2:3]
    return q[:, :2] / z.clamp(min=MIN_HOMOGENEOUS_DEPTH), z


def reprojection_terms(
    K_tgt: torch.Tensor, K_src: torch.Tensor, T_src_from_tgt: torch.Tensor, height: int, width: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """The two disparity-independent parts of ``q = r + d t'``.

    Args:
        K_tgt, K_src: ``(B, 3, 3)`` intrinsics of the target and source cameras.
        T_src_from_tgt: ``(B, 4, 4)`` target-to-source transform.
        height, width: target image size.

    Returns:
        ``r`` ``(B, 3, H, W)`` = ``K_s R K_t^{-1} [u, v, 1]^T`` and ``t'`` ``(B, 3, 1, 1)`` = ``K_s t``.
    """
    batch = T_src_from_tgt.shape[0]
    check_intrinsics(K_tgt, batch)
    check_intrinsics(K_src, batch)
    check_transform(T_src_from_tgt, batch)
    dtype = T_src_from_tgt.dtype
    pixels = homogeneous_pixel_grid(height, width, T_src_from_tgt.device, dtype).flatten(2)
    rotation = T_src_from_tgt[:, :3, :3]
    K_src = K_src.to(dtype)
    r = (K_src @ rotation @ torch.linalg.inv(K_tgt.to(dtype)) @ pixels).view(batch, 3, height, width)
    t_prime = (K_src @ T_src_from_tgt[:, :3, 3:]).view(batch, 3, 1, 1)
    return r, t_prime


def project_disparity(
    disparity: torch.Tensor, r: torch.Tensor, t_prime: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Source-image pixel position of every target pixel (paper's ``f_reproj``).

    Args:
        disparity: ``(B, 1, H, W)`` target disparity.
        r, t_prime: from :func:`reprojection_terms`.

    Returns:
        ``uv`` ``(B, 2, H, W)`` source pixel coordinates and ``q`` ``(B, 3, H, W)`` the homogeneous point
        ``r + d t'``; ``q_z > 0`` exactly when the point is in front of the source camera (for ``d > 0``).
    """
    q = r + disparity * t_prime
    return q[:, :2] / q[:, 2:3].clamp(min=MIN_HOMOGENEOUS_DEPTH), q


def pixel_derivative_wrt_disparity(q: torch.Tensor, t_prime: torch.Tensor) -> torch.Tensor:
    """Analytic ``d(u, v)/dd`` of the reprojected position (paper's ``f'_reproj``).

    With ``u = q_x / q_z`` and ``dq/dd = t'``: ``du/dd = (t'_x q_z - t'_z q_x) / q_z^2`` and likewise for ``v``.

    Args:
        q: ``(B, 3, H, W)`` homogeneous point from :func:`project_disparity`.
        t_prime: ``(B, 3, 1, 1)``.

    Returns:
        ``(B, 2, H, W)`` derivative of ``(u, v)`` with respect to the disparity.
    """
    q_z = q[:, 2:3].clamp(min=MIN_HOMOGENEOUS_DEPTH)
    return (t_prime[:, :2] * q_z - t_prime[:, 2:3] * q[:, :2]) / q_z.square()


def scale_intrinsics(K: torch.Tensor, from_size: tuple[int, int], to_size: tuple[int, int]) -> torch.Tensor:
    """Rescale ``(..., 3, 3)`` intrinsics from image size ``(H0, W0)`` to ``(H1, W1)``.

    Pixel centres at integers: ``fx' = fx W1/W0``, ``cx' = (cx + 0.5) W1/W0 - 0.5`` (same for y).
    """
    (h0, w0), (h1, w1) = from_size, to_size
    sx, sy = w1 / w0, h1 / h0
    out = K.clone()
    out[..., 0, 0] = K[..., 0, 0] * sx
    out[..., 1, 1] = K[..., 1, 1] * sy
    out[..., 0, 2] = (K[..., 0, 2] + 0.5) * sx - 0.5
    out[..., 1, 2] = (K[..., 1, 2] + 0.5) * sy - 0.5
    return out
