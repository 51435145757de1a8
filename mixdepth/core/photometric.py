"""Photometric error and its first-order distribution (paper Section 3.3, eq. 7).

The error is the Monodepth convention ``E = 0.85 (1 - SSIM) / 2 + 0.15 |C - T|`` averaged over colour channels, with
SSIM on a 3x3 box window, reflect padding, ``C1 = 0.01^2``, ``C2 = 0.03^2`` and the SSIM term clamped to
``[0, 1]``. Window means use :func:`mixdepth.core.box_filter.box_mean3` (equal to Kornia's ``box_blur`` with reflect
borders, about three times faster on CPU); Kornia's own ``ssim`` uses a Gaussian window, not this one. The target's
window statistics can be computed once (:func:`target_window_stats`) and shared by every source, component and
scale that compares against the same target.

:func:`error_moments` propagates the colour sensitivity ``s = dC/dd`` (from
:func:`mixdepth.core.propagation.warp_with_sensitivity`) into the mean and variance of ``E``; the derivation is
written out in ``docs/method.md``.
"""

from __future__ import annotations

from typing import Literal

import torch

from mixdepth.core.box_filter import box_mean3
from mixdepth.core.window_variance import fused_kernels_take, window_variance

__all__ = [
    "SSIM_C1",
    "SSIM_C2",
    "SSIM_WEIGHT",
    "ssim",
    "ssim_from_window_stats",
    "ssim_partials",
    "target_window_stats",
    "photometric_error",
    "error_moments",
]

SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2
SSIM_WEIGHT = 0.85

ErrorVarianceMethod = Literal["window", "center"]


def _check_pair(x: torch.Tensor, y: torch.Tensor, names: tuple[str, str] = ("pred", "target")) -> None:
    if not isinstance(x, torch.Tensor) or x.ndim != 4:
        raise ValueError(f"{names[0]} must be a (B, C, H, W) tensor, got {getattr(x, 'shape', type(x))}")
    if not isinstance(y, torch.Tensor) or y.shape != x.shape:
        raise ValueError(f"{names[1]} must have the shape of {names[0]} {tuple(x.shape)}, got {getattr(y, 'shape', y)}")
    if x.shape[-1] < 2 or x.shape[-2] < 2:
        raise ValueError(f"{names[0]} must be at least 2x2 for the reflect-padded 3x3 window, got {tuple(x.shape)}")


_window = box_mean3

TargetStats = tuple[torch.Tensor, torch.Tensor]


def target_window_stats(target: torch.Tensor) -> TargetStats:
    """Window means of ``y`` and ``y^2`` of a target image, to share between comparisons against it.

    Args:
        target: ``(B, C, H, W)``.

    Returns:
        ``(mean_y, mean_yy)``, each ``(B, C, H, W)``.
    """
    if not isinstance(target, torch.Tensor) or target.ndim != 4:
        raise ValueError(f"target must be a (B, C, H, W) tensor, got {getattr(target, 'shape', type(target))}")
    mean_y, mean_yy = torch.chunk(_window(torch.cat([target, target * target], dim=1)), 2, dim=1)
    return mean_y, mean_yy


def _check_target_stats(stats: TargetStats | None, target: torch.Tensor) -> TargetStats:
    if stats is None:
        return target_window_stats(target)
    if len(stats) != 2 or any(tuple(part.shape) != tuple(target.shape) for part in stats):
        raise ValueError(f"target_stats must be two maps of the target's shape {tuple(target.shape)}")
    return stats


def _ssim_parts(x: torch.Tensor, y: torch.Tensor, target_stats: TargetStats | None = None) -> dict[str, torch.Tensor]:
    # One window pass over the prediction's three statistics; the target's two come shared or are computed here.
    my, myy = _check_target_stats(target_stats, y)
    mx, mxx, mxy = torch.chunk(_window(torch.cat([x, x * x, x * y], dim=1)), 3, dim=1)
    return ssim_from_window_stats(mx, my, mxx, myy, mxy)


