"""Shiftable windows: ``best_window_errors``, ``model.selection_error=shiftable`` (the selection weights compare each
component's best 3x3 window) and ``model.error_window=shiftable`` (the losses use it too)."""

from __future__ import annotations

import pytest
import torch
from test_recipe_options import _component_errors, _stereo, _textured_pair

from mixdepth.core.photometric import photometric_error
from mixdepth.core.propagation import warp
from mixdepth.losses import best_ssim_window_errors, best_window_errors, selection_weights
from mixdepth.losses.reprojection import INVALID_ERROR
from mixdepth.methods import BaselineMethod, MixtureMethod
from mixdepth.methods.common import selection_moments


def _best_window_by_loops(mean: torch.Tensor, var: torch.Tensor, excluded: torch.Tensor | None = None):
    """Per element, the mean and variance of the in-image 3x3 neighbour (the element included) with the lowest mean,
    skipping ``excluded`` neighbours: plain loops, independent of the tensor implementation."""
    best_mean, best_var = mean.clone(), var.clone()
    batch, channels, height, width = mean.shape
    for b in range(batch):
        for k in range(channels):
            for y in range(height):
                for x in range(width):
                    candidates = [
                        (float(mean[b, k, v, u]), float(var[b, k, v, u]))
                        for v in range(max(y - 1, 0), min(y + 2, height))
                        for u in range(max(x - 1, 0), min(x + 2, width))
                        if excluded is None or not excluded[b, k, v, u]
                    ]
                    best_mean[b, k, y, x], best_var[b, k, y, x] = min(candidates)
    return best_mean, best_var


def test_best_window_errors_take_each_components_best_window_containing_the_pixel():
    generator = torch.Generator().manual_seed(0)
    mean = torch.rand(2, 2, 5, 6, dtype=torch.float64, generator=generator)
    var = torch.rand(2, 2, 5, 6, dtype=torch.float64, generator=generator)
    got_mean, got_var = best_window_errors(mean, var)
    want_mean, want_var = _best_window_by_loops(mean, var)
    torch.testing.assert_close(got_mean, want_mean)
    torch.testing.assert_close(got_var, want_var)  # the variance of the chosen window, not the pixel's own
    assert bool((got_var != var).any())
    # Ties keep the pixel's own window.
    flat_mean, flat_var = best_window_errors(torch.ones_like(mean), var)
    torch.testing.assert_close(flat_var, var)
    # The gradient of a pixel's shifted error reaches the chosen window's error, and only it.
    leaf = mean.clone().requires_grad_()
    shifted, no_var = best_window_errors(leaf[:, :1])
    assert no_var is None
    shifted[0, 0, 2, 3].backward()
    (chosen,) = torch.nonzero(leaf.grad[0, 0] == 1.0).tolist()
    assert torch.count_nonzero(leaf.grad) == 1
    assert float(mean[0, 0, chosen[0], chosen[1]]) == float(got_mean[0, 0, 2, 3])
    # Excluded pixels are never the best window and keep their own error.
    excluded = torch.zeros_like(mean, dtype=torch.bool)
    excluded[0, 1, 2, 2] = True
    low = mean.clone()
    low[0, 1, 2, 2] = -1.0
    kept_mean, kept_var = best_window_errors(low, var, excluded)
    want_mean, want_var = _best_window_by_loops(low, var, excluded)
    want_mean[excluded], want_var[excluded] = low[excluded], var[excluded]
    torch.testing.assert_close(kept_mean, want_mean)
    torch.testing.assert_close(kept_var, want_var)
    with pytest.raises(ValueError, match="error_var"):
        best_window_errors(mean, var[:, :1])


def test_a_hypothesis_wrong_at_the_pixel_loses_even_where_its_rival_is_wrong_across_the_outline():
    # One row across an outline at column 3: columns 0-2 foreground, 3-5 background. A pixel's error is the number of
    # wrong depths in its 1x3 window (a stand-in for the SSIM window). The background hypothesis is right on the
    # background side but wrong on the foreground side; the foreground one is carried one pixel over (wrong at 3).
    def window_errors(wrong: list[int]) -> torch.Tensor:
        padded = [0, *wrong, 0]
        return torch.tensor([float(sum(padded[x : x + 3])) for x in range(len(wrong))], dtype=torch.float64)

    carried = window_errors([0, 0, 0, 1, 0, 0])
    background = window_errors([1, 1, 1, 0, 0, 0])
    mean = torch.stack([carried, background]).view(1, 2, 1, 6)
    var = torch.full_like(mean, 0.01)
    # Centred windows: at column 3 both see one wrong depth, a tie the loss cannot decide.
    assert float(selection_weights(mean, var)[0, 1, 0, 3]) == pytest.approx(0.5)
    shifted = best_window_errors(mean, var)
    assert float(selection_weights(*shifted)[0, 1, 0, 3]) > 0.99  # the background hypothesis wins its own pixel
    assert float(selection_weights(*shifted)[0, 0, 0, 1]) > 0.99  # and the foreground keeps the foreground side


