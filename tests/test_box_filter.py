"""Tests for mixdepth.core.box_filter and the shared target statistics of the photometric error."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from kornia.filters import box_blur

from mixdepth.core import box_filter
from mixdepth.core.box_filter import box_mean3, box_mean3_adjoint
from mixdepth.core.photometric import error_moments, photometric_error, target_window_stats
from mixdepth.core.window_variance import fused_kernel_available

pytestmark = pytest.mark.usefixtures("single_thread")


@pytest.mark.parametrize("shape", [(1, 1, 2, 2), (2, 3, 5, 7), (1, 4, 9, 3)])
def test_box_mean3_equals_kornia_reflect_box_blur(shape):
    x = torch.rand(shape, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    expected = box_blur(x, (3, 3), border_type="reflect", separable=False)
    torch.testing.assert_close(box_mean3(x), expected, rtol=0, atol=1e-14)


def test_box_mean3_matches_numpy_reflect_window():
    x = np.random.default_rng(1).random((1, 2, 4, 6))
    padded = np.pad(x, ((0, 0), (0, 0), (1, 1), (1, 1)), mode="reflect")
    expected = np.zeros_like(x)
    for i in range(4):
        for j in range(6):
            expected[..., i, j] = padded[..., i : i + 3, j : j + 3].mean(axis=(-2, -1))
    np.testing.assert_allclose(box_mean3(torch.from_numpy(x)).numpy(), expected, atol=1e-14)


@pytest.mark.parametrize("shape", [(1, 1, 2, 3), (2, 2, 4, 5)])
def test_box_mean3_gradcheck(shape):
    # The backward is the hand-written adjoint; gradcheck compares it with finite differences.
    x = torch.rand(shape, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(box_mean3, (x,))


@pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(1, 1, 2, 2), (2, 3, 2, 5), (1, 2, 3, 3), (2, 2, 7, 2), (1, 3, 9, 17)])
def test_fused_box_kernel_equals_the_eager_form_and_autograd_of_the_padded_slices(shape, dtype, monkeypatch):
    # The CPU kernel (box_filter_cpu.cpp) takes these calls; the reference is autograd through the plain reflect pad
    # and slices, independent of both hand-written adjoints. Sizes 2 and 3 are where the reflection folds onto the
    # same pixels twice.
    assert fused_kernel_available(), "the fused kernels did not build although a compiler is present"
    generator = torch.Generator().manual_seed(sum(shape))
    x = torch.rand(shape, dtype=dtype, generator=generator, requires_grad=True)
    grad = torch.randn(shape, dtype=dtype, generator=generator)
    plain = box_filter._box_sum_valid(F.pad(x, box_filter._PAD, mode="reflect")) / 9.0
    (expected_grad,) = torch.autograd.grad(plain, x, grad)
    calls = []
    monkeypatch.setattr(box_filter, "fused_kernels_take", lambda *t: calls.append(t) or True)
    fused = box_mean3(x.detach())
    # The forward sums in the eager form's order: bit-equal to it.
    assert torch.equal(fused, box_filter._box_sum_valid(F.pad(x.detach(), box_filter._PAD, mode="reflect")) / 9.0)
    tolerance = {"rtol": 1e-6, "atol": 1e-6} if dtype == torch.float32 else {"rtol": 1e-13, "atol": 1e-14}
    torch.testing.assert_close(box_mean3_adjoint(grad), expected_grad, **tolerance)
    assert len(calls) == 2  # both went to the kernel


@pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(1, 1, 2, 2), (2, 3, 3, 5), (1, 2, 7, 2)])
def test_fused_window_moments_equal_the_window_means_of_the_stacked_products(shape, dtype):
    assert fused_kernel_available(), "the fused kernels did not build although a compiler is present"
    generator = torch.Generator().manual_seed(sum(shape))
    x, y = (torch.rand(shape, dtype=dtype, generator=generator) for _ in range(2))
    stacked = box_filter._box_sum_valid(F.pad(torch.cat([x, x * x, x * y], 1), box_filter._PAD, mode="reflect")) / 9
    tolerance = {"rtol": 1e-6, "atol": 1e-7} if dtype == torch.float32 else {"rtol": 1e-14, "atol": 1e-15}
    for fused, expected in zip(torch.ops.mixdepth_kernels.window_moments(x, y), stacked.chunk(3, 1), strict=True):
        assert fused.is_contiguous()
        torch.testing.assert_close(fused, expected, **tolerance)


@pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("shape", [(1, 1, 2, 2), (2, 3, 3, 5), (1, 2, 7, 2), (1, 3, 4, 9)])
def test_fused_window_moments_adjoint_equals_autograd_through_the_stacked_products(shape, dtype):
    # Reference: autograd of the plain padded-slice box mean of (x, x^2, x y) with respect to x, y held constant.
    assert fused_kernel_available(), "the fused kernels did not build although a compiler is present"
    generator = torch.Generator().manual_seed(sum(shape) + 1)
    x, y = (torch.rand(shape, dtype=dtype, generator=generator) for _ in range(2))
    batch, colours, height, width = shape
    grad_stats = torch.randn(batch, 3 * colours, height, width, dtype=dtype, generator=generator)
    leaf = x.clone().requires_grad_()
    stacked = (
        box_filter._box_sum_valid(F.pad(torch.cat([leaf, leaf * leaf, leaf * y], 1), box_filter._PAD, mode="reflect"))
        / 9
    )
    (expected,) = torch.autograd.grad(stacked, leaf, grad_stats)
    tolerance = {"rtol": 1e-5, "atol": 1e-6} if dtype == torch.float32 else {"rtol": 1e-13, "atol": 1e-14}
    torch.testing.assert_close(
        torch.ops.mixdepth_kernels.window_moments_adjoint(grad_stats, x, y), expected, **tolerance
    )


@pytest.mark.parametrize("bad", [torch.rand(3, 4, 4), torch.rand(1, 1, 1, 5), torch.ones(1, 1, 4, 4, dtype=torch.long)])
def test_box_mean3_rejects_bad_input(bad):
    with pytest.raises(ValueError, match="x must"):
        box_mean3(bad)


def test_shared_target_stats_give_the_same_error_and_gradients():
    generator = torch.Generator().manual_seed(3)
    target = torch.rand(2, 3, 6, 8, dtype=torch.float64, generator=generator)
    pred = torch.rand(2, 3, 6, 8, dtype=torch.float64, generator=generator, requires_grad=True)
    sensitivity = torch.randn(2, 3, 6, 8, dtype=torch.float64, generator=generator)
    disp_var = torch.rand(2, 1, 6, 8, dtype=torch.float64, generator=generator)
    stats = target_window_stats(target)
    torch.testing.assert_close(photometric_error(pred, target, target_stats=stats), photometric_error(pred, target))
    shared = error_moments(pred, sensitivity, disp_var, target, target_stats=stats)
    alone = error_moments(pred, sensitivity, disp_var, target)
    for a, b in zip(shared, alone, strict=True):
        torch.testing.assert_close(a, b)
    (grad_shared,) = torch.autograd.grad(shared[0].sum() + shared[1].sum(), pred)
    (grad_alone,) = torch.autograd.grad(alone[0].sum() + alone[1].sum(), pred)
    torch.testing.assert_close(grad_shared, grad_alone)


def test_variance_only_moments_equal_the_detached_computation():
    generator = torch.Generator().manual_seed(4)
    target = torch.rand(1, 3, 5, 6, dtype=torch.float64, generator=generator)
    pred = torch.rand(1, 3, 5, 6, dtype=torch.float64, generator=generator, requires_grad=True)
    sensitivity = torch.randn(1, 3, 5, 6, dtype=torch.float64, generator=generator, requires_grad=True)
    disp_var = torch.rand(1, 1, 5, 6, dtype=torch.float64, generator=generator, requires_grad=True)
    mean, var = error_moments(pred, sensitivity, disp_var, target, variance_only=True)
    _, var_detached = error_moments(pred.detach(), sensitivity.detach(), disp_var, target)
    torch.testing.assert_close(mean, photometric_error(pred, target))
    torch.testing.assert_close(var, var_detached)
    grads = torch.autograd.grad(var.sum(), (pred, sensitivity, disp_var), allow_unused=True)
    assert grads[0] is None and grads[1] is None
    assert grads[2].abs().sum() > 0


def test_target_stats_of_the_wrong_shape_are_refused():
    target = torch.rand(1, 3, 4, 4)
    with pytest.raises(ValueError, match="target_stats"):
        photometric_error(torch.rand(1, 3, 4, 4), target, target_stats=target_window_stats(torch.rand(2, 3, 4, 4)))
