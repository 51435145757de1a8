"""Propagation of the disparity variance through reprojection and bilinear colour sampling (paper eqs. 2-6).

For one mixture component ``D ~ N(mu, sigma^2)`` the warped colour is ``s(D) = C(f_reproj(D))``. The delta method
gives ``mean = s(mu)`` and ``var = s'(mu)^2 sigma^2`` with ``s'(mu) = grad C . f'_reproj(mu)`` (paper eq. 4).

``f'_reproj`` is analytic (:func:`mixdepth.core.geometry.pixel_derivative_wrt_disparity`). ``grad C`` is the *exact*
derivative of bilinear interpolation (paper eq. 3): inside a cell with corners ``C00, C01, C10, C11`` and
fractional position ``(fx, fy)``,

    dC/dx = (1 - fy) (C01 - C00) + fy (C11 - C10),      dC/dy = (1 - fx) (C10 - C00) + fx (C11 - C01).

i.e. ``dC/dx = D_x + fy D_xy`` and ``dC/dy = D_y + fx D_xy`` with the cell's corner differences ``D_x = C01 - C00``,
``D_y = C10 - C00`` and ``D_xy = C11 - C10 - C01 + C00``. The three are gathered once at the cell and combined with
the fractional position, so every operation is an ordinary differentiable tensor op and autograd carries gradients
to the disparity mean, the disparity variance, the pose and the source image. (PyTorch has no forward-mode rule for
``grid_sample``, so ``torch.func.jvp`` cannot produce ``s'`` for us.)
"""

from __future__ import annotations

import torch
from kornia.geometry.transform import remap
from torch.autograd.function import once_differentiable

from mixdepth.core.geometry import (
    MIN_HOMOGENEOUS_DEPTH,
    check_intrinsics,
    check_transform,
    pixel_derivative_wrt_disparity,
    project_disparity,
    reprojection_terms,
)
from mixdepth.core.window_variance import fused_kernels_take

__all__ = [
    "bilinear_sample",
    "bilinear_sample_with_gradient",
    "warp",
    "warp_with_sensitivity",
    "warp_with_variance",
    "ColorPropagation",
]


def _check_image(image: torch.Tensor, name: str) -> None:
    if not isinstance(image, torch.Tensor) or image.ndim != 4:
        raise ValueError(f"{name} must be a (B, C, H, W) tensor, got {getattr(image, 'shape', type(image))}")
    if not image.is_floating_point():
        raise ValueError(f"{name} must be floating point, got dtype {image.dtype}")


def _check_map(x: torch.Tensor, name: str, like: torch.Tensor, copies: int = 1) -> None:
    batch, _, height, width = like.shape
    batch *= copies
    if not isinstance(x, torch.Tensor) or x.shape != (batch, 1, height, width):
        raise ValueError(f"{name} must have shape {(batch, 1, height, width)}, got {getattr(x, 'shape', type(x))}")


