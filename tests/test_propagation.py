"""Tests for mixdepth.core.propagation: bilinear derivative, warping, and the first-order colour/error distribution.

The Monte Carlo tests sample disparities and push every sample through the plain (variance-free) warp and
photometric error, so they check :func:`warp_with_variance` and :func:`error_moments` against brute force rather
than against their own formulas.
"""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from mixdepth.core import propagation
from mixdepth.core.geometry import pose_vec_to_matrix, project_disparity, reprojection_terms
from mixdepth.core.photometric import error_moments, photometric_error
from mixdepth.core.propagation import (
    _FusedWarp,
    bilinear_sample,
    bilinear_sample_with_gradient,
    warp,
    warp_with_sensitivity,
    warp_with_variance,
)
from mixdepth.core.window_variance import fused_kernel_available

MC_HEIGHT, MC_WIDTH = 24, 32
MC_SAMPLES, MC_BATCH = 3000, 500
# Disparity std chosen so the reprojected position moves by ~0.03 px: small enough that the piecewise-linear
# bilinear interpolant and the projection are linear for almost every sample (first order holds), large enough
# that the variances are far above float64 round-off.
MC_POSITION_STD_PX = 0.03


pytestmark = pytest.mark.usefixtures("single_thread")


def _smooth_image(height: int, width: int, seed: int) -> torch.Tensor:
    """``(1, 3, H, W)`` float64 sum of low-frequency oriented sinusoids (periods 14-28 px), values in ~[0.1, 0.9].

    Low frequencies keep the slope change between neighbouring bilinear cells small, so the colour is locally
    near-linear in the position.
    """
    generator = torch.Generator().manual_seed(seed)
    v, u = torch.meshgrid(
        torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
    )
    channels = []
    for _ in range(3):
        image = torch.full((height, width), 0.5, dtype=torch.float64)
        for _ in range(3):
            period, theta, phase = torch.rand(3, generator=generator, dtype=torch.float64).tolist()
            period, theta, phase = 14 + 14 * period, 2 * math.pi * theta, 2 * math.pi * phase
            direction = u * math.cos(theta) + v * math.sin(theta)
            image = image + 0.12 * torch.sin(2 * math.pi / period * direction + phase)
        channels.append(image)
    return torch.stack(channels)[None]


def _intrinsics(height: int, width: int, batch: int = 1) -> torch.Tensor:
    K = torch.tensor(
        [[0.9 * width, 0.0, width / 2 - 0.7], [0.0, 0.85 * width, height / 2 - 0.4], [0.0, 0.0, 1.0]],
        dtype=torch.float64,
    )
    return K.expand(batch, 3, 3).clone()


def _pose(axisangle: list[float], translation: list[float]) -> torch.Tensor:
    return pose_vec_to_matrix(
        torch.tensor([axisangle], dtype=torch.float64), torch.tensor([translation], dtype=torch.float64)
    )


def _numpy_bilinear(image: np.ndarray, u: float, v: float) -> np.ndarray:
    """Textbook bilinear interpolation of a ``(C, H, W)`` array at an interior point."""
    u0, v0 = int(np.floor(u)), int(np.floor(v))
    fu, fv = u - u0, v - v0
    top = (1 - fu) * image[:, v0, u0] + fu * image[:, v0, u0 + 1]
    bottom = (1 - fu) * image[:, v0 + 1, u0] + fu * image[:, v0 + 1, u0 + 1]
    return (1 - fv) * top + fv * bottom


def _random_positions(height: int, width: int, count: int, seed: int) -> torch.Tensor:
    """``(1, 2, 1, count)`` interior positions at least 0.05 px from any integer coordinate."""
    generator = torch.Generator().manual_seed(seed)
    cells = torch.stack(
        [
            torch.randint(0, width - 1, (count,), generator=generator),
            torch.randint(0, height - 1, (count,), generator=generator),
        ]
    ).to(torch.float64)
    fractions = 0.05 + 0.9 * torch.rand(2, count, generator=generator, dtype=torch.float64)
    return (cells + fractions).view(1, 2, 1, count)


# --------------------------------------------------------------------------------------------------------------
# Bilinear sampling and its derivative


