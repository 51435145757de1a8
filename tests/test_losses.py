"""Tests for mixdepth.losses, the component selection of mixdepth.core.distribution and the stability of the methods."""

from __future__ import annotations

import math

import pytest
import torch
from scipy.stats import norm

from mixdepth.core.distribution import VarianceModel, decode_mixture, predict_mixture, select_component
from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.losses import (
    component_gate,
    edge_aware_smoothness,
    min_over_sources,
    mixture_loss_maps,
    selection_weights,
)
from mixdepth.losses.reprojection import INVALID_ERROR
from mixdepth.methods import BaselineMethod, MixtureMethod

pytestmark = pytest.mark.usefixtures("single_thread")


def _maps(*values: float) -> torch.Tensor:
    """``(N, 2, 1, 1)`` from pairs ``(component 1, component 2)``."""
    return torch.tensor(values, dtype=torch.float64).view(-1, 2, 1, 1)


# --------------------------------------------------------------------------------------------------------------
# Selection weights and gate


def test_selection_weights_match_normal_cdf():
    means = [(0.10, 0.12), (0.30, 0.20), (0.05, 0.05), (0.2, 0.9)]
    variances = [(1e-4, 2e-4), (4e-3, 1e-3), (1e-4, 1e-4), (1e-2, 3e-2)]
    weights = selection_weights(_maps(*sum(means, ())), _maps(*sum(variances, ())))
    for k, ((m1, m2), (v1, v2)) in enumerate(zip(means, variances, strict=True)):
        expected = norm.cdf((m2 - m1) / math.sqrt(v1 + v2))
        assert weights[k, 0].item() == pytest.approx(expected, abs=1e-9)
        assert weights[k, 1].item() == pytest.approx(1 - expected, abs=1e-9)


def test_selection_weights_equal_errors_give_one_half_and_gate_picks_one():
    for variance in (0.0, 1e-30, 1e-3):
        for dtype in (torch.float32, torch.float64):
            mean = torch.full((1, 2, 3, 3), 0.2, dtype=dtype)
            weights = selection_weights(mean, torch.full_like(mean, variance))
            assert torch.isfinite(weights).all()
            torch.testing.assert_close(weights, torch.full_like(mean, 0.5), atol=0, rtol=0)
            gate = component_gate(weights)
            torch.testing.assert_close(gate.sum(1), torch.ones(1, 3, 3, dtype=dtype))
            assert set(gate.unique().tolist()) <= {0.0, 1.0}


def test_selection_weights_zero_variance_is_a_hard_decision():
    weights = selection_weights(_maps(0.1, 0.2, 0.3, 0.2), torch.zeros(2, 2, 1, 1, dtype=torch.float64))
    torch.testing.assert_close(weights.flatten(), torch.tensor([1.0, 0.0, 0.0, 1.0], dtype=torch.float64))


def test_selection_weights_stop_gradient():
    mean = _maps(0.1, 0.2).requires_grad_()
    var = _maps(1e-3, 1e-3).requires_grad_()
    weights = selection_weights(mean, var)
    assert not weights.requires_grad


def test_selection_weights_posterior_rule():
    mean, var = _maps(0.10, 0.12), _maps(1e-4, 2e-4)
    alpha = torch.tensor([0.8], dtype=torch.float64).view(1, 1, 1, 1).requires_grad_()
    phi1 = norm.cdf((0.12 - 0.10) / math.sqrt(3e-4))
    phi2 = 1 - phi1
    expected1 = 0.2 * phi1 / (0.2 * phi1 + 0.8 * phi2)
    weights = selection_weights(mean, var, alpha, rule="posterior")
    assert weights[0, 0].item() == pytest.approx(expected1, abs=1e-9)
    assert weights[0, 1].item() == pytest.approx(1 - expected1, abs=1e-9)
    assert not weights.requires_grad
    with pytest.raises(ValueError, match="alpha"):
        selection_weights(mean, var, rule="posterior")
    with pytest.raises(ValueError, match="rule"):
        selection_weights(mean, var, rule="softmax")


