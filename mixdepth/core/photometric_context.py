"""Photometric error of one mixture component seen in the context of the selected image (``ssim_context``; an
option of this project, not in the paper).

In the paper (and its released code) component k's SSIM at pixel i is computed on component k's own warped image,
so its 3x3 window uses component k's disparities at the neighbours too, including neighbours across an object
boundary where the *other* component is selected and component k is never trained. Training the selected
component at i then also pulls the unselected side of that component towards i's depth, and the error variance
of such straddling windows grows, so the components do not split cleanly at the edge (``tests/test_claim_toy.py``).

With ``ssim_context="selected"`` the window of component k at pixel i holds component k's colour at the centre
and the *selected* image ``c`` (each neighbour coloured by the component that alpha selects there) elsewhere. The
centre pixel enters its own reflect-padded 3x3 window exactly once, so the window means are exact updates of the
selected image's:

    mean_x(i) = box(c)(i) + (x_k(i) - c(i)) / 9,   likewise for x^2 and x y.

The first-order variance is with respect to component k's disparity at i only (the neighbours are other pixels'
selected components): ``var(E_i) = (sum_ch dE_i/dx_{i,ch} s_{i,ch})^2 sigma_i^2``.
"""

from __future__ import annotations

import torch

from mixdepth.core.photometric import (
    SSIM_WEIGHT,
    _check_moment_inputs,
    _check_pair,
    _window,
    ssim_from_window_stats,
    ssim_partials,
)

__all__ = ["selected_image", "error_moments_in_context"]


def selected_image(color_first: torch.Tensor, color_second: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """The image that inference would synthesise: component 2's colour where ``alpha >= 0.5``, else component 1's.

    Args:
        color_first, color_second: ``(B, C, H, W)`` warped colours of the two components.
        alpha: ``(B, 1, H, W)`` mixture weight of component 2 (the choice is not differentiated).

    Returns:
        ``(B, C, H, W)``.
    """
    _check_pair(color_first, color_second, ("color_first", "color_second"))
    batch, _, height, width = color_first.shape
    if alpha.shape != (batch, 1, height, width):
        raise ValueError(f"alpha must be {(batch, 1, height, width)}, got {tuple(alpha.shape)}")
    return torch.where(alpha.detach() >= 0.5, color_second, color_first)


def error_moments_in_context(
    color_mean: torch.Tensor,
    sensitivity: torch.Tensor,
    disp_var: torch.Tensor,
    context: torch.Tensor,
    target: torch.Tensor,
    ssim_weight: float = SSIM_WEIGHT,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and first-order variance of a component's error with its SSIM window filled from ``context``.

    Args:
        color_mean: ``(B, C, H, W)`` the component's warped colour at its mean disparity.
        sensitivity: ``(B, C, H, W)`` ``dC/dd`` of that colour.
        disp_var: ``(B, 1, H, W)`` the component's disparity variance.
        context: ``(B, C, H, W)`` the selected image (:func:`selected_image`).
        target: ``(B, C, H, W)`` target image.
        ssim_weight: weight ``w`` of the SSIM term.

    Returns:
        ``mean`` ``(B, 1, H, W)`` (``E`` at the mean colour) and ``var`` ``(B, 1, H, W)``.
    """
    _check_moment_inputs(color_mean, sensitivity, disp_var, target)
    _check_pair(context, target, ("context", "target"))
    channels = color_mean.shape[1]

    x, y, c = color_mean, target, context
    mc, my, mcc, myy, mcy = torch.chunk(_window(torch.cat([c, y, c * c, y * y, c * y], dim=1)), 5, dim=1)
    mx = mc + (x - c) / 9.0
    parts = ssim_from_window_stats(mx, my, mcc + (x * x - c * c) / 9.0, myy, mcy + (x - c) * y / 9.0)
    s = parts["ssim"]
    ssim_term = (1 - s) / 2
    mean = (ssim_weight * ssim_term.clamp(0, 1) + (1 - ssim_weight) * (x - y).abs()).mean(1, keepdim=True)

    # dSSIM_i/dx_i through the window mean (1/9), variance (2 (x - mean_x) / 9) and covariance ((y - mean_y) / 9).
    ds_dmean, ds_dvar, ds_dcov = ssim_partials(parts)
    ds_dx = (ds_dmean + 2 * ds_dvar * (x - mx) + ds_dcov * (y - my)) / 9.0
    unclamped = ((ssim_term > 0) & (ssim_term < 1)).to(x.dtype)
    de_dx = (-ssim_weight / 2 * unclamped * ds_dx + (1 - ssim_weight) * torch.sign(x - y)) / channels
    slope = (de_dx * sensitivity).sum(1, keepdim=True)
    return mean, slope.square() * disp_var.clamp(min=0)
