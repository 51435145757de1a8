"""The reflect-padded 3x3 box mean of the SSIM window, as shifted-slice sums with a hand-written adjoint.

Kornia's ``box_blur(x, (3, 3), border_type="reflect")`` gives the same values (to float rounding) through
``avg_pool2d``; for a ``(4, 15, 192, 640)`` tensor on one CPU thread that took 85 ms forward and 98 ms backward,
against 19 ms and 41 ms for two passes of three shifted slices here, and the photometric loss filters such tensors
for every scale, source and component. Autograd through the slices would allocate a zero-filled padded tensor per
slice in the backward pass; the filter is linear, so its backward is its adjoint written out: the same box sum over
the zero-padded gradient, folded back through the reflection. On CPU both run in a fused kernel
(``box_filter_cpu.cpp``: one read and one write per pixel) where the fused kernels are built
(:func:`mixdepth.core.window_variance.fused_kernels_take`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch.autograd.function import once_differentiable

from mixdepth.core.window_variance import fused_kernels_take

__all__ = ["box_mean3", "box_mean3_adjoint"]

_PAD = [1, 1, 1, 1]


def _box_sum_valid(padded: torch.Tensor) -> torch.Tensor:
    """``(N, C, H + 2, W + 2)`` -> ``(N, C, H, W)``: the sum over each 3x3 window that fits (separable)."""
    rows = padded[..., :-2, :] + padded[..., 1:-1, :]
    rows += padded[..., 2:, :]
    out = rows[..., :-2] + rows[..., 1:-1]
    out += rows[..., 2:]
    return out


class _BoxMean3(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x):  # noqa: D102 - see box_mean3
        if fused_kernels_take(x):
            return torch.ops.mixdepth_kernels.box_mean3(x.contiguous())
        return _box_sum_valid(F.pad(x, _PAD, mode="reflect")).div_(9.0)

    @staticmethod
    @once_differentiable
    def backward(ctx, grad):  # noqa: D102
        return box_mean3_adjoint(grad)


def box_mean3_adjoint(grad: torch.Tensor) -> torch.Tensor:
    """The adjoint (the backward pass) of :func:`box_mean3`: the gradient of its input from that of its output.

    Args:
        grad: ``(B, C, H, W)``.

    Returns:
        ``(B, C, H, W)``.
    """
    if not torch.compiler.is_compiling() and fused_kernels_take(grad):
        return torch.ops.mixdepth_kernels.box_mean3_adjoint(grad.contiguous())
    # Adjoint of "valid 3x3 sum over the reflect-padded input": the full 3x3 sum of the gradient (zero padding by 2
    # gives the padded input's size), then the reflection folded back onto the interior.
    grad_padded = _box_sum_valid(F.pad(grad / 9.0, [2, 2, 2, 2]))
    return torch.ops.aten.reflection_pad2d_backward(grad_padded, grad, _PAD)


def box_mean3(x: torch.Tensor) -> torch.Tensor:
    """Mean over each pixel's 3x3 window with reflect padding (the SSIM window of the photometric error).

    Args:
        x: ``(B, C, H, W)`` floating-point tensor, ``H, W >= 2``.

    Returns:
        ``(B, C, H, W)``.
    """
    if not isinstance(x, torch.Tensor) or x.ndim != 4 or not x.is_floating_point():
        raise ValueError(f"x must be a floating-point (B, C, H, W) tensor, got {getattr(x, 'shape', type(x))}")
    if x.shape[-1] < 2 or x.shape[-2] < 2:
        raise ValueError(f"x must be at least 2x2 for the reflect-padded 3x3 window, got {tuple(x.shape)}")
    if torch.compiler.is_compiling():
        # Under torch.compile the plain slices fuse, and the compiler derives the same adjoint.
        return _box_sum_valid(F.pad(x, _PAD, mode="reflect")) / 9.0
    return _BoxMean3.apply(x)