def test_component_gate_rules():
    weights = _maps(0.7, 0.3, 0.5, 0.5, 0.2, 0.8)
    torch.testing.assert_close(component_gate(weights).flatten(), _maps(1, 0, 1, 0, 0, 1).flatten())
    alpha = torch.tensor([0.9, 0.5, 0.1], dtype=torch.float64).view(3, 1, 1, 1)
    # "alpha": component 1 exactly when alpha < 0.5 (as at inference), whatever w says.
    gate = component_gate(weights, alpha, rule="alpha")
    torch.testing.assert_close(gate.flatten(), _maps(0, 1, 0, 1, 1, 0).flatten())
    with pytest.raises(ValueError, match="alpha"):
        component_gate(weights, rule="alpha")
    with pytest.raises(ValueError, match="rule"):
        component_gate(weights, rule="round")


def test_selection_weights_reject_bad_shapes():
    with pytest.raises(ValueError, match="error mean"):
        selection_weights(torch.zeros(1, 1, 2, 2), torch.zeros(1, 1, 2, 2))
    with pytest.raises(ValueError, match="variance"):
        selection_weights(torch.zeros(1, 2, 2, 2), torch.zeros(1, 2, 2, 3))


# --------------------------------------------------------------------------------------------------------------
# Mixture loss maps


def test_mixture_loss_maps_one_pixel_by_hand():
    # Component 1: mean error 0.2, variance 0.01 (std 0.1); component 2: 0.5, 0.04 (std 0.2).
    mean, var = _maps(0.2, 0.5), _maps(0.01, 0.04)
    alpha = torch.tensor(0.3, dtype=torch.float64).view(1, 1, 1, 1).requires_grad_()
    w1 = norm.cdf((0.5 - 0.2) / math.sqrt(0.05))
    weights = selection_weights(mean, var)
    assert weights[0, 0].item() == pytest.approx(w1, abs=1e-9)
    gate = component_gate(weights)
    torch.testing.assert_close(gate.flatten(), torch.tensor([1.0, 0.0], dtype=torch.float64))
    maps = mixture_loss_maps(mean, var, alpha, weights, gate)
    assert maps["mu"].item() == pytest.approx(0.2)
    assert maps["sigma"].item() == pytest.approx((0.1 - 0.2) ** 2, abs=1e-9)
    assert maps["alpha"].item() == pytest.approx(-(w1 * math.log(0.7) + (1 - w1) * math.log(0.3)), abs=1e-9)
    # dL_alpha/dalpha = w1 / (1 - alpha) - w2 / alpha (cross-entropy); the weights carry no gradient.
    maps["alpha"].sum().backward()
    assert alpha.grad.item() == pytest.approx(w1 / 0.7 - (1 - w1) / 0.3, abs=1e-9)


def test_mixture_loss_maps_gradients_only_through_the_gated_component():
    mean, var = _maps(0.2, 0.5).requires_grad_(), _maps(0.01, 0.04).requires_grad_()
    alpha = torch.full((1, 1, 1, 1), 0.3, dtype=torch.float64)
    gate = torch.tensor([0.0, 1.0], dtype=torch.float64).view(1, 2, 1, 1)
    weights = selection_weights(mean, var)
    maps = mixture_loss_maps(mean, var, alpha, weights, gate)
    (maps["mu"] + maps["sigma"]).sum().backward()
    assert mean.grad[0, 0].item() == 0 and var.grad[0, 0].item() == 0
    # d/dmean [mean + (std - mean)^2] = 1 - 2 (std - mean); d/dvar = (std - mean) / std.
    assert mean.grad[0, 1].item() == pytest.approx(1 - 2 * (0.2 - 0.5), abs=1e-6)
    assert var.grad[0, 1].item() == pytest.approx((0.2 - 0.5) / 0.2, abs=1e-5)


