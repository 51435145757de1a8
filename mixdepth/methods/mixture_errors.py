"""One source view compared with the target for both mixture components: the error mean and its propagated variance.

The per-source step of the mixture loss (paper Sections 3.2-3.3): both components' means are warped in one
batch, their photometric error (eq. 7) and its variance through the bilinear colour sampling and the SSIM window
are computed, and, with ``error_window="shiftable_ssim"``, the SSIM part is taken from the best window containing
the pixel.
"""

from __future__ import annotations

from typing import Protocol

import torch

from mixdepth.core.distribution import MixtureParams, VarianceModel
from mixdepth.core.photometric import ErrorVarianceMethod, TargetStats, error_moments, photometric_error
from mixdepth.core.photometric_context import error_moments_in_context, selected_image
from mixdepth.core.propagation import warp_with_sensitivity
from mixdepth.losses.reprojection import best_ssim_window_errors
from mixdepth.methods.common import batch_to_components, components_to_batch

__all__ = ["ErrorSettings", "component_errors"]


class ErrorSettings(Protocol):
    """What :func:`component_errors` reads from the method (:class:`~mixdepth.methods.MixtureMethod`)."""

    variance: VarianceModel
    error_variance: ErrorVarianceMethod
    ssim_weight: float
    ssim_context: str
    sigma_loss: str
    error_window: str


def component_errors(
    settings: ErrorSettings,
    params: MixtureParams,
    targets: torch.Tensor,
    target_stats: TargetStats,
    source: torch.Tensor,
    transform: torch.Tensor,
    K: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Error mean, variance and validity ``(B, 2, H, W)`` of both components for one source view.

    Args:
        settings: the method's comparison options.
        params: the mixture at the comparison resolution ``(H, W)``.
        targets: ``(2B, 3, H, W)`` the target repeated for both components.
        target_stats: the window statistics of ``targets``, computed once per loss call.
        source: ``(B, 3, H, W)`` source image.
        transform: ``(B, 4, 4)`` ``T_src_from_tgt``.
        K: ``(B, 3, 3)`` intrinsics at ``(H, W)``.
    """
    mu, var = components_to_batch(params.mu), components_to_batch(params.var)
    twice = (2, 1, 1, 1)
    color, sensitivity, valid = warp_with_sensitivity(source, mu, K, transform, copies=2)
    # variance_only: the error variance sees the warp through detached copies, so L_sigma moves only var.
    only_var = settings.sigma_loss == "variance_only"
    if settings.ssim_context == "selected":
        first, second = color.chunk(2)
        context = selected_image(first, second, params.alpha).repeat(twice)
        mean, error_var = error_moments_in_context(color, sensitivity, var, context, targets, settings.ssim_weight)
        if only_var:
            detached = (color.detach(), sensitivity.detach(), var, context.detach())
            _, error_var = error_moments_in_context(*detached, targets, settings.ssim_weight)
    elif settings.variance.propagates:
        mean, error_var = error_moments(
            color, sensitivity, var, targets, settings.error_variance, settings.ssim_weight, target_stats, only_var
        )
    else:
        # No propagation (const_color): the error variance is the variant's learned constant.
        mean = photometric_error(color, targets, settings.ssim_weight, target_stats)
        error_var = settings.variance.error_variance(mean)
    if settings.error_window == "shiftable_ssim":
        l1_term = (1 - settings.ssim_weight) * (color - targets).abs().mean(1, keepdim=True)
        mean, error_var = best_ssim_window_errors(mean, error_var, l1_term, valid)
    return batch_to_components(mean), batch_to_components(error_var), batch_to_components(valid)
