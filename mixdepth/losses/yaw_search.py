"""A photometric search over the camera's yaw, for pose networks that do not learn the rotation (mode M).

Why: from scratch the pose network learns the forward translation but no yaw within the synthetic budget, and with
the true rotation the same pipeline learns (docs/results/synthetic.md, section 3). The yaw is a near-uniform image
shift, which a 1-D search finds even at a flat depth. ``DepthSystem(yaw_search=True)`` corrects each predicted pose
by the best yaw offset from a grid before the loss; the offset is a constant to the gradient, so the networks train
at the corrected pose, where the photometric well is steep.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from mixdepth.core.geometry import pose_vec_to_matrix, scale_intrinsics
from mixdepth.core.propagation import warp

# Offsets searched, degrees: +-3 in quarter-degree steps (the synthetic yaw is 0.5-2.4 deg per frame; KITTI's
# rarely exceeds 3). At quarter resolution a quarter degree is a fifth of a pixel.
YAW_OFFSETS_DEG = tuple(0.25 * k for k in range(-12, 13))
SEARCH_REDUCTION = 4


def with_yaw_offset(T: torch.Tensor, offset: torch.Tensor) -> torch.Tensor:
    """``T`` ``(B, 4, 4)`` with its rotation turned by ``offset`` ``(B,)`` radians about the y axis, left-multiplied
    (the rotation vector ``(0, offset, 0)``); the translation is unchanged."""
    zero = torch.zeros_like(offset)
    turn = pose_vec_to_matrix(torch.stack([zero, offset, zero], dim=-1), torch.stack([zero] * 3, dim=-1))
    out = T.clone()
    out[:, :3, :3] = turn[:, :3, :3].to(T.dtype) @ T[:, :3, :3]
    return out


def alignment_inputs(
    source: torch.Tensor, target: torch.Tensor, depth: torch.Tensor, K: torch.Tensor, reduction: int
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The images and the disparity of a photometric pose fit, checked and area-downsampled by ``reduction``.

    Args:
        source, target: ``(B, 3, H, W)`` images.
        depth: ``(B, 1, H, W)`` positive target depth.
        K: ``(B, 3, 3)`` intrinsics at ``(H, W)``.

    Returns:
        ``source``, ``target`` ``(B, 3, h, w)``, the disparity ``(B, 1, h, w)`` and the intrinsics ``(B, 3, 3)``
        at ``(h, w) = (H // reduction, W // reduction)``.
    """
    if source.shape != target.shape or depth.shape[-2:] != target.shape[-2:] or depth.shape[1] != 1:
        raise ValueError(
            f"source and target must be (B, 3, H, W) of one shape and depth (B, 1, H, W), got "
            f"{tuple(source.shape)}, {tuple(target.shape)}, {tuple(depth.shape)}"
        )
    if not (depth > 0).all():
        raise ValueError("depth must be positive everywhere")
    size = target.shape[-2:]
    small = (max(1, size[0] // reduction), max(1, size[1] // reduction))
    source_small, target_small = F.adaptive_avg_pool2d(source, small), F.adaptive_avg_pool2d(target, small)
    disp_small = F.adaptive_avg_pool2d(1.0 / depth, small)
    return source_small, target_small, disp_small, scale_intrinsics(K, tuple(size), small)


@torch.no_grad()
def search_yaw(
    source: torch.Tensor,
    target: torch.Tensor,
    depth: torch.Tensor,
    K: torch.Tensor,
    T_src_from_tgt: torch.Tensor,
    offsets_deg: tuple[float, ...] = YAW_OFFSETS_DEG,
    reduction: int = SEARCH_REDUCTION,
) -> torch.Tensor:
    """The yaw offset, per sample, whose warp of ``source`` matches ``target`` best (mean L1 over valid pixels).

    The images and the disparity are area-downsampled by ``reduction`` (intrinsics rescaled) so that the search is
    cheap and its cost smooth.

    Args:
        source, target: ``(B, 3, H, W)`` images.
        depth: ``(B, 1, H, W)`` positive target depth (detached).
        K: ``(B, 3, 3)`` intrinsics at ``(H, W)``.
        T_src_from_tgt: ``(B, 4, 4)`` the pose to correct.

    Returns:
        ``(B,)`` the best offset in radians (apply with :func:`with_yaw_offset`).
    """
    source_small, target_small, disp_small, K_small = alignment_inputs(source, target, depth, K, reduction)
    offsets = torch.deg2rad(torch.tensor(offsets_deg, dtype=T_src_from_tgt.dtype, device=T_src_from_tgt.device))
    costs = []
    for offset in offsets:
        turned = with_yaw_offset(T_src_from_tgt, offset.expand(T_src_from_tgt.shape[0]))
        warped, valid = warp(source_small, disp_small, K_small, turned)
        error = (warped - target_small).abs().mean(dim=1, keepdim=True)
        weight = valid.to(error.dtype)
        costs.append((error * weight).sum(dim=(1, 2, 3)) / weight.sum(dim=(1, 2, 3)).clamp(min=1.0))
    return offsets[torch.stack(costs, dim=1).argmin(dim=1)]