def test_bilinear_sample_matches_textbook_formula():
    image = torch.rand(1, 3, 5, 7, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    uv = _random_positions(5, 7, 20, seed=1)
    sampled = bilinear_sample(image, uv)
    for k in range(uv.shape[-1]):
        u, v = uv[0, 0, 0, k].item(), uv[0, 1, 0, k].item()
        expected = _numpy_bilinear(image[0].numpy(), u, v)
        np.testing.assert_allclose(sampled[0, :, 0, k].numpy(), expected, atol=1e-12)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize(("height", "width"), [(2, 2), (7, 5), (48, 160)])
def test_bilinear_sample_gives_kornias_remap_bits_and_gradients(dtype, height, width):
    # bilinear_sample normalises the two coordinate planes itself instead of letting Kornia scale the stacked grid;
    # the float ops are the same, so values and gradients must be bit-equal to remap on pixel coordinates.
    from kornia.geometry.transform import remap

    generator = torch.Generator().manual_seed(height * width)
    image = torch.rand(2, 3, height, width, generator=generator, dtype=dtype)
    u = torch.rand(2, height, width, generator=generator, dtype=dtype) * (width + 2) - 1
    v = torch.rand(2, height, width, generator=generator, dtype=dtype) * (height + 2) - 1
    uv = torch.stack([u, v], 1).requires_grad_()
    ours = bilinear_sample(image, uv)
    (ours_grad,) = torch.autograd.grad(ours.sum(), uv)
    kornia = remap(image, uv[:, 0], uv[:, 1], mode="bilinear", padding_mode="zeros", align_corners=True)
    (kornia_grad,) = torch.autograd.grad(kornia.sum(), uv)
    assert torch.equal(ours, kornia) and torch.equal(ours_grad, kornia_grad)


def test_bilinear_sample_at_integer_positions_returns_pixels_and_zeros_outside():
    image = torch.rand(1, 2, 4, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    uv = torch.tensor([[[[0.0, 4.0, 2.0, -1.5, 6.0]], [[0.0, 3.0, 1.0, 1.0, 1.0]]]], dtype=torch.float64)
    sampled = bilinear_sample(image, uv)
    torch.testing.assert_close(sampled[0, :, 0, 0], image[0, :, 0, 0])
    torch.testing.assert_close(sampled[0, :, 0, 1], image[0, :, 3, 4])
    torch.testing.assert_close(sampled[0, :, 0, 2], image[0, :, 1, 2])
    torch.testing.assert_close(sampled[0, :, 0, 3:], torch.zeros(2, 2, dtype=torch.float64))


def test_bilinear_gradient_matches_central_differences():
    image = torch.rand(2, 3, 6, 9, dtype=torch.float64, generator=torch.Generator().manual_seed(3))
    uv = _random_positions(6, 9, 40, seed=4).expand(2, -1, -1, -1).contiguous()
    value, d_du, d_dv = bilinear_sample_with_gradient(image, uv)
    torch.testing.assert_close(value, bilinear_sample(image, uv))
    step = 1e-6
    offset_u = torch.tensor([step, 0.0], dtype=torch.float64).view(1, 2, 1, 1)
    offset_v = torch.tensor([0.0, step], dtype=torch.float64).view(1, 2, 1, 1)
    numeric_u = (bilinear_sample(image, uv + offset_u) - bilinear_sample(image, uv - offset_u)) / (2 * step)
    numeric_v = (bilinear_sample(image, uv + offset_v) - bilinear_sample(image, uv - offset_v)) / (2 * step)
    torch.testing.assert_close(d_du, numeric_u, atol=1e-7, rtol=1e-7)
    torch.testing.assert_close(d_dv, numeric_v, atol=1e-7, rtol=1e-7)


def test_bilinear_gradient_hand_worked_cell():
    # One cell with corners C00=1, C01=3 (right), C10=2 (below), C11=7; at (fx, fy) = (0.25, 0.5):
    # dC/dx = (1 - fy)(C01 - C00) + fy (C11 - C10) = 0.5*2 + 0.5*5 = 3.5
    # dC/dy = (1 - fx)(C10 - C00) + fx (C11 - C01) = 0.75*1 + 0.25*4 = 1.75
    image = torch.tensor([[[[1.0, 3.0], [2.0, 7.0]]]], dtype=torch.float64)
    uv = torch.tensor([0.25, 0.5], dtype=torch.float64).view(1, 2, 1, 1)
    value, d_du, d_dv = bilinear_sample_with_gradient(image, uv)
    expected_value = 0.5 * (0.75 * 1 + 0.25 * 3) + 0.5 * (0.75 * 2 + 0.25 * 7)
    torch.testing.assert_close(value.flatten(), torch.tensor([expected_value], dtype=torch.float64))
    torch.testing.assert_close(d_du.flatten(), torch.tensor([3.5], dtype=torch.float64))
    torch.testing.assert_close(d_dv.flatten(), torch.tensor([1.75], dtype=torch.float64))


def test_bilinear_gradient_at_integer_positions_is_one_sided():
    # Documented convention: right/lower cell at exact integers, the last cell on the last column/row.
    image = torch.rand(1, 1, 4, 5, dtype=torch.float64, generator=torch.Generator().manual_seed(5))
    uv = torch.tensor([[[[2.0, 4.0]], [[1.0, 3.0]]]], dtype=torch.float64)
    _, d_du, d_dv = bilinear_sample_with_gradient(image, uv)
    img = image[0, 0]
    torch.testing.assert_close(d_du[0, 0, 0], torch.stack([img[1, 3] - img[1, 2], img[3, 4] - img[3, 3]]))
    torch.testing.assert_close(d_dv[0, 0, 0], torch.stack([img[2, 2] - img[1, 2], img[3, 4] - img[2, 4]]))


def test_bilinear_gradient_rejects_tiny_image():
    with pytest.raises(ValueError, match="2x2"):
        bilinear_sample_with_gradient(torch.ones(1, 1, 1, 5), torch.zeros(1, 2, 1, 1))


# --------------------------------------------------------------------------------------------------------------
# Warping: hand-worked cases


def _stereo(baseline: float) -> torch.Tensor:
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 0, 3] = -baseline
    return T


def test_warp_identity_pose_returns_source():
    source = _smooth_image(6, 8, seed=6)
    disparity = torch.rand(1, 1, 6, 8, dtype=torch.float64) + 0.1
    warped, valid = warp(source, disparity, _intrinsics(6, 8), torch.eye(4, dtype=torch.float64)[None])
    torch.testing.assert_close(warped, source, atol=1e-12, rtol=0)
    assert valid.all()


def test_warp_stereo_integer_shift():
    height, width = 5, 9
    source = torch.rand(1, 3, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    K = _intrinsics(height, width)
    fx = K[0, 0, 0].item()
    baseline = 0.5
    disparity = torch.full((1, 1, height, width), 2.0 / (fx * baseline), dtype=torch.float64)  # 2 px shift
    warped, valid = warp(source, disparity, K, _stereo(baseline))
    torch.testing.assert_close(warped[..., 2:], source[..., :-2], atol=1e-10, rtol=0)
    assert not valid[..., :2].any() and valid[..., 2:].all()


@pytest.mark.parametrize(("shift_px", "column_two_valid"), [(2.0 + 1e-7, True), (2.0 - 1e-7, True), (2.01, False)])
def test_a_sample_on_the_border_is_inside_whatever_the_rounding(shift_px, column_two_valid):
    # Column 2 shifted by 2 px lands on the border pixel's centre (u = 0): rounding either way keeps it inside, a
    # hundredth of a pixel beyond does not.
    height, width = 5, 9
    source = torch.rand(1, 3, height, width, dtype=torch.float64)
    K = _intrinsics(height, width)
    baseline = 0.5
    disparity = torch.full((1, 1, height, width), shift_px / (K[0, 0, 0].item() * baseline), dtype=torch.float64)
    _, valid = warp(source, disparity, K, _stereo(baseline))
    assert bool(valid[..., 2].all()) is column_two_valid
    assert valid[..., 3:].all() and not valid[..., :2].any()


def test_warp_with_variance_linear_ramp_by_hand():
    # Source = a*u + b*v + c is reproduced exactly by bilinear interpolation, so dC/du = a; under a stereo
    # translation du/dd = -fx*baseline, hence var = (a fx baseline sigma)^2 and the mean is the ramp at u - shift.
    height, width = 5, 8
    v, u = torch.meshgrid(
        torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64), indexing="ij"
    )
    slopes = torch.tensor([0.05, -0.03, 0.08], dtype=torch.float64).view(3, 1, 1)
    source = (0.2 + slopes * u + 0.02 * v)[None]
    K = _intrinsics(height, width)
    fx, baseline = K[0, 0, 0].item(), 0.2
    disparity = 0.1 + 0.2 * torch.rand(1, 1, height, width, dtype=torch.float64)
    disp_var = 1e-4 * torch.rand(1, 1, height, width, dtype=torch.float64)
    mean, var, valid = warp_with_variance(source, disparity, disp_var, K, _stereo(baseline))
    shifted_u = u - fx * baseline * disparity[0, 0]
    expected_mean = 0.2 + slopes * shifted_u + 0.02 * v
    expected_var = (slopes * fx * baseline) ** 2 * disp_var[0]
    mask = valid[0].expand(3, -1, -1)
    assert mask.sum() > 20
    torch.testing.assert_close(mean[0][mask], expected_mean[mask], atol=1e-12, rtol=0)
    torch.testing.assert_close(var[0][mask], expected_var[mask], atol=1e-14, rtol=1e-10)
    torch.testing.assert_close(var[0][~mask], torch.zeros_like(var[0][~mask]))


def test_warp_marks_behind_camera_and_outside_invalid():
    height, width = 4, 6
    source = _smooth_image(height, width, seed=8)
    K = _intrinsics(height, width)
    T = torch.eye(4, dtype=torch.float64)[None].clone()
    T[0, 2, 3] = -2.0  # source camera 2 m ahead: points nearer than 2 m are behind it
    disparity = torch.full((1, 1, height, width), 1.0, dtype=torch.float64)  # depth 1 m
    mean, var, valid = warp_with_variance(source, disparity, torch.full_like(disparity, 1e-3), K, T)
    assert not valid.any()
    assert torch.isfinite(mean).all() and (var == 0).all()
    # Large sideways translation: everything leaves the image.
    _, valid = warp(source, disparity, K, _stereo(5.0))
    assert not valid.any()


# --------------------------------------------------------------------------------------------------------------
# Monte Carlo agreement of the first-order colour and error distributions


def _run_monte_carlo() -> dict[str, torch.Tensor]:
    """Analytic moments and sampled moments of the warped colour and of its photometric error."""
    height, width = MC_HEIGHT, MC_WIDTH
    source = _smooth_image(height, width, seed=10)
    # The error's L1 term has a kink at C = T: a target close to the warped colour would make E non-differentiable
    # inside the sampled spread. A *different* smooth image keeps |C - T| many colour stds away from the kink.
    target = _smooth_image(height, width, seed=11)
    K = _intrinsics(height, width)
    baseline = 0.3
    T = _pose([0.02, -0.03, 0.015], [-baseline, 0.05, 0.1])  # rotation and translation
    generator = torch.Generator().manual_seed(12)
    disp_mean = 0.15 + 0.1 * torch.rand(1, 1, height, width, generator=generator, dtype=torch.float64)
    # Per-pixel std varies by a factor 2 so a mismatched weighting of neighbours in the window would show.
    position_std = MC_POSITION_STD_PX * (0.7 + 0.7 * torch.rand(1, 1, height, width, generator=generator))
    disp_std = position_std.to(torch.float64) / (K[0, 0, 0] * baseline)

    color_mean, color_var, valid = warp_with_variance(source, disp_mean, disp_std**2, K, T)
    color, sensitivity, _ = warp_with_sensitivity(source, disp_mean, K, T)
    error_mean, error_var = error_moments(color, sensitivity, disp_std**2, target, method="window")
    _, error_var_center = error_moments(color, sensitivity, disp_std**2, target, method="center")

    # Accumulate deviations from the analytic mean (not raw values) to avoid cancellation in the variance.
    sums = {name: torch.zeros(()) for name in ("c1", "c2", "e1", "e2")}
    batch = MC_BATCH
    for _ in range(MC_SAMPLES // batch):
        noise = torch.randn(batch, 1, height, width, generator=generator, dtype=torch.float64)
        samples = disp_mean + disp_std * noise  # independent per pixel
        warped, _ = warp(source.expand(batch, -1, -1, -1), samples, K.expand(batch, 3, 3), T.expand(batch, 4, 4))
        errors = photometric_error(warped, target.expand(batch, -1, -1, -1))
        dc, de = warped - color_mean, errors - error_mean
        sums["c1"] = sums["c1"] + dc.sum(0, keepdim=True)
        sums["c2"] = sums["c2"] + dc.square().sum(0, keepdim=True)
        sums["e1"] = sums["e1"] + de.sum(0, keepdim=True)
        sums["e2"] = sums["e2"] + de.square().sum(0, keepdim=True)
    n = MC_SAMPLES

    # Only pixels whose mean position is >= 1 px inside the source: there no sample crosses the image border,
    # where zero padding would put a discontinuity into the colour.
    r, t_prime = reprojection_terms(K, K, T, height, width)
    uv, _ = project_disparity(disp_mean, r, t_prime)
    inside = (uv[:, 0:1] >= 1) & (uv[:, 0:1] <= width - 2) & (uv[:, 1:2] >= 1) & (uv[:, 1:2] <= height - 2)
    inside = inside & valid
    # The error of pixel i depends on its 3x3 window, so the whole window must be inside.
    window_inside = -F.max_pool2d(-inside.to(torch.float64), 3, stride=1, padding=1) > 0.5
    return {
        "source": source,
        "target": target,
        "color_mean": color_mean,
        "color_var": color_var,
        "sampled_color_mean": color_mean + sums["c1"] / n,
        "sampled_color_var": (sums["c2"] - sums["c1"].square() / n) / (n - 1),
        "error_mean": error_mean,
        "error_var": error_var,
        "error_var_center": error_var_center,
        "sampled_error_mean": error_mean + sums["e1"] / n,
        "sampled_error_var": (sums["e2"] - sums["e1"].square() / n) / (n - 1),
        "inside": inside,
        "window_inside": window_inside,
    }


@pytest.fixture(scope="module")
def monte_carlo() -> dict[str, torch.Tensor]:
    return _run_monte_carlo()


def test_monte_carlo_colour_moments(monte_carlo):
    mc = monte_carlo
    mask = mc["inside"].expand_as(mc["color_mean"])
    assert mask.float().mean() > 0.6, "test setup: too few interior pixels"
    analytic, sampled = mc["color_var"][mask], mc["sampled_color_var"][mask]
    relative = (sampled - analytic).abs() / analytic
    assert relative.median() < 0.05, f"median relative error of the colour variance {relative.median():.3f}"
    # Sampling noise of a variance estimate is sqrt(2/N) ~ 2.6 %; nothing should be off by a factor.
    assert relative.quantile(0.9) < 0.2
    # The mean: sampled minus analytic, in units of the standard error of the sampled mean.
    standard_error = (analytic / MC_SAMPLES).sqrt()
    z = (mc["sampled_color_mean"][mask] - mc["color_mean"][mask]).abs() / standard_error
    assert z.median() < 1.0  # ~0.67 for pure noise
    assert (mc["sampled_color_mean"][mask] - mc["color_mean"][mask]).abs().max() < 1e-3


def test_monte_carlo_target_far_from_l1_kink(monte_carlo):
    # Guard for the test's own premise: |C - T| is many colour standard deviations away from 0.
    mc = monte_carlo
    mask = mc["inside"].expand_as(mc["color_mean"])
    distance = (mc["color_mean"] - mc["target"]).abs()[mask] / mc["color_var"][mask].sqrt().clamp(min=1e-12)
    assert distance.quantile(0.02) > 4.0


def test_monte_carlo_error_moments_window(monte_carlo):
    mc = monte_carlo
    mask = mc["window_inside"]
    assert mask.float().mean() > 0.4, "test setup: too few interior windows"
    analytic, sampled = mc["error_var"][mask], mc["sampled_error_var"][mask]
    relative = (sampled - analytic).abs() / analytic
    assert relative.median() < 0.05, f"median relative error of the error variance {relative.median():.3f}"
    assert relative.quantile(0.9) < 0.2
    # First-order mean = error at the mean colour; the true mean differs by O(sigma^2) terms (SSIM's curvature),
    # which must stay small against the error's standard deviation.
    bias_in_stds = (mc["sampled_error_mean"][mask] - mc["error_mean"][mask]).abs() / analytic.sqrt()
    assert bias_in_stds.median() < 0.1
    assert bias_in_stds.max() < 0.3


def test_monte_carlo_center_variance_is_a_worse_match(monte_carlo):
    # "center" keeps only the centre pixel's own SSIM sensitivity; on smooth images the centre colour is close to
    # the window mean, so most of the error variance comes from the neighbours it ignores.
    mc = monte_carlo
    mask = mc["window_inside"]
    sampled = mc["sampled_error_var"][mask]
    window = ((sampled - mc["error_var"][mask]).abs() / sampled).median()
    center = ((sampled - mc["error_var_center"][mask]).abs() / sampled).median()
    assert center > 0.3
    assert center > 5 * window


# --------------------------------------------------------------------------------------------------------------
# Gradient checks


def test_gradcheck_warp_with_variance():
    height, width = 5, 6
    generator = torch.Generator().manual_seed(20)
    source = torch.rand(1, 3, height, width, generator=generator, dtype=torch.float64, requires_grad=True)
    disp_mean = (0.1 + 0.3 * torch.rand(1, 1, height, width, generator=generator, dtype=torch.float64)).requires_grad_()
    disp_var = (1e-3 * torch.rand(1, 1, height, width, generator=generator, dtype=torch.float64)).requires_grad_()
    pose = torch.tensor([[0.03, -0.05, 0.02, -0.4, 0.1, 0.2]], dtype=torch.float64, requires_grad=True)
    K = _intrinsics(height, width)

    def function(source, disp_mean, disp_var, pose):
        T = pose_vec_to_matrix(pose[:, :3], pose[:, 3:])
        mean, var, _ = warp_with_variance(source, disp_mean, disp_var, K, T)
        return mean, var

    # Test setup: most pixels must land inside the source, else the check is vacuous.
    with torch.no_grad():
        _, _, valid = warp_with_variance(source, disp_mean, disp_var, K, pose_vec_to_matrix(pose[:, :3], pose[:, 3:]))
    assert valid.float().mean() > 0.5
    assert torch.autograd.gradcheck(function, (source, disp_mean, disp_var, pose), eps=1e-6, atol=1e-6, rtol=1e-5)


def _fused_and_eager_warp(image, uv, duv_dd, valid, grads):
    """(colour, sensitivity) and their gradients in (uv, duv_dd) from the fused kernel and from the eager chain
    (Kornia's grid sample and bilinear_sample_with_gradient's gather, with autograd), each on its own leaves."""
    results = []
    for fused in (True, False):
        uv_leaf, duv_leaf = uv.detach().clone().requires_grad_(), duv_dd.detach().clone().requires_grad_()
        if fused:
            outputs = _FusedWarp.apply(image, uv_leaf, duv_leaf, valid)
        else:
            color, dc_du, dc_dv = bilinear_sample_with_gradient(image, uv_leaf)
            outputs = (color, torch.where(valid, dc_du * duv_leaf[:, 0:1] + dc_dv * duv_leaf[:, 1:2], 0.0))
        results.append((*outputs, *torch.autograd.grad(outputs, (uv_leaf, duv_leaf), grads)))
    return results


def _warp_tolerance(dtype):
    return {"rtol": 1e-5, "atol": 1e-5} if dtype == torch.float32 else {"rtol": 1e-12, "atol": 1e-12}


@pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fused_warp_equals_the_eager_sample_and_derivative_chain_and_their_gradients(dtype, single_thread):
    # warp_sensitivity_cpu.cpp against Kornia's grid sample (the colour) and bilinear_sample_with_gradient's gather of
    # the cell differences (the sensitivity), with autograd through both: positions inside, outside (zero colour,
    # clamped derivative), within a pixel outside (a partly padded cell), on the borders (where torch.clamp passes no
    # gradient) and on integer positions (one-sided cell), some pixels invalid.
    assert fused_kernel_available(), "the fused kernels did not build although a compiler is present"
    generator = torch.Generator().manual_seed(3)
    batch, channels, height, width = 2, 3, 7, 9
    image = torch.rand(batch, channels, height, width, generator=generator, dtype=dtype)
    u = torch.rand(batch, 5, 11, generator=generator, dtype=dtype) * (width + 4) - 2
    v = torch.rand(batch, 5, 11, generator=generator, dtype=dtype) * (height + 4) - 2
    u[0, 0, :5] = torch.tensor([0.0, width - 1, 3.0, width + 0.5, -0.5])
    v[0, 1, :4] = torch.tensor([0.0, height - 1, 2.0, height - 0.75])
    uv = torch.stack([u, v], 1)
    duv_dd = torch.randn(batch, 2, 5, 11, generator=generator, dtype=dtype)
    valid = torch.rand(batch, 1, 5, 11, generator=generator) > 0.2
    grads = [torch.randn(batch, channels, 5, 11, generator=generator, dtype=dtype) for _ in range(2)]

    fused, eager = _fused_and_eager_warp(image, uv, duv_dd, valid, grads)
    for got, expected in zip(fused, eager, strict=True):
        torch.testing.assert_close(got, expected, **_warp_tolerance(dtype))
    assert (fused[1][~valid.expand_as(fused[1])] == 0).all()
    assert fused[0][0, :, 0, 3].eq(0).all()  # half a pixel beyond the last column: every corner padded


@pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler")
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_fused_warp_strips_of_interior_pixels_equal_the_eager_chain(dtype, single_thread):
    # Rows of 40 target pixels: two strips of 16 (the kernel's vectorised interior path) and a tail of 8. Row 0 is all
    # interior, with a position on the lower bounds (where the clamp passes no gradient) inside a strip; row 1 has one
    # position outside the image in its first strip (that strip goes pixel by pixel); row 2 a NaN in its second strip.
    assert fused_kernel_available(), "the fused kernels did not build although a compiler is present"
    generator = torch.Generator().manual_seed(5)
    batch, channels, height, width = 2, 3, 10, 30
    image = torch.rand(batch, channels, height, width, generator=generator, dtype=dtype)
    u = torch.rand(batch, 3, 40, generator=generator, dtype=dtype) * (width - 1.001)
    v = torch.rand(batch, 3, 40, generator=generator, dtype=dtype) * (height - 1.001)
    u[:, 0, 5], v[:, 0, 5] = 0.0, 0.0
    u[:, 1, 3] = width - 0.5
    uv = torch.stack([u, v], 1)
    valid = torch.rand(batch, 1, 3, 40, generator=generator) > 0.2
    duv_dd = torch.randn(batch, 2, 3, 40, generator=generator, dtype=dtype)
    grads = [torch.randn(batch, channels, 3, 40, generator=generator, dtype=dtype) for _ in range(2)]
    # An integer position (a one-sided cell, where the grid sample's round trip through normalised coordinates may
    # pick the neighbouring cell) in a strip and, with the same inputs, in the row's tail (pixel by pixel).
    uv[:, 0, 0, 6] = 7.0
    for t in (uv, valid, duv_dd, *grads):
        t[..., 0, 35] = t[..., 0, 6]

    fused, eager = _fused_and_eager_warp(image, uv, duv_dd, valid, grads)
    tolerance = _warp_tolerance(dtype)
    columns = [x for x in range(40) if x not in (6, 35)]
    for got, expected in zip(fused, eager, strict=True):
        torch.testing.assert_close(got[..., columns], expected[..., columns], **tolerance)
    for t in fused:  # equal to rounding (the compiler contracts vector and scalar code differently)
        torch.testing.assert_close(t[..., 0, 6], t[..., 0, 35], **tolerance)

    nan_uv = uv.clone()
    nan_uv[0, 0, 2, 20] = float("nan")
    color, sensitivity = _FusedWarp.apply(image, nan_uv, duv_dd, valid)
    assert color[0, :, 2, 20].eq(0).all() and color.isfinite().all() and sensitivity.isfinite().all()
    torch.testing.assert_close(color[:, :, :2], fused[0][:, :, :2])


@pytest.mark.skipif(shutil.which("c++") is None and shutil.which("g++") is None, reason="no C++ compiler")
def test_fused_warp_gradcheck_and_nan_positions(single_thread):
    # Finite differences, independent of both eager chains, at positions away from cell edges, some of them in the
    # padded cells around the image.
    generator = torch.Generator().manual_seed(4)
    image = torch.rand(1, 2, 5, 6, generator=generator, dtype=torch.float64)
    cell = torch.randint(-1, 5, (1, 2, 3, 4), generator=generator).to(torch.float64)
    uv = (cell + 0.1 + 0.8 * torch.rand(1, 2, 3, 4, generator=generator, dtype=torch.float64)).requires_grad_()
    duv_dd = torch.randn(1, 2, 3, 4, generator=generator, dtype=torch.float64, requires_grad=True)
    valid = torch.ones(1, 1, 3, 4, dtype=torch.bool)
    assert torch.autograd.gradcheck(lambda uv, j: _FusedWarp.apply(image, uv, j, valid), (uv, duv_dd))
    # A NaN position must not index outside the image: zero colour, and an invalid pixel gives zero sensitivity.
    nan_uv = uv.detach().clone()
    nan_uv[0, :, 0, 0] = float("nan")
    valid[0, 0, 0, 0] = False
    color, sensitivity = _FusedWarp.apply(image, nan_uv, duv_dd.detach(), valid)
    assert color[0, :, 0, 0].eq(0).all() and sensitivity[0, :, 0, 0].eq(0).all()
    assert color.isfinite().all() and sensitivity.isfinite().all()


def test_warp_with_sensitivity_keeps_the_source_gradient_through_the_eager_chain(monkeypatch):
    # The fused kernel gives the source image no gradient, so a source that needs one must not be sent to it.
    calls = []
    monkeypatch.setattr(propagation, "_FusedWarp", type("Spy", (), {"apply": lambda *a: calls.append(a)}))
    height, width = 4, 5
    source = torch.rand(1, 3, height, width, requires_grad=True)
    disp = 0.2 + 0.1 * torch.rand(1, 1, height, width)
    T = pose_vec_to_matrix(torch.tensor([[0.0, 0.02, 0.0]]), torch.tensor([[-0.1, 0.0, 0.0]]))
    _, sensitivity, _ = warp_with_sensitivity(source, disp, _intrinsics(height, width).float(), T)
    sensitivity.sum().backward()
    assert not calls and source.grad is not None and source.grad.abs().sum() > 0


@pytest.mark.parametrize("fused", [True, False])
def test_warp_with_sensitivity_copies_equal_the_repeated_inputs(monkeypatch, fused):
    # copies=2 (the mixture's two components reading one source) against the source, K and pose repeated by hand:
    # the same colour, sensitivity, validity and disparity gradient, on the fused path (which reads source b % B
    # instead of a copy) and on the eager one (which repeats it).
    if fused:
        assert fused_kernel_available(), "the fused kernels did not build although a compiler is present"
    else:
        monkeypatch.setattr(propagation, "_fused_warp_takes", lambda *args: False)
    generator = torch.Generator().manual_seed(6)
    batch, height, width = 2, 6, 40
    source = torch.rand(batch, 3, height, width, generator=generator)
    K = _intrinsics(height, width, batch).float()
    T = pose_vec_to_matrix(0.02 * torch.randn(batch, 3, generator=generator), torch.tensor([[-0.1, 0.0, 0.0]] * batch))
    disp = (0.05 + 0.3 * torch.rand(2 * batch, 1, height, width, generator=generator)).requires_grad_()
    grads = [torch.randn(2 * batch, 3, height, width, generator=generator) for _ in range(2)]
    results = []
    for args in ((source, disp, K, T, 2), (source.repeat(2, 1, 1, 1), disp, K.repeat(2, 1, 1), T.repeat(2, 1, 1), 1)):
        color, sensitivity, valid = warp_with_sensitivity(*args[:4], copies=args[4])
        (grad,) = torch.autograd.grad((color, sensitivity), disp, grads)
        results.append((color, sensitivity, valid, grad))
    assert results[0][2].float().mean() > 0.5  # most pixels land inside the source
    for got, want in zip(*results, strict=True):
        assert torch.equal(got, want)
    with pytest.raises(ValueError, match="disp_mean"):
        warp_with_sensitivity(source, disp[:3], K, T, copies=2)
    with pytest.raises(ValueError, match="copies"):
        warp_with_sensitivity(source, disp, K, T, copies=0)
    if fused:  # the kernel itself: a position batch that is no multiple of the source's is refused
        uv, duv = torch.zeros(3, 2, height, width), torch.zeros(3, 2, height, width)
        with pytest.raises(RuntimeError, match="multiple"):
            _FusedWarp.apply(source, uv, duv, torch.ones(3, 1, height, width, dtype=torch.bool))


# --------------------------------------------------------------------------------------------------------------
# Input checks


def test_warp_with_variance_rejects_bad_inputs():
    height, width = 4, 5
    source = torch.rand(1, 3, height, width)
    disp = torch.rand(1, 1, height, width)
    K = _intrinsics(height, width).float()
    T = torch.eye(4)[None]
    with pytest.raises(ValueError, match="source"):
        warp_with_variance(source[0], disp, disp, K, T)
    with pytest.raises(ValueError, match="source"):
        warp_with_variance(source.to(torch.int64), disp, disp, K, T)
    with pytest.raises(ValueError, match="disp_mean"):
        warp_with_variance(source, disp[:, :, :-1], disp, K, T)
    with pytest.raises(ValueError, match="disp_var"):
        warp_with_variance(source, disp, torch.rand(1, 2, height, width), K, T)
    with pytest.raises(ValueError, match="K"):
        warp_with_variance(source, disp, disp, K[0], T)
    with pytest.raises(ValueError, match="K"):
        warp_with_variance(source, disp, disp, K.expand(2, 3, 3), T)
    with pytest.raises(ValueError, match="T_src_from_tgt"):
        warp_with_variance(source, disp, disp, K, torch.eye(3)[None])
    with pytest.raises(ValueError, match="disp"):
        warp(source, disp[:, 0], K, T)