def test_mixture_loss_maps_finite_with_zero_variance_and_saturated_alpha():
    mean = _maps(0.2, 0.2).float().requires_grad_()
    var = torch.zeros(1, 2, 1, 1, requires_grad=True)
    for a in (0.0, 1.0):
        alpha = torch.full((1, 1, 1, 1), a, requires_grad=True)
        weights = selection_weights(mean, var)
        maps = mixture_loss_maps(mean, var, alpha, weights, component_gate(weights))
        total = sum(m.sum() for m in maps.values())
        total.backward()
        assert torch.isfinite(total)
        assert all(torch.isfinite(t.grad).all() for t in (mean, var, alpha))


# --------------------------------------------------------------------------------------------------------------
# Minimum over sources and automasking


def test_min_over_sources_picks_per_component():
    # Two sources, two components, two pixels (W = 2).
    means = [
        torch.tensor([[[[0.1, 0.5]], [[0.4, 0.2]]]]),  # source A: component 1 row, component 2 row
        torch.tensor([[[[0.3, 0.2]], [[0.1, 0.6]]]]),  # source B
    ]
    variances = [torch.full((1, 2, 1, 2), 1.0), torch.full((1, 2, 1, 2), 2.0)]
    valids = [torch.ones(1, 2, 1, 2, dtype=torch.bool)] * 2
    mean, var, usable, automasked = min_over_sources(means, variances, valids)
    torch.testing.assert_close(mean, torch.tensor([[[[0.1, 0.2]], [[0.1, 0.2]]]]))
    torch.testing.assert_close(var, torch.tensor([[[[1.0, 2.0]], [[2.0, 1.0]]]]))
    assert usable.all() and not automasked.any()


def test_min_over_sources_identity_wins_is_automasked():
    means = [torch.tensor([[[[0.3, 0.3]], [[0.05, 0.3]]]])]
    variances = [torch.full((1, 2, 1, 2), 0.5)]
    valids = [torch.ones(1, 2, 1, 2, dtype=torch.bool)]
    identity = [torch.tensor([[[[0.1, 0.4]]]])]
    mean, var, usable, automasked = min_over_sources(means, variances, valids, identity)
    torch.testing.assert_close(mean, torch.tensor([[[[0.1, 0.3]], [[0.05, 0.3]]]]))
    torch.testing.assert_close(automasked, torch.tensor([[[[True, False]], [[False, False]]]]))
    # An identity error carries no variance.
    torch.testing.assert_close(var, torch.tensor([[[[0.0, 0.5]], [[0.5, 0.5]]]]))
    assert usable.all()


def test_min_over_sources_never_chooses_an_invalid_warp():
    # The invalid source has the lower error everywhere but must lose wherever a valid one exists.
    means = [torch.zeros(1, 2, 1, 3), torch.full((1, 2, 1, 3), 0.7)]
    variances = [torch.full((1, 2, 1, 3), 9.0), torch.full((1, 2, 1, 3), 0.1)]
    valid_b = torch.tensor([[[[True, True, False]], [[True, False, False]]]])
    valids = [torch.zeros(1, 2, 1, 3, dtype=torch.bool), valid_b]
    mean, var, usable, automasked = min_over_sources(means, variances, valids)
    torch.testing.assert_close(usable, valid_b)
    torch.testing.assert_close(mean[usable], torch.full((3,), 0.7))
    torch.testing.assert_close(var[usable], torch.full((3,), 0.1))
    assert (mean[~usable] >= INVALID_ERROR).all()
    assert not automasked.any()


def test_min_over_sources_gradient_reaches_the_chosen_source_only():
    a = torch.tensor([[[[0.1, 0.5]]]], requires_grad=True)
    b = torch.tensor([[[[0.3, 0.2]]]], requires_grad=True)
    valids = [torch.ones(1, 1, 1, 2, dtype=torch.bool)] * 2
    mean, _, _, _ = min_over_sources([a, b], None, valids)
    mean.sum().backward()
    torch.testing.assert_close(a.grad, torch.tensor([[[[1.0, 0.0]]]]))
    torch.testing.assert_close(b.grad, torch.tensor([[[[0.0, 1.0]]]]))


# --------------------------------------------------------------------------------------------------------------
# Smoothness and component selection