def test_selection_moments_shiftable_keeps_the_loss_where_automasked_and_never_shifts_onto_an_identity_error():
    generator = torch.Generator().manual_seed(1)
    mean = 0.5 + torch.rand(1, 2, 4, 5, dtype=torch.float64, generator=generator)
    var = torch.rand(1, 2, 4, 5, dtype=torch.float64, generator=generator)
    automasked = torch.zeros(1, 2, 4, 5, dtype=torch.bool)
    automasked[0, 0, 1, 1] = True
    mean[0, 0, 1, 1] = 0.0  # the identity error won there: the lowest error of the map
    got_mean, got_var = selection_moments("shiftable", None, None, None, {}, [], automasked, mean, var)
    want_mean, want_var = _best_window_by_loops(mean, var, excluded=automasked)
    masked_pixel = automasked.any(1, keepdim=True).expand_as(mean)
    torch.testing.assert_close(got_mean[~masked_pixel], want_mean[~masked_pixel])
    torch.testing.assert_close(got_var[~masked_pixel], want_var[~masked_pixel])
    torch.testing.assert_close(got_mean[masked_pixel], mean[masked_pixel])  # both components keep the loss's
    assert bool((got_mean[~masked_pixel] > 0.4).all())  # no neighbour took the identity error
    loss_moments = selection_moments("loss", None, None, None, {}, [], automasked, mean, var)
    assert loss_moments[0] is mean and loss_moments[1] is var
    with pytest.raises(ValueError, match="selection_error"):
        selection_moments("window", None, None, None, {}, [], automasked, mean, var)


