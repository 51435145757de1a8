"""Edge-aware disparity smoothness (Godard et al. 2017; the paper's L_s)."""

from __future__ import annotations

import torch

__all__ = ["edge_aware_smoothness"]


def edge_aware_smoothness(disp: torch.Tensor, image: torch.Tensor) -> torch.Tensor:
    """Mean of ``|d_x d*| exp(-|d_x I|) + |d_y d*| exp(-|d_y I|)`` with ``d* = d / mean(d)`` per image.

    Normalising by the mean disparity keeps the term from favouring shrinking depth (Monodepth2).

    Args:
        disp: ``(B, 1, H, W)`` disparity.
        image: ``(B, 3, H, W)`` colour image at the same resolution.

    Returns:
        scalar tensor.
    """
    if disp.ndim != 4 or disp.shape[1] != 1:
        raise ValueError(f"disp must be (B, 1, H, W), got {tuple(disp.shape)}")
    if image.ndim != 4 or image.shape[0] != disp.shape[0] or image.shape[-2:] != disp.shape[-2:]:
        raise ValueError(f"image must be (B, C, H, W) matching disp {tuple(disp.shape)}, got {tuple(image.shape)}")
    disp = disp / (disp.mean(dim=(2, 3), keepdim=True) + 1e-7)
    grad_disp_x = (disp[..., :, 1:] - disp[..., :, :-1]).abs()
    grad_disp_y = (disp[..., 1:, :] - disp[..., :-1, :]).abs()
    grad_img_x = (image[..., :, 1:] - image[..., :, :-1]).abs().mean(1, keepdim=True)
    grad_img_y = (image[..., 1:, :] - image[..., :-1, :]).abs().mean(1, keepdim=True)
    return (grad_disp_x * torch.exp(-grad_img_x)).mean() + (grad_disp_y * torch.exp(-grad_img_y)).mean()