def test_edge_aware_smoothness_by_hand():
    disp = torch.ones(1, 1, 3, 4)
    image = torch.rand(1, 3, 3, 4)
    assert edge_aware_smoothness(disp, image).item() == pytest.approx(0.0, abs=1e-6)
    # A unit step between columns 1 and 2 of a disparity with mean 1.5, on a flat image: the normalised step is
    # 1 / 1.5, present in 3 of the 3x3 horizontal differences, and no vertical differences.
    disp = torch.tensor([[1.0, 1.0, 2.0, 2.0]]).expand(3, 4)[None, None]
    flat = torch.full((1, 3, 3, 4), 0.5)
    assert edge_aware_smoothness(disp, flat).item() == pytest.approx((3 / 9) / 1.5, rel=1e-5)
    # The same step on an image edge of height 1 in every channel is damped by exp(-1).
    edge_image = torch.tensor([[0.0, 0.0, 1.0, 1.0]]).expand(3, 3, 4)[None]
    assert edge_aware_smoothness(disp, edge_image).item() == pytest.approx((3 / 9) / 1.5 * math.exp(-1), rel=1e-5)


def test_select_component_by_hand():
    mu = torch.tensor([[[[1.0, 1.0, 1.0]], [[2.0, 2.0, 2.0]]]])
    alpha = torch.tensor([[[[0.2, 0.5, 0.9]]]])
    torch.testing.assert_close(select_component(mu, alpha), torch.tensor([[[[1.0, 2.0, 2.0]]]]))


def test_select_component_rejects_bad_shapes():
    with pytest.raises(ValueError, match="mu"):
        select_component(torch.zeros(1, 1, 2, 2), torch.zeros(1, 1, 2, 2))
    with pytest.raises(ValueError, match="alpha"):
        select_component(torch.zeros(1, 2, 2, 2), torch.zeros(1, 2, 2, 2))


def test_predict_mixture_upsamples_before_selecting():
    # Constant components 1 and 2 with an alpha step at low resolution: upsampling alpha first and selecting
    # afterwards gives only the values 1 and 2, never the blend that upsampling a selected map would give.
    variance = VarianceModel()
    raw = torch.zeros(1, 5, 2, 4)
    raw[:, 0] = -2.0
    raw[:, 1] = 2.0
    raw[:, 4] = torch.tensor([-5.0, -5.0, 5.0, 5.0])
    params = decode_mixture(raw, variance)
    out = predict_mixture(params, (8, 16))
    mu1, mu2 = params.mu[0, 0, 0, 0].item(), params.mu[0, 1, 0, 0].item()
    values = out["disp"].unique()
    assert len(values) == 2
    torch.testing.assert_close(values, torch.tensor([mu1, mu2]))
    torch.testing.assert_close(out["depth"], 1.0 / out["disp"])


# --------------------------------------------------------------------------------------------------------------
# Stability of the full methods (forward and backward)


def _scene(dtype: torch.dtype, height: int = 12, width: int = 16, seed: int = 0):
    generator = torch.Generator().manual_seed(seed)
    target = torch.rand(1, 3, height, width, generator=generator).to(dtype)
    source = torch.rand(1, 3, height, width, generator=generator).to(dtype)
    K = torch.tensor([[[0.9 * width, 0.0, width / 2], [0.0, 0.9 * width, height / 2], [0.0, 0.0, 1.0]]], dtype=dtype)
    return target, source, K


def _raw_extremes(height: int, width: int, dtype: torch.dtype) -> torch.Tensor:
    """``(1, 5, H, W)`` raw logits covering +-50 in every channel and moderate values in between."""
    values = torch.tensor([-50.0, -10.0, 0.0, 3.0, 50.0], dtype=dtype)
    grid = torch.arange(height * width).view(height, width)
    raw = torch.stack([values[(grid + shift) % 5] for shift in (0, 2, 1, 4, 3)])
    return raw[None].clone()