def bilinear_sample(image: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
    """Sample ``image`` at continuous pixel positions with bilinear interpolation (zeros outside).

    Args:
        image: ``(B, C, H_s, W_s)`` image to sample.
        uv: ``(B, 2, H, W)`` positions in pixels of ``image`` (pixel centres at integers).

    Returns:
        ``(B, C, H, W)`` sampled values.
    """
    height, width = image.shape[-2:]
    u, v = _normalised(uv[:, 0], width), _normalised(uv[:, 1], height)
    return remap(image, u, v, mode="bilinear", padding_mode="zeros", align_corners=True, normalized_coordinates=True)


def _normalised(coordinate: torch.Tensor, size: int) -> torch.Tensor:
    """Pixel coordinates (``align_corners=True``) in ``[-1, 1]``, as Kornia's ``normalize_pixel_coordinates`` gives
    them (the same float ops, so the same bits), but on one contiguous plane per axis: Kornia scales the stacked
    ``(B, H, W, 2)`` grid by a broadcast pair, which took about 0.2 s of the batch-8 mixture loss's forward and
    backward on CPU."""
    if size == 1:
        return coordinate
    one = torch.ones((), dtype=coordinate.dtype, device=coordinate.device)
    factor = 2.0 / (torch.scalar_tensor(size, dtype=coordinate.dtype, device=coordinate.device) - 1.0)
    return coordinate * factor - one


def bilinear_sample_with_gradient(
    image: torch.Tensor, uv: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Bilinear sample and its exact spatial derivative at ``uv``.

    Args:
        image: ``(B, C, H_s, W_s)`` image, ``H_s, W_s >= 2``.
        uv: ``(B, 2, H, W)`` positions in pixels of ``image``.

    Returns:
        ``(value, d value / du, d value / dv)``, each ``(B, C, H, W)``. At exact integer positions the one-sided
        (right/lower cell) derivative is returned; on the last column/row the last cell's derivative.
    """
    batch, channels, height, width = image.shape
    if height < 2 or width < 2:
        raise ValueError(f"image must be at least 2x2 to have a bilinear derivative, got {height}x{width}")
    value = bilinear_sample(image, uv)
    # The derivative sees the image with border padding: positions clamp to the image (zero gradient outside), and
    # the cell index to the last cell. floor() has zero derivative, so the index carries no gradient: exactly the
    # bilinear derivative, dC/du = D_u + fy D_uv and dC/dv = D_v + fx D_uv, from each cell's corner differences.
    u, v = uv[:, 0:1].clamp(0, width - 1), uv[:, 1:2].clamp(0, height - 1)
    u_cell = u.detach().floor().clamp(max=width - 2)
    v_cell = v.detach().floor().clamp(max=height - 2)
    top_left = image[..., :-1, :-1]
    diff_u = image[..., :-1, 1:] - top_left  # C01 - C00, (B, C, H_s - 1, W_s - 1)
    diff_v = image[..., 1:, :-1] - top_left  # C10 - C00
    twist = image[..., 1:, 1:] - image[..., 1:, :-1] - diff_u  # C11 - C10 - C01 + C00
    # One gather of the three differences at the cell instead of two more bilinear samplings (and their backward).
    cells = torch.cat([diff_u, diff_v, twist], dim=1).flatten(2)
    index = (v_cell.to(torch.int64) * (width - 1) + u_cell.to(torch.int64)).flatten(1)
    gathered = cells.gather(2, index.unsqueeze(1).expand(-1, cells.shape[1], -1))
    d_cell_u, d_cell_v, d_twist = gathered.view(batch, 3 * channels, *uv.shape[-2:]).chunk(3, dim=1)
    return value, d_cell_u + (v - v_cell) * d_twist, d_cell_v + (u - u_cell) * d_twist


# A sample on the border pixel's centre is inside; the float64 reprojection's rounding (about 1e-15 px, seen to flip
# with the installed packages) must not decide that, so the bounds are widened by a millionth of a pixel. Wider
# (1e-3 px) lets a fitted pixel hover just outside the image on border padding (tests/test_claim_toy.py then fails).
_BORDER_TOLERANCE_PX = 1e-6


def _inside(uv: torch.Tensor, q: torch.Tensor, height: int, width: int) -> torch.Tensor:
    u, v = uv[:, 0:1], uv[:, 1:2]
    tol = _BORDER_TOLERANCE_PX
    in_front = q[:, 2:3] > MIN_HOMOGENEOUS_DEPTH
    return in_front & (u >= -tol) & (u <= width - 1 + tol) & (v >= -tol) & (v <= height - 1 + tol)


def _reproject(
    source: torch.Tensor, disp_mean: torch.Tensor, K: torch.Tensor, T_src_from_tgt: torch.Tensor, copies: int = 1
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    _check_image(source, "source")
    if isinstance(copies, bool) or not isinstance(copies, int) or copies < 1:
        raise ValueError(f"copies must be a positive int, got {copies!r}")
    _check_map(disp_mean, "disp_mean", source, copies)
    batch, _, height, width = source.shape
    check_intrinsics(K, batch)
    check_transform(T_src_from_tgt, batch)
    if copies > 1:
        K, T_src_from_tgt = K.repeat(copies, 1, 1), T_src_from_tgt.repeat(copies, 1, 1)
    # The sampling grid stays in float32 (or float64) even under autocast: half precision is off by pixels.
    with torch.autocast(device_type=source.device.type, enabled=False):
        work = torch.promote_types(disp_mean.dtype, torch.float32)
        r, t_prime = reprojection_terms(K.to(work), K.to(work), T_src_from_tgt.to(work), height, width)
        uv, q = project_disparity(disp_mean.to(work), r, t_prime)
    valid = _inside(uv, q, height, width)
    return uv, q, t_prime, valid


def warp(
    source: torch.Tensor, disp: torch.Tensor, K: torch.Tensor, T_src_from_tgt: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Synthesise the target view from ``source`` given a single disparity map (no variance).

    Args:
        source: ``(B, C, H, W)`` source image.
        disp: ``(B, 1, H, W)`` target disparity.
        K: ``(B, 3, 3)`` intrinsics (shared by both views).
        T_src_from_tgt: ``(B, 4, 4)``.

    Returns:
        ``(B, C, H, W)`` warped colour and ``(B, 1, H, W)`` bool validity (in front of the source camera and
        inside the source image).
    """
    uv, _, _, valid = _reproject(source, disp, K, T_src_from_tgt)
    return bilinear_sample(source, uv.to(source.dtype)), valid


def warp_with_sensitivity(
    source: torch.Tensor, disp_mean: torch.Tensor, K: torch.Tensor, T_src_from_tgt: torch.Tensor, copies: int = 1
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Warped colour and its derivative with respect to the disparity (paper eq. 4, ``s'(mu)``).

    Args:
        source: ``(B, C, H, W)`` source image.
        disp_mean: ``(copies B, 1, H, W)`` target disparity (the component mean): ``copies`` consecutive batches
            that each warp ``source`` with ``K`` and ``T_src_from_tgt`` (the mixture's two components: 2). The
            fused CPU kernel reads the source for every copy; elsewhere it is repeated.
        K: ``(B, 3, 3)`` intrinsics.
        T_src_from_tgt: ``(B, 4, 4)``.
        copies: how many batches ``disp_mean`` holds.

    Returns:
        ``color_mean`` ``(copies B, C, H, W)``, ``sensitivity`` ``(copies B, C, H, W)`` = ``dC/dd`` per channel
        (zero where invalid) and ``valid`` ``(copies B, 1, H, W)`` bool.
    """
    uv, q, t_prime, valid = _reproject(source, disp_mean, K, T_src_from_tgt, copies)
    duv_dd = pixel_derivative_wrt_disparity(q, t_prime).to(source.dtype)
    uv = uv.to(source.dtype)
    if _fused_warp_takes(source, uv, duv_dd):
        color, sensitivity = _FusedWarp.apply(source, uv, duv_dd, valid)
        return color, sensitivity, valid
    if copies > 1:
        source = source.repeat(copies, 1, 1, 1)
    color, dc_du, dc_dv = bilinear_sample_with_gradient(source, uv)
    sensitivity = dc_du * duv_dd[:, 0:1] + dc_dv * duv_dd[:, 1:2]
    sensitivity = torch.where(valid, sensitivity, torch.zeros_like(sensitivity))
    return color, sensitivity, valid


def _fused_warp_takes(source: torch.Tensor, uv: torch.Tensor, duv_dd: torch.Tensor) -> bool:
    """Whether :class:`_FusedWarp` can take the call: eager (a compiled graph traces the plain chain), the fused
    kernels able to take the tensors, and the source image constant (the kernel gives it no gradient)."""
    if torch.compiler.is_compiling() or source.requires_grad:
        return False
    return fused_kernels_take(source, uv, duv_dd)


class _FusedWarp(torch.autograd.Function):
    """The colour of :func:`bilinear_sample` and ``dC/du ju + dC/dv jv`` of :func:`bilinear_sample_with_gradient`
    (zero where invalid) in one fused CPU pass (``warp_sensitivity_cpu.cpp``): each pixel reads its cell's four
    corners once, instead of a grid sample plus the eager stack-and-gather of three difference maps of the whole
    image. Gradients reach ``uv`` and ``duv_dd``, as through the eager chain. The source may hold a divisor of the
    positions' batch: position batch ``b`` samples source ``b % B_s``."""

    @staticmethod
    def forward(ctx, source, uv, duv_dd, valid):  # noqa: D102
        inputs = [t.contiguous() for t in (source, uv, duv_dd, valid)]
        ctx.save_for_backward(*inputs)
        return torch.ops.mixdepth_kernels.warp_colour_sensitivity(*inputs)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad_color, grad_sensitivity):  # noqa: D102 - an unused output's gradient arrives as zeros
        grad_uv, grad_duv_dd = torch.ops.mixdepth_kernels.warp_colour_sensitivity_backward(
            grad_color, grad_sensitivity, *ctx.saved_tensors
        )
        return None, grad_uv, grad_duv_dd, None


def warp_with_variance(
    source: torch.Tensor,
    disp_mean: torch.Tensor,
    disp_var: torch.Tensor,
    K: torch.Tensor,
    T_src_from_tgt: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """First-order colour distribution of the target view synthesised from ``source`` (paper eqs. 5-6).

    Args:
        source: ``(B, C, H, W)`` source image.
        disp_mean: ``(B, 1, H, W)`` disparity mean ``mu`` of the target pixels.
        disp_var: ``(B, 1, H, W)`` disparity variance ``sigma^2`` (``>= 0``).
        K: ``(B, 3, 3)`` intrinsics in pixels of this resolution, pixel centres at integer coordinates.
        T_src_from_tgt: ``(B, 4, 4)`` maps target-camera points to source-camera points.

    Returns:
        ``color_mean`` ``(B, C, H, W)`` = ``C(f_reproj(mu))``, ``color_var`` ``(B, C, H, W)`` =
        ``(grad C . f'_reproj(mu))^2 sigma^2`` (zero where invalid) and ``valid`` ``(B, 1, H, W)`` bool.
    """
    _check_image(source, "source")
    _check_map(disp_var, "disp_var", source)
    color, sensitivity, valid = warp_with_sensitivity(source, disp_mean, K, T_src_from_tgt)
    return color, sensitivity.square() * disp_var.to(color.dtype), valid


class ColorPropagation(torch.nn.Module):
    """Module form of :func:`warp_with_variance` for use inside ``nn.Sequential``-style pipelines.

    Stateless: exists so the propagation can be swapped (e.g. for a constant colour variance) by configuration.
    """

    def forward(
        self,
        source: torch.Tensor,
        disp_mean: torch.Tensor,
        disp_var: torch.Tensor,
        K: torch.Tensor,
        T_src_from_tgt: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        return warp_with_variance(source, disp_mean, disp_var, K, T_src_from_tgt)