def ssim_from_window_stats(
    mx: torch.Tensor, my: torch.Tensor, mxx: torch.Tensor, myy: torch.Tensor, mxy: torch.Tensor
) -> dict[str, torch.Tensor]:
    """SSIM and its numerator / denominator factors from the window means of ``x, y, x^2, y^2, x y``.

    Args:
        mx, my, mxx, myy, mxy: ``(B, C, H, W)`` window means.

    Returns:
        dict of ``(B, C, H, W)`` maps ``mx, my, n1, n2, d1, d2`` and ``ssim = n1 n2 / (d1 d2)``.
    """
    var_x = mxx - mx * mx
    var_y = myy - my * my
    cov_xy = mxy - mx * my
    n1 = 2 * mx * my + SSIM_C1
    n2 = 2 * cov_xy + SSIM_C2
    d1 = mx * mx + my * my + SSIM_C1
    d2 = var_x + var_y + SSIM_C2
    return {"mx": mx, "my": my, "n1": n1, "n2": n2, "d1": d1, "d2": d2, "ssim": (n1 * n2) / (d1 * d2)}


def ssim_partials(parts: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Partial derivatives of SSIM with respect to the window mean, variance and covariance of ``x`` (each holding
    the other two fixed), from :func:`ssim_from_window_stats`'s output; each ``(B, C, H, W)``."""
    s, d1d2 = parts["ssim"], parts["d1"] * parts["d2"]
    ds_dmean = 2 * parts["my"] * parts["n2"] / d1d2 - s * 2 * parts["mx"] / parts["d1"]
    return ds_dmean, -s / parts["d2"], 2 * parts["n1"] / d1d2


def _check_moment_inputs(
    color_mean: torch.Tensor, sensitivity: torch.Tensor, disp_var: torch.Tensor, target: torch.Tensor
) -> None:
    _check_pair(color_mean, target, ("color_mean", "target"))
    if sensitivity.shape != color_mean.shape:
        raise ValueError(f"sensitivity must match color_mean {tuple(color_mean.shape)}, got {tuple(sensitivity.shape)}")
    batch, _, height, width = color_mean.shape
    if disp_var.shape != (batch, 1, height, width):
        raise ValueError(f"disp_var must be {(batch, 1, height, width)}, got {tuple(disp_var.shape)}")


def ssim(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Structural similarity on a 3x3 box window with reflect padding.

    Args:
        x, y: ``(B, C, H, W)`` images in ``[0, 1]``.

    Returns:
        ``(B, C, H, W)`` SSIM map.
    """
    _check_pair(x, y, ("x", "y"))
    return _ssim_parts(x, y)["ssim"]


def photometric_error(
    pred: torch.Tensor,
    target: torch.Tensor,
    ssim_weight: float = SSIM_WEIGHT,
    target_stats: TargetStats | None = None,
) -> torch.Tensor:
    """Per-pixel ``E = w (1 - SSIM) / 2 + (1 - w) |pred - target|`` averaged over channels (paper eq. 7).

    Args:
        pred: ``(B, C, H, W)`` synthesised image.
        target: ``(B, C, H, W)`` target image.
        ssim_weight: ``w``, 0.85 by convention.
        target_stats: the target's :func:`target_window_stats` when already computed.

    Returns:
        ``(B, 1, H, W)`` error.
    """
    _check_pair(pred, target)
    ssim_term = ((1 - _ssim_parts(pred, target, target_stats)["ssim"]) / 2).clamp(0, 1)
    l1 = (pred - target).abs()
    return (ssim_weight * ssim_term + (1 - ssim_weight) * l1).mean(1, keepdim=True)


def _reflect_multiplicity(size: int, offset: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """How often the pixel at ``index + offset`` enters pixel ``index``'s reflect-padded 3-tap window.

    At the first index the offset -1 reflects onto +1 (so +1 counts twice and -1 not at all); likewise at the end.
    """
    weights = torch.ones(size, device=device, dtype=dtype)
    if offset == -1:
        weights[0], weights[-1] = 0.0, 2.0
    elif offset == 1:
        weights[0], weights[-1] = 2.0, 0.0
    return weights


def error_moments(
    color_mean: torch.Tensor,
    sensitivity: torch.Tensor,
    disp_var: torch.Tensor,
    target: torch.Tensor,
    method: ErrorVarianceMethod = "window",
    ssim_weight: float = SSIM_WEIGHT,
    target_stats: TargetStats | None = None,
    variance_only: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """First-order mean and variance of the photometric error of one mixture component.

    Each warped pixel ``j`` carries colour ``C_j = x_j + s_j (D_j - mu_j)`` with independent ``D_j ~ N(mu_j,
    sigma_j^2)``; the colour channels of one pixel are correlated because they share ``D_j``.

    * ``method="window"`` (default, principled): ``var(E_i) = sum_{j in 3x3(i)} (dE_i/dd_j)^2 sigma_j^2``, exact for
      the reflect-padded window.
    * ``method="center"`` (the paper's released code): SSIM sensitivity through the centre pixel only, L1 standard
      deviation equal to the colour standard deviation, and standard deviations added,
      ``sigma_E = w sigma_SSIM + (1 - w) sigma_L1``.

    Args:
        color_mean: ``(B, C, H, W)`` warped colour at the component mean.
        sensitivity: ``(B, C, H, W)`` ``dC/dd`` (zero where the warp is invalid).
        disp_var: ``(B, 1, H, W)`` disparity variance of the component.
        target: ``(B, C, H, W)`` target image.
        method: ``"window"`` or ``"center"``.
        ssim_weight: weight ``w`` of the SSIM term.
        target_stats: the target's :func:`target_window_stats` when already computed.
        variance_only: the variance sees the colour, the sensitivity and the SSIM statistics through detached
            copies, so its gradient reaches only ``disp_var`` (``sigma_loss="variance_only"``); the mean keeps its
            full gradient. Computed from one SSIM pass, not two.

    Returns:
        ``mean`` ``(B, 1, H, W)`` (= ``E`` at the mean colour) and ``var`` ``(B, 1, H, W)``.
    """
    _check_moment_inputs(color_mean, sensitivity, disp_var, target)
    batch, channels, height, width = color_mean.shape
    if method not in ("window", "center"):
        raise ValueError(f"method must be 'window' or 'center', got {method!r}")

    x, y = color_mean, target
    if method == "window" and not variance_only and _fused_moments_apply(x, sensitivity, y, target_stats):
        my, myy = _check_target_stats(target_stats, y)
        multiplicity = _window_multiplicity(height, width, x.device, x.dtype)
        return _FusedErrorMoments.apply(x, sensitivity, disp_var.to(x.dtype), y, my, myy, multiplicity, ssim_weight)
    parts = _ssim_parts(x, y, target_stats)
    ssim_term = (1 - parts["ssim"]) / 2
    mean = (ssim_weight * ssim_term.clamp(0, 1) + (1 - ssim_weight) * (x - y).abs()).mean(1, keepdim=True)
    if variance_only:
        parts = {key: value.detach() for key, value in parts.items()}
        x, sensitivity, ssim_term = x.detach(), sensitivity.detach(), ssim_term.detach()

    # dSSIM_i/dx_j = w_ij (a_i + 2 b_i x_j + g_i y_j), from SSIM's dependence on the window mean, variance, covariance.
    ds_dmean, ds_dvar, ds_dcov = ssim_partials(parts)
    coef_const = ds_dmean - 2 * ds_dvar * parts["mx"] - ds_dcov * parts["my"]
    # d[(1 - SSIM)/2]/dSSIM = -1/2 where the clamp is inactive; per-channel average divides by C.
    unclamped = ((ssim_term > 0) & (ssim_term < 1)).to(x.dtype)
    scale = -ssim_weight / (2 * channels) * unclamped
    coef_const, coef_x, coef_y = scale * coef_const, scale * 2 * ds_dvar, scale * ds_dcov
    l1_term = (1 - ssim_weight) / channels * (torch.sign(x - y) * sensitivity).sum(1, keepdim=True)

    if method == "center":
        centre = (coef_const + coef_x * x + coef_y * y) * sensitivity / 9.0
        sigma_ssim = centre.sum(1, keepdim=True).abs() / ssim_weight
        sigma_l1 = sensitivity.abs().mean(1, keepdim=True)
        std = disp_var.clamp(min=0).sqrt()
        return mean, ((ssim_weight * sigma_ssim + (1 - ssim_weight) * sigma_l1) * std).square()

    coefs = torch.cat([coef_const, coef_x, coef_y], dim=1)  # (B, 3C, H, W), at pixel i
    fields = torch.cat([sensitivity, x * sensitivity, y * sensitivity], dim=1)  # at pixel j
    multiplicity = _window_multiplicity(height, width, x.device, x.dtype)
    var = window_variance(coefs, fields, disp_var.to(x.dtype), l1_term, multiplicity)
    return mean, var


def _window_multiplicity(height: int, width: int, device: torch.device, dtype: torch.dtype) -> torch.Tensor:
    """``(9, 1, 1, H, W)`` weight of each window offset (row-major ``dy, dx``), box normalisation included."""
    return torch.stack(
        [
            _reflect_multiplicity(height, dy, device, dtype).view(1, 1, height, 1)
            * _reflect_multiplicity(width, dx, device, dtype).view(1, 1, 1, width)
            / 9.0
            for dy in (-1, 0, 1)
            for dx in (-1, 0, 1)
        ]
    )


def _fused_moments_apply(
    x: torch.Tensor, sensitivity: torch.Tensor, y: torch.Tensor, stats: TargetStats | None
) -> bool:
    """Whether :class:`_FusedErrorMoments` can take this call: eager (the compiled graph traces the eager chain),
    the fused kernels able to take the tensors, and the target (and its statistics) constant, since the fused
    backward gives them no gradient."""
    constants = [y, *(stats or ())]
    if torch.compiler.is_compiling() or any(t.requires_grad for t in constants):
        return False
    return fused_kernels_take(x, sensitivity, *constants)


class _FusedErrorMoments(torch.autograd.Function):
    """:func:`error_moments` (``method="window"``) with the per-pixel chain (SSIM, its coefficients, the L1 term) and
    the window variance in the fused CPU kernels (``ssim_moments_cpu.cpp``, ``window_variance_cpu.cpp``) and the
    window means of ``x, x^2, x y`` taken inside; the window variance forms its fields ``(s, x s, y s)`` row by row
    (``window_variance_products_*``), so no stacked 3C-channel map is written. Only the inputs are kept for the
    backward pass, which recomputes the statistics and coefficients (one box pass and one per-pixel pass) instead
    of holding them."""

    @staticmethod
    def forward(ctx, x, sens, disp_var, y, my, myy, multiplicity, ssim_weight):  # noqa: D102
        inputs = [t.contiguous() for t in (x, sens, disp_var, y, my, myy, multiplicity)]
        ctx.save_for_backward(*inputs)
        ctx.ssim_weight = ssim_weight
        x, sens, disp_var, y, *_ = inputs
        mean, coefs, l1, _ = _FusedErrorMoments._terms(*inputs, ssim_weight)
        var = torch.ops.mixdepth_kernels.window_variance_products_forward(coefs, sens, x, y, disp_var, l1, inputs[-1])
        return mean, var

    @staticmethod
    def _terms(x, sens, disp_var, y, my, myy, multiplicity, ssim_weight):
        # The window means of x, x^2 and x y in one kernel pass (box_filter_cpu.cpp), without stacking the products.
        stats = torch.ops.mixdepth_kernels.window_moments(x, y)
        mx, mxx, mxy = stats
        mean, coefs, l1 = torch.ops.mixdepth_kernels.ssim_moment_coefficients(
            x, sens, y, mx, my, mxx, myy, mxy, ssim_weight
        )
        return mean, coefs, l1, stats

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_mean, grad_var):  # noqa: D102
        saved = ctx.saved_tensors  # once: activation checkpointing unpacks each saved tensor a single time
        x, sens, disp_var, y, my, myy, multiplicity = saved
        _, coefs, l1, (mx, mxx, mxy) = _FusedErrorMoments._terms(*saved, ctx.ssim_weight)
        grad_mean = torch.zeros_like(l1) if grad_mean is None else grad_mean
        grad_var = torch.zeros_like(l1) if grad_var is None else grad_var
        # The fields (s, x s, y s) are formed inside the kernel; it returns what they give s and x.
        grad_coefs, grad_s_fields, grad_x_fields, grad_disp_var, grad_l1 = (
            torch.ops.mixdepth_kernels.window_variance_products_backward(
                grad_var.contiguous(), coefs, sens, x, y, disp_var, l1, multiplicity
            )
        )
        grads = (grad_mean, grad_coefs, grad_s_fields, grad_x_fields, grad_l1)
        grad_x, grad_sens, grad_stats = torch.ops.mixdepth_kernels.ssim_moment_coefficients_backward(
            *grads, x, sens, y, mx, my, mxx, myy, mxy, ctx.ssim_weight
        )
        # Through the window means of x, x^2 and x y back to x, in one kernel pass (box_filter_cpu.cpp).
        grad_x += torch.ops.mixdepth_kernels.window_moments_adjoint(grad_stats, x, y)
        return grad_x, grad_sens, grad_disp_var, None, None, None, None, None