POSES = {
    "stereo": ([0.0, 0.0, 0.0], [-0.1, 0.0, 0.0]),
    "general": ([0.02, -0.04, 0.01], [-0.2, 0.05, 0.1]),
    "outside": ([0.0, 0.3, 0.0], [-3.0, 0.0, 0.0]),  # most pixels leave the image
    "behind": ([0.0, 0.0, 0.0], [0.0, 0.0, -5.0]),  # near points end up behind the source camera
}


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("pose", list(POSES))
@pytest.mark.parametrize(
    "options",
    [{}, {"error_variance": "center", "selection": "posterior", "gate": "alpha"}, {"ssim_context": "selected"}],
)
def test_mixture_method_finite_values_and_gradients(dtype, pose, options):
    height, width = 12, 16
    target, source, K = _scene(dtype, height, width)
    axisangle, translation = POSES[pose]
    T = pose_vec_to_matrix(torch.tensor([axisangle], dtype=dtype), torch.tensor([translation], dtype=dtype))
    method = MixtureMethod(log_var_smoothness_weight=1e-3, **options)
    raw_full = _raw_extremes(height, width, dtype).requires_grad_()
    raw_half = torch.zeros(1, 5, height // 2, width // 2, dtype=dtype).requires_grad_()
    out = method([raw_full, raw_half], target, {"s": source}, {"s": T}, K)
    for key, value in out.items():
        assert torch.isfinite(value).all(), f"{key} is not finite"
    out["loss"].backward()
    assert torch.isfinite(raw_full.grad).all() and torch.isfinite(raw_half.grad).all()
    assert raw_half.grad.abs().sum() > 0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("pose", list(POSES))
def test_baseline_method_finite_values_and_gradients(dtype, pose):
    height, width = 12, 16
    target, source, K = _scene(dtype, height, width)
    axisangle, translation = POSES[pose]
    T = pose_vec_to_matrix(torch.tensor([axisangle], dtype=dtype), torch.tensor([translation], dtype=dtype))
    raw = _raw_extremes(height, width, dtype)[:, :1].clone().requires_grad_()
    out = BaselineMethod()([raw], target, {"s": source}, {"s": T}, K)
    assert all(torch.isfinite(v).all() for v in out.values())
    out["loss"].backward()
    assert torch.isfinite(raw.grad).all()


def test_mixture_method_zero_variance_everywhere_is_finite():
    # The constant-variance ablation with the variance pinned at the floor and two identical components.
    height, width = 8, 10
    target, source, K = _scene(torch.float32, height, width)
    T = pose_vec_to_matrix(torch.zeros(1, 3), torch.tensor([[-0.1, 0.0, 0.0]]))
    method = MixtureMethod(variance=VarianceModel("const1", init_log_var=-19.9))
    raw = torch.zeros(1, 5, height, width, requires_grad=True)
    out = method([raw], target, {"s": source}, {"s": T}, K)
    out["loss"].backward()
    assert torch.isfinite(out["loss"]) and torch.isfinite(raw.grad).all()
    assert torch.isfinite(method.variance.log_var.grad).all()


@pytest.mark.parametrize("gate", ["w", "alpha"])
def test_mixture_method_never_trains_an_invalid_component(gate):
    # Stereo pair, shift = fx * b * d. Component 1 shifts by ~2.5 px, so the first 3 columns of it fall outside the
    # source; component 2 shifts by ~0.4 px (only column 0 invalid). alpha ~ 0.05 favours component 1, so the
    # 'alpha' gate (and inference) picks component 1 even where its warp is invalid. Errors live in [0, 1]: a loss
    # term beyond that, or a huge gradient, means the sentinel error of an invalid warp was trained on.
    height, width = 8, 12
    target, source, K = _scene(torch.float64, height, width)
    fx, baseline = K[0, 0, 0].item(), 0.5
    T = pose_vec_to_matrix(torch.zeros(1, 3, dtype=torch.float64), torch.tensor([[-baseline, 0.0, 0.0]]).double())

    def logit(shift_px: float) -> float:
        fraction = (shift_px / (fx * baseline) - 0.01) / (10 - 0.01)
        return math.log(fraction / (1 - fraction))

    raw = torch.zeros(1, 5, height, width, dtype=torch.float64)
    raw[:, 0], raw[:, 1], raw[:, 4] = logit(2.5), logit(0.4), -3.0
    raw.requires_grad_()
    method = MixtureMethod(gate=gate, automask=False, init_depth=None)
    out = method([raw], target, {"s": source}, {"s": T}, K)
    assert out["loss/mu"] <= 1.0
    assert out["loss/sigma"] <= 1.0
    out["loss"].backward()
    assert raw.grad.abs().max() < 1.0


@pytest.mark.parametrize("variant", ["per_pixel", "const_color"])
def test_selected_ssim_context_equals_the_paper_form_when_both_components_agree(variant):
    # With identical components the selected image is each component's own image: the two forms must agree on the
    # error means; the variance differs (centre disparity only), so only the means are compared, through L_mu.
    height, width = 10, 12
    target, source, K = _scene(torch.float64, height, width, seed=3)
    T = pose_vec_to_matrix(
        torch.zeros(1, 3, dtype=torch.float64), torch.tensor([[-0.1, 0.0, 0.0]], dtype=torch.float64)
    )
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    raw[:, 1] = raw[:, 0]
    terms = {}
    for context in ("component", "selected"):
        method = MixtureMethod(variance=VarianceModel(variant), ssim_context=context, automask=False).double()
        terms[context] = method([raw], target, {"s": source}, {"s": T}, K)["loss/mu"]
    torch.testing.assert_close(terms["selected"], terms["component"], rtol=1e-10, atol=1e-12)
    with pytest.raises(ValueError, match="ssim_context"):
        MixtureMethod(ssim_context="neighbours")


def test_mixture_total_loss_is_the_weighted_sum_of_its_reported_terms():
    # The total of MixtureMethod.forward must weigh every term as the docstring's L = L_mu + L_sigma +
    # lambda_alpha L_alpha + lambda_s L_s (+ the propagation option), with L_s divided by 2^scale; a wrong weight,
    # a missing term or a scale factor applied twice shows as a mismatch. The smoothness is recomputed here from
    # the decoded means at each decoder scale.
    dtype = torch.float64
    height, width = 12, 16
    target, source, K = _scene(dtype, height, width)
    T = pose_vec_to_matrix(torch.tensor([[0.0, 0.0, 0.0]], dtype=dtype), torch.tensor([[-0.1, 0.0, 0.0]], dtype=dtype))
    generator = torch.Generator().manual_seed(3)
    raws = [torch.randn(1, 5, height // 2**s, width // 2**s, generator=generator, dtype=dtype) for s in range(2)]
    weights = {"alpha_weight": 0.3, "smoothness_weight": 0.05, "propagation_weight": 0.2}
    plain = MixtureMethod(**weights)
    out = plain(raws, target, {"s": source}, {"s": T}, K)
    expected = out["loss/mu"] + out["loss/sigma"] + 0.3 * out["loss/alpha"] + 0.05 * out["loss/smooth"]
    assert out["loss/propagation"] > 0
    torch.testing.assert_close(out["loss"], expected + 0.2 * out["loss/propagation"], rtol=1e-12, atol=1e-12)

    def by_hand(field) -> torch.Tensor:
        total = torch.zeros((), dtype=dtype)
        for scale, raw in enumerate(raws):
            maps = field(plain.decode(raw))
            image = torch.nn.functional.interpolate(target, size=raw.shape[-2:], mode="area")
            total = total + sum(edge_aware_smoothness(maps[:, k : k + 1], image) for k in range(2)) / 2.0**scale
        return total / len(raws)

    torch.testing.assert_close(out["loss/smooth"], by_hand(lambda params: params.mu), rtol=1e-12, atol=1e-12)
    # The log-variance smoothness (the released code's term) adds its weight times L_s of the log variances.
    with_log_var = MixtureMethod(log_var_smoothness_weight=0.7, **weights)(raws, target, {"s": source}, {"s": T}, K)
    added = with_log_var["loss"] - out["loss"]
    torch.testing.assert_close(added, 0.7 * by_hand(lambda params: params.var.log()), rtol=1e-9, atol=1e-12)
    assert added > 0