def _l_mu_by_hand(errors: torch.Tensor, second_wins: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``L_mu`` of one scale by hand: the error of component 2 where ``second_wins`` (``(B, 1, H, W)`` bool) and
    both warps are valid, of the only usable component elsewhere, averaged over the pixels with a usable one."""
    both = valid.all(dim=1, keepdim=True)
    second = torch.where(both, second_wins.to(errors.dtype), valid[:, 1:].to(errors.dtype))
    trained = errors[:, :1] * (1 - second) + errors[:, 1:] * second
    return trained[valid.any(dim=1, keepdim=True)].mean()


def test_selection_error_shiftable_weights_compare_the_best_windows_and_l_mu_keeps_the_loss_error(captured_weights):
    height, width = 12, 16
    target, source, K = _textured_pair(height, width, seed=10)
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(11))
    transform = _stereo(0.02)
    method = MixtureMethod(automask=False, selection_error="shiftable").double()
    out = method([raw], target, {"s": source}, {"s": transform}, K)
    shiftable_w = captured_weights[-1]
    params, mean, var, valid = _component_errors(method, raw, target, source, transform, K)
    # The loss's moments as its minimum over sources leaves them (an invalid warp's error set to INVALID_ERROR).
    loss_mean = torch.where(valid, mean, torch.full_like(mean, INVALID_ERROR))
    torch.testing.assert_close(shiftable_w, selection_weights(*_best_window_by_loops(loss_mean, var), params.alpha))
    assert bool(((shiftable_w[:, 1] > 0.5) != (mean[:, 1] < mean[:, 0])).any())  # differs from the loss's own
    # L_mu trains the loss's own SSIM + L1 error of the component the shifted weights pick.
    torch.testing.assert_close(out["loss/mu"], _l_mu_by_hand(mean, shiftable_w[:, 1:] > 0.5, valid))


def test_error_window_shiftable_trains_the_best_windows_error_in_both_methods():
    height, width = 12, 16
    target, source, K = _textured_pair(height, width, seed=12)
    generator = torch.Generator().manual_seed(13)
    transform = _stereo(0.02)
    # Mixture: L_mu is the gated mean of the shifted errors, the gate following their (shifted) comparison.
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=generator)
    method = MixtureMethod(automask=False, error_window="shiftable").double()
    out = method([raw], target, {"s": source}, {"s": transform}, K)
    _, mean, var, valid = _component_errors(method, raw, target, source, transform, K)
    loss_mean = torch.where(valid, mean, torch.full_like(mean, INVALID_ERROR))
    shifted, _ = _best_window_by_loops(loss_mean, var)
    torch.testing.assert_close(out["loss/mu"], _l_mu_by_hand(shifted, shifted[:, 1:] < shifted[:, :1], valid))
    centred = MixtureMethod(automask=False).double()([raw], target, {"s": source}, {"s": transform}, K)
    assert float(out["loss/mu"]) < float(centred["loss/mu"])
    # Baseline: the photometric term is the mean of the shifted errors.
    raw = torch.randn(1, 1, height, width, dtype=torch.float64, generator=generator)
    baseline = BaselineMethod(automask=False, error_window="shiftable").double()
    photometric = baseline([raw], target, {"s": source}, {"s": transform}, K)["loss/photometric"]

    warped, valid = warp(source, baseline.decode(raw), K, transform)
    error = torch.where(
        valid, photometric_error(warped, target), torch.full_like(valid, INVALID_ERROR, dtype=raw.dtype)
    )
    torch.testing.assert_close(photometric, _best_window_by_loops(error, error)[0][valid].mean())
    with pytest.raises(ValueError, match="error_window"):
        BaselineMethod(error_window="wide")
    with pytest.raises(ValueError, match="error_window"):
        MixtureMethod(error_window="wide")


def _ssim_window_by_loops(ssim_part: torch.Tensor, l1_part: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """The hint sweep's shiftable cost by loops: the lowest SSIM part of the in-image, valid 3x3 neighbours plus the
    pixel's own L1 part (an invalid pixel keeps its own)."""
    best, _ = _best_window_by_loops(ssim_part, ssim_part, excluded=~valid)
    return torch.where(valid, best, ssim_part) + l1_part


def test_error_window_shiftable_ssim_shifts_the_ssim_term_and_keeps_the_pixels_own_l1():
    height, width = 12, 16
    target, source, K = _textured_pair(height, width, seed=14)
    generator = torch.Generator().manual_seed(15)
    transform = _stereo(0.02)
    raw = torch.randn(1, 1, height, width, dtype=torch.float64, generator=generator)
    baseline = BaselineMethod(automask=False, error_window="shiftable_ssim").double()
    photometric = baseline([raw], target, {"s": source}, {"s": transform}, K)["loss/photometric"]
    warped, valid = warp(source, baseline.decode(raw), K, transform)
    ssim_part = 0.85 * photometric_error(warped, target, 1.0)
    l1_part = 0.15 * (warped - target).abs().mean(1, keepdim=True)
    want = _ssim_window_by_loops(ssim_part, l1_part, valid)
    assert float(valid.double().mean()) > 0.8
    torch.testing.assert_close(photometric, want[valid].mean())
    # Mixture: each component's error is its centred error with the SSIM part shifted; the variance the window's.
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=generator)
    shifted = MixtureMethod(automask=False, error_window="shiftable_ssim").double()
    centred = MixtureMethod(automask=False).double()
    params, mean, var, valid = _component_errors(centred, raw, target, source, transform, K)
    _, got_mean, got_var, _ = _component_errors(shifted, raw, target, source, transform, K)
    l1_parts = torch.cat(
        [
            0.15 * (warp(source, params.mu[:, k : k + 1], K, transform)[0] - target).abs().mean(1, keepdim=True)
            for k in range(2)
        ],
        dim=1,
    )
    torch.testing.assert_close(got_mean, _ssim_window_by_loops(mean - l1_parts, l1_parts, valid))
    _, want_var = _best_window_by_loops(mean - l1_parts, var, excluded=~valid)
    torch.testing.assert_close(got_var[valid], want_var[valid])
    assert bool((got_mean < mean - 1e-9).any()) and bool((got_mean <= mean + 1e-12).all())
    with pytest.raises(ValueError, match="l1_term"):
        best_ssim_window_errors(mean, var, l1_parts[:, :1], valid)


@pytest.mark.parametrize("error_window", ["shiftable", "shiftable_ssim"])
def test_a_shiftable_selection_over_a_shifted_loss_is_refused_naming_both_options(error_window):
    with pytest.raises(ValueError, match=f"selection_error='shiftable'.*error_window='{error_window}'"):
        MixtureMethod(selection_error="shiftable", error_window=error_window)
    # Each alone, and the shiftable selection over the centred loss, stay allowed.
    MixtureMethod(selection_error="shiftable", error_window="centred")
    MixtureMethod(selection_error="loss", error_window=error_window)
