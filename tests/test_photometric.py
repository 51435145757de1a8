"""Tests for mixdepth.core.photometric: SSIM, the photometric error and its first-order moments.

The error variance of ``error_moments`` is checked against the full Jacobian of the error with respect to every
pixel's disparity, computed by autograd through the plain ``photometric_error`` of a linearised colour.
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch
from torch.autograd.functional import jacobian

from mixdepth.core import photometric
from mixdepth.core.photometric import SSIM_C1, SSIM_C2, error_moments, photometric_error, ssim

pytestmark = pytest.mark.usefixtures("single_thread")


def _numpy_ssim(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """SSIM of ``(C, H, W)`` arrays on an explicit 3x3 box window with reflect padding (textbook, loops)."""
    channels, height, width = x.shape
    xp = np.pad(x, ((0, 0), (1, 1), (1, 1)), mode="reflect")
    yp = np.pad(y, ((0, 0), (1, 1), (1, 1)), mode="reflect")
    out = np.zeros_like(x)
    for c in range(channels):
        for i in range(height):
            for j in range(width):
                a = xp[c, i : i + 3, j : j + 3].ravel()
                b = yp[c, i : i + 3, j : j + 3].ravel()
                ma, mb = a.mean(), b.mean()
                va, vb = a.var(), b.var()  # population variance, as in the box-filter form
                cov = ((a - ma) * (b - mb)).mean()
                out[c, i, j] = ((2 * ma * mb + SSIM_C1) * (2 * cov + SSIM_C2)) / (
                    (ma**2 + mb**2 + SSIM_C1) * (va + vb + SSIM_C2)
                )
    return out


def _random_problem(height: int, width: int, seed: int, batch: int = 1) -> dict[str, torch.Tensor]:
    generator = torch.Generator().manual_seed(seed)

    def rand(*shape: int) -> torch.Tensor:
        return torch.rand(*shape, generator=generator, dtype=torch.float64)

    return {
        "color_mean": 0.1 + 0.8 * rand(batch, 3, height, width),
        "target": 0.1 + 0.8 * rand(batch, 3, height, width),
        "sensitivity": rand(batch, 3, height, width) - 0.5,
        "disp_mean": 0.2 + rand(batch, 1, height, width),
        # Very different variances per pixel so a misplaced neighbour weight changes the result.
        "disp_var": 10 ** (-4 + 3 * rand(batch, 1, height, width)),
    }


def test_ssim_matches_textbook_window():
    generator = torch.Generator().manual_seed(0)
    x = torch.rand(1, 3, 5, 6, generator=generator, dtype=torch.float64)
    y = torch.rand(1, 3, 5, 6, generator=generator, dtype=torch.float64)
    np.testing.assert_allclose(ssim(x, y)[0].numpy(), _numpy_ssim(x[0].numpy(), y[0].numpy()), atol=1e-12)


def test_ssim_of_identical_images_is_one():
    x = torch.rand(2, 3, 4, 5, dtype=torch.float64)
    torch.testing.assert_close(ssim(x, x), torch.ones_like(x))
    torch.testing.assert_close(photometric_error(x, x), torch.zeros(2, 1, 4, 5, dtype=torch.float64))


def test_photometric_error_formula():
    generator = torch.Generator().manual_seed(1)
    x = torch.rand(1, 3, 4, 5, generator=generator, dtype=torch.float64)
    y = torch.rand(1, 3, 4, 5, generator=generator, dtype=torch.float64)
    ssim_np = _numpy_ssim(x[0].numpy(), y[0].numpy())
    expected = (0.85 * np.clip((1 - ssim_np) / 2, 0, 1) + 0.15 * np.abs(x[0].numpy() - y[0].numpy())).mean(0)
    np.testing.assert_allclose(photometric_error(x, y)[0, 0].numpy(), expected, atol=1e-12)
    # Constant images, hand-worked: SSIM = 1 on equal means and zero variances -> E = 0.15 |x - y|.
    a, b = torch.full((1, 3, 3, 3), 0.6, dtype=torch.float64), torch.full((1, 3, 3, 3), 0.6, dtype=torch.float64)
    torch.testing.assert_close(photometric_error(a, b), torch.zeros(1, 1, 3, 3, dtype=torch.float64))
    # Constant but different: SSIM = (2ab + C1)/(a^2 + b^2 + C1) (variance part is C2/C2 = 1).
    b = torch.full((1, 3, 3, 3), 0.2, dtype=torch.float64)
    s = (2 * 0.6 * 0.2 + SSIM_C1) / (0.36 + 0.04 + SSIM_C1)
    expected = 0.85 * (1 - s) / 2 + 0.15 * 0.4
    torch.testing.assert_close(photometric_error(a, b), torch.full((1, 1, 3, 3), expected, dtype=torch.float64))


def test_error_moments_mean_is_error_at_mean_colour():
    problem = _random_problem(5, 6, seed=2)
    for method in ("window", "center"):
        mean, var = error_moments(
            problem["color_mean"], problem["sensitivity"], problem["disp_var"], problem["target"], method=method
        )
        torch.testing.assert_close(mean, photometric_error(problem["color_mean"], problem["target"]))
        assert var.shape == mean.shape == (1, 1, 5, 6)
        assert (var >= 0).all()


def _linearised_error(problem: dict[str, torch.Tensor], ssim_weight: float = 0.85):
    """E as an explicit function of the disparity map, with colour ``C = x + s (d - mu)``."""

    def error(disparity: torch.Tensor) -> torch.Tensor:
        color = problem["color_mean"] + problem["sensitivity"] * (disparity - problem["disp_mean"])
        return photometric_error(color, problem["target"], ssim_weight)

    return error


@pytest.mark.parametrize(("height", "width", "batch"), [(5, 7, 2), (2, 3, 1), (4, 2, 1), (6, 6, 1)])
def test_error_variance_window_equals_full_jacobian(height, width, batch):
    problem = _random_problem(height, width, seed=3 + height, batch=batch)
    # dE/dd at d = mu: (B, 1, H, W, B, 1, H, W), includes every border pixel with its reflect-padded window.
    J = jacobian(_linearised_error(problem), problem["disp_mean"])
    J = J.reshape(batch * height * width, batch * height * width)
    sigma2 = problem["disp_var"].reshape(-1)
    expected = (J.square() * sigma2[None, :]).sum(1).reshape(batch, 1, height, width)
    _, var = error_moments(
        problem["color_mean"], problem["sensitivity"], problem["disp_var"], problem["target"], method="window"
    )
    torch.testing.assert_close(var, expected, atol=1e-10, rtol=1e-10)
    # Guard: the Jacobian really couples neighbours (otherwise the test would not test the window).
    off_diagonal = J - torch.diag(torch.diag(J))
    assert off_diagonal.abs().max() > 1e-3


def test_error_variance_window_with_other_ssim_weight():
    problem = _random_problem(4, 5, seed=9)
    J = jacobian(_linearised_error(problem, ssim_weight=0.5), problem["disp_mean"]).reshape(20, 20)
    expected = (J.square() * problem["disp_var"].reshape(1, -1)).sum(1).reshape(1, 1, 4, 5)
    _, var = error_moments(
        problem["color_mean"], problem["sensitivity"], problem["disp_var"], problem["target"], ssim_weight=0.5
    )
    torch.testing.assert_close(var, expected, atol=1e-10, rtol=1e-10)


def test_error_variance_center_is_released_code_formula():
    # "center": sigma_E = |dE_ssim_i/dd_i| sigma_i + 0.15 * mean_c |s_c| sigma_i (standard deviations added), where
    # dE_ssim_i/dd_i is the diagonal of the SSIM part's Jacobian.
    problem = _random_problem(4, 5, seed=10)

    def ssim_part(disparity: torch.Tensor) -> torch.Tensor:
        color = problem["color_mean"] + problem["sensitivity"] * (disparity - problem["disp_mean"])
        return (0.85 * (1 - ssim(color, problem["target"])) / 2).mean(1, keepdim=True)

    J = jacobian(ssim_part, problem["disp_mean"]).reshape(20, 20)
    sigma = problem["disp_var"].sqrt().reshape(-1)
    l1_std = 0.15 * problem["sensitivity"].abs().mean(1).reshape(-1)
    expected = ((torch.diag(J).abs() + l1_std) * sigma).square().reshape(1, 1, 4, 5)
    _, var = error_moments(
        problem["color_mean"], problem["sensitivity"], problem["disp_var"], problem["target"], method="center"
    )
    torch.testing.assert_close(var, expected, atol=1e-12, rtol=1e-9)


def test_error_variance_zero_and_tiny_disparity_variance():
    problem = _random_problem(4, 5, seed=11)
    for scale in (0.0, 1e-30):
        disp_var = torch.full_like(problem["disp_var"], scale)
        for method in ("window", "center"):
            mean, var = error_moments(
                problem["color_mean"], problem["sensitivity"], disp_var, problem["target"], method=method
            )
            assert torch.isfinite(mean).all() and torch.isfinite(var).all()
            assert var.abs().max() <= 1e-20


def test_error_variance_ignores_zero_sensitivity_pixels():
    # Invalid warps have zero sensitivity: their disparity variance must not leak into any neighbour.
    problem = _random_problem(5, 5, seed=12)
    sensitivity = problem["sensitivity"].clone()
    sensitivity[..., 2, 2] = 0.0
    disp_var = problem["disp_var"].clone()
    base = error_moments(problem["color_mean"], sensitivity, disp_var, problem["target"])[1]
    disp_var[..., 2, 2] = 1e6
    changed = error_moments(problem["color_mean"], sensitivity, disp_var, problem["target"])[1]
    torch.testing.assert_close(changed, base)


def test_error_moments_gradcheck():
    problem = _random_problem(4, 5, seed=13)
    inputs = tuple(problem[k].clone().requires_grad_() for k in ("color_mean", "sensitivity", "disp_var"))
    target = problem["target"]
    for method in ("window", "center"):

        def function(color_mean, sensitivity, disp_var, method=method):
            return error_moments(color_mean, sensitivity, disp_var, target, method=method)

        assert torch.autograd.gradcheck(function, inputs, eps=1e-6, atol=1e-6, rtol=1e-5)


def test_error_moments_float32_close_to_float64():
    problem = _random_problem(6, 7, seed=14)
    args = [problem[k] for k in ("color_mean", "sensitivity", "disp_var", "target")]
    mean64, var64 = error_moments(*args)
    mean32, var32 = error_moments(*[a.float() for a in args])
    assert mean32.dtype == torch.float32
    torch.testing.assert_close(mean32.double(), mean64, atol=1e-5, rtol=1e-4)
    torch.testing.assert_close(var32.double(), var64, atol=1e-7, rtol=1e-3)


def test_error_moments_rejects_bad_inputs():
    problem = _random_problem(4, 5, seed=15)
    color, sens, var, target = (problem[k] for k in ("color_mean", "sensitivity", "disp_var", "target"))
    with pytest.raises(ValueError, match="sensitivity"):
        error_moments(color, sens[:, :2], var, target)
    with pytest.raises(ValueError, match="disp_var"):
        error_moments(color, sens, var.expand(1, 3, 4, 5), target)
    with pytest.raises(ValueError, match="disp_var"):
        error_moments(color, sens, var[..., :-1], target)
    with pytest.raises(ValueError, match="method"):
        error_moments(color, sens, var, target, method="full")
    # The message should name the argument that is wrong.
    with pytest.raises(ValueError, match="color_mean|target"):
        error_moments(color, sens, var, target[..., :-1])
    with pytest.raises(ValueError, match="color_mean|target"):
        error_moments(color[0], sens[0], var[0], target[0])


needs_compiler = pytest.mark.skipif(
    shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler to build the fused kernels"
)


@needs_compiler
@pytest.mark.parametrize(
    ("batch", "channels", "height", "width", "ssim_weight"), [(2, 3, 6, 7, 0.85), (1, 1, 2, 2, 0.5)]
)
def test_fused_error_moments_equal_the_eager_chain_with_their_gradients(
    monkeypatch, batch, channels, height, width, ssim_weight
):
    problem = _random_problem(height, width, seed=21, batch=batch)
    problem = {k: v[:, :channels] if v.shape[1] == 3 else v for k, v in problem.items()}
    # The left columns warp exactly onto the target: SSIM is 1 there, the SSIM term sits on its clamp's edge.
    problem["color_mean"][..., :1] = problem["target"][..., :1]
    generator = torch.Generator().manual_seed(22)
    upstream = [torch.randn(batch, 1, height, width, generator=generator, dtype=torch.float64) for _ in range(2)]

    def moments_and_gradients():
        leaves = [problem[k].clone().requires_grad_() for k in ("color_mean", "sensitivity", "disp_var")]
        mean, var = photometric.error_moments(*leaves, problem["target"], ssim_weight=ssim_weight)
        grads = torch.autograd.grad((mean * upstream[0]).sum() + (var * upstream[1]).sum(), leaves)
        return mean, var, *grads

    calls = []
    fused_apply = photometric._FusedErrorMoments.apply
    monkeypatch.setattr(photometric._FusedErrorMoments, "apply", lambda *a: calls.append(1) or fused_apply(*a))
    fused = moments_and_gradients()
    assert calls == [1], "the CPU float64 call did not take the fused kernels"
    monkeypatch.setattr(photometric, "_fused_moments_apply", lambda *args: False)
    eager = moments_and_gradients()
    for name, got, want in zip(
        ("mean", "var", "d/d colour", "d/d sensitivity", "d/d disp_var"), fused, eager, strict=True
    ):
        torch.testing.assert_close(got, want, rtol=1e-12, atol=1e-14, msg=name)


@needs_compiler
def test_fused_error_moments_leave_a_target_that_needs_its_gradient_to_the_eager_chain(monkeypatch):
    problem = _random_problem(4, 5, seed=23)
    monkeypatch.setattr(photometric._FusedErrorMoments, "apply", lambda *a: pytest.fail("fused with a live target"))
    target = problem["target"].clone().requires_grad_()
    _, var = photometric.error_moments(problem["color_mean"], problem["sensitivity"], problem["disp_var"], target)
    (grad,) = torch.autograd.grad(var.sum(), target)
    assert grad.abs().sum() > 0
