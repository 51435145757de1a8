"""The training-recipe options of the mixture (issue: stable mixture): each changes exactly what it says."""

from __future__ import annotations

import math

import pytest
import torch

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.core.photometric import target_window_stats
from mixdepth.losses import component_gate, mixture_loss_maps, occluding_loser, selection_weights
from mixdepth.methods import BaselineMethod, MixtureMethod
from mixdepth.methods.common import automask_errors, out_of_view_fraction

pytestmark = pytest.mark.usefixtures("single_thread")


def _textured_pair(height: int = 12, width: int = 16, seed: int = 0, dtype=torch.float64):
    generator = torch.Generator().manual_seed(seed)
    target = torch.rand(1, 3, height, width, generator=generator, dtype=dtype)
    source = torch.rand(1, 3, height, width, generator=generator, dtype=dtype)
    K = torch.tensor([[[0.9 * width, 0.0, width / 2], [0.0, 0.9 * width, height / 2], [0.0, 0.0, 1.0]]], dtype=dtype)
    return target, source, K


def _stereo(baseline: float = 0.1, dtype=torch.float64) -> torch.Tensor:
    return pose_vec_to_matrix(torch.zeros(1, 3, dtype=dtype), torch.tensor([[-baseline, 0.0, 0.0]], dtype=dtype))


def _component_errors(method: MixtureMethod, raw, target, source, transform, K):
    """``(params, mean, var, valid)`` of one stereo comparison through the method's own pieces, as its loss call
    prepares them (the target repeated once per component)."""
    params = method.decode(raw)
    targets = target.repeat(2, 1, 1, 1)
    mean, var, valid = method._component_errors(params, targets, target_window_stats(targets), source, transform, K)
    return params, mean, var, valid


def _sigma_gradients(sigma_loss: str) -> tuple[torch.Tensor, torch.Tensor, dict]:
    """Gradient of L_sigma alone with respect to the raw mean and raw log-variance channels, and the method's terms."""
    height, width = 10, 12
    target, source, K = _textured_pair(height, width, seed=1)
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(2))
    raw[:, 2:4] += 6.0  # variances large enough that L_sigma is far from zero
    raw.requires_grad_()
    method = MixtureMethod(automask=False, sigma_loss=sigma_loss).double()
    out = method([raw], target, {"s": source}, {"s": _stereo()}, K)
    # L_sigma through the method's own pieces (the terms under loss/ are detached).
    params, mean, var, _ = _component_errors(method, raw, target, source, _stereo(), K)
    weights = selection_weights(mean, var, params.alpha, method.selection)
    gate = component_gate(weights, params.alpha, method.gate)
    maps = mixture_loss_maps(mean, var, params.alpha, weights, gate, sigma_loss == "variance_only")
    (grad,) = torch.autograd.grad(maps["sigma"].sum(), raw)
    return grad[:, 0:2], grad[:, 2:4], out


def test_variance_only_sigma_loss_does_not_move_the_depth():
    mean_grad, var_grad, _ = _sigma_gradients("variance_only")
    assert torch.count_nonzero(mean_grad) == 0
    assert var_grad.abs().sum() > 0
    paper_mean_grad, paper_var_grad, _ = _sigma_gradients("paper")
    assert paper_mean_grad.abs().sum() > 0
    # Where only the variances are trained, their gradient is the same in both forms.
    torch.testing.assert_close(var_grad, paper_var_grad, rtol=1e-9, atol=1e-12)


def test_variance_only_keeps_the_loss_values():
    # The option changes gradients only: every reported term is the same.
    _, _, paper = _sigma_gradients("paper")
    _, _, detached = _sigma_gradients("variance_only")
    for key in ("loss", "loss/mu", "loss/sigma", "loss/alpha"):
        torch.testing.assert_close(detached[key], paper[key], rtol=1e-10, atol=1e-12)


def test_mixture_loss_maps_detached_sigma_target():
    mean = torch.tensor([[[[0.2]], [[0.3]]]], dtype=torch.float64, requires_grad=True)
    var = torch.full_like(mean, 0.01, requires_grad=True)
    alpha = torch.full((1, 1, 1, 1), 0.4, dtype=torch.float64)
    weights = torch.tensor([[[[0.7]], [[0.3]]]], dtype=torch.float64)
    gate = torch.tensor([[[[1.0]], [[0.0]]]], dtype=torch.float64)
    for detach, expected_mean_grad in ((False, -2 * (0.1 - 0.2)), (True, 0.0)):
        maps = mixture_loss_maps(mean, var, alpha, weights, gate, detach_sigma_target=detach)
        grad_mean, grad_var = torch.autograd.grad(maps["sigma"].sum(), (mean, var), allow_unused=True)
        grad_mean = torch.zeros_like(mean) if grad_mean is None else grad_mean
        assert grad_mean[0, 0].item() == pytest.approx(expected_mean_grad)
        # d/dvar (sqrt(var) - 0.2)^2 = (sqrt(var) - 0.2) / sqrt(var) at var = 0.01
        assert grad_var[0, 0].item() == pytest.approx((0.1 - 0.2) / 0.1, rel=1e-6)
        assert grad_mean[0, 1].item() == 0.0


def _static_scene():
    # Every source equals the target: the identity error (0 + noise) beats every warp, so every pixel is automasked.
    height, width = 10, 12
    target, _, K = _textured_pair(height, width, seed=4)
    transforms = {"-1": _stereo(0.3), "1": _stereo(-0.3)}
    return target, {"-1": target.clone(), "1": target.clone()}, transforms, K


@pytest.mark.parametrize("choice", ["include", "exclude"])
def test_alpha_on_automasked_pixels(choice):
    target, sources, transforms, K = _static_scene()
    raw = torch.zeros(1, 5, *target.shape[-2:], dtype=torch.float64)
    raw[:, 4] = 2.0  # alpha ~ 0.88, away from 0.5
    raw.requires_grad_()
    method = MixtureMethod(alpha_automasked=choice, smoothness_weight=0.0).double()
    out = method([raw], target, sources, transforms, K)
    assert out["stats/automasked"].item() == 1.0
    (grad,) = torch.autograd.grad(out["loss"], raw)
    alpha_grad = grad[:, 4]
    if choice == "include":
        # w = 0.5 at every static pixel: the cross-entropy pulls alpha down towards 0.5 everywhere.
        assert (alpha_grad > 0).all()
    else:
        assert torch.count_nonzero(alpha_grad) == 0
    with pytest.raises(ValueError, match="alpha_automasked"):
        MixtureMethod(alpha_automasked="sometimes")


def test_automask_stereo_joins_the_identity_candidates():
    target, source, K = _textured_pair(seed=5)
    assert automask_errors(target, {"s": source}) is None
    identity = automask_errors(target, {"s": source}, include_stereo=True)
    assert identity is not None and len(identity) == 1
    # Stereo partner equal to the target (a static, untextured-at-this-baseline scene): automasked only with the option.
    for method_class in (MixtureMethod, BaselineMethod):
        channels = method_class.out_channels
        raw = torch.zeros(1, channels, *target.shape[-2:], dtype=torch.float64)
        for include, expected in ((False, 0.0), (True, 1.0)):
            method = method_class(automask_stereo=include).double()
            out = method([raw], target, {"s": target.clone()}, {"s": _stereo()}, K)
            assert out["stats/automasked"].item() == expected


def test_out_of_view_fraction():
    target, source, K = _textured_pair()
    raw = torch.zeros(1, 1, *target.shape[-2:], dtype=torch.float64)
    near = BaselineMethod(depth_range=[0.5, 2.0]).double()  # raw 0 = 1 m
    out = near([raw], target, {"s": source}, {"s": _stereo(0.1)}, K)
    # shift = fx * b / z = 14.4 * 0.1 / 1 = 1.44 px: the first 2 of 16 columns fall outside.
    assert out["stats/out_of_view"].item() == pytest.approx(2 / 16)
    far_away = {"s": _stereo(100.0)}
    assert near([raw], target, {"s": source}, far_away, K)["stats/out_of_view"].item() == 1.0
    valids = [torch.tensor([[[[True, False]]]]), torch.tensor([[[[False, False]]]])]
    assert out_of_view_fraction(valids).item() == pytest.approx(0.75)


def test_alpha_threshold_selects_component_two_only_where_alpha_reaches_it():
    method = MixtureMethod(alpha_threshold=0.7)
    raw = torch.zeros(1, 5, 1, 3)
    raw[:, 0], raw[:, 1] = -1.0, 1.0  # two distinct means
    raw[:, 4] = torch.logit(torch.tensor([0.4, 0.6, 0.8]))  # alpha per pixel
    out = method.predict(raw, (1, 3))
    mu = out["mu"][0, :, 0]
    # paper rule (0.5) would take component 2 at the last two pixels; 0.7 only at the last
    torch.testing.assert_close(out["disp"][0, 0, 0], torch.stack([mu[0, 0], mu[0, 1], mu[1, 2]]))
    assert out["second"][0, 0, 0].tolist() == [False, False, True]
    paper = MixtureMethod().predict(raw, (1, 3))
    assert paper["second"][0, 0, 0].tolist() == [False, True, True]
    torch.testing.assert_close(out["depth"], 1.0 / out["disp"])


@pytest.mark.parametrize("bad", [0, -0.5, "high", True])
def test_alpha_threshold_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="alpha_threshold"):
        MixtureMethod(alpha_threshold=bad)


def test_nearer_threshold_selects_by_depth_order_not_by_component_index():
    # Pixels 0-1: component 2 is the nearer (larger disparity); pixels 2-3: component 1 is. Alpha 0.4 or 0.6.
    raw = torch.zeros(1, 5, 1, 4)
    raw[:, 0] = torch.tensor([-1.0, -1.0, 1.0, 1.0])
    raw[:, 1] = torch.tensor([1.0, 1.0, -1.0, -1.0])
    raw[:, 4] = torch.logit(torch.tensor([0.4, 0.6, 0.4, 0.6]))
    out = MixtureMethod(nearer_threshold=0.55).predict(raw, (1, 4))
    mu = out["mu"][0, :, 0]
    assert bool((mu[1, :2] > mu[0, :2]).all()) and bool((mu[0, 2:] > mu[1, 2:]).all())
    # The nearer component's probability per pixel: 0.4, 0.6, 0.6, 0.4; at least 0.55 only at pixels 1 and 2.
    # Pixel 0 takes the farther (1), pixel 1 the nearer (2), pixel 2 the nearer (1), pixel 3 the farther (2).
    assert out["second"][0, 0, 0].tolist() == [False, True, False, True]
    torch.testing.assert_close(out["disp"][0, 0, 0], torch.stack([mu[0, 0], mu[1, 1], mu[0, 2], mu[1, 3]]))
    torch.testing.assert_close(
        out["selected_sigma"][0, 0, 0], out["sigma"][0, :, 0].gather(0, out["second"][0, :, 0].long())[0]
    )
    # The same rule at 0.8 takes the farther component everywhere; eq. 14 (no rule) follows alpha >= 0.5.
    farther = MixtureMethod(nearer_threshold=0.8).predict(raw, (1, 4))
    assert farther["second"][0, 0, 0].tolist() == [False, False, True, True]
    assert MixtureMethod().predict(raw, (1, 4))["second"][0, 0, 0].tolist() == [False, True, False, True]


def test_nearer_threshold_at_one_half_is_eq_14_wherever_alpha_is_not_one_half():
    torch.manual_seed(0)
    raw = torch.randn(2, 5, 6, 7) * 2
    paper = MixtureMethod().predict(raw, (6, 7))
    assert bool((paper["alpha"] != 0.5).all())
    assert torch.equal(MixtureMethod(nearer_threshold=0.5).predict(raw, (6, 7))["second"], paper["second"])


@pytest.mark.parametrize("bad", [0, -0.5, "high", True])
def test_nearer_threshold_rejects_bad_values(bad):
    with pytest.raises(ValueError, match="nearer_threshold"):
        MixtureMethod(nearer_threshold=bad)


def test_alpha_target_gate_trains_alpha_towards_the_gate_decision():
    # With alpha_target="gate", L_alpha is the cross-entropy against the one-hot gate, so its value is
    # -log(alpha_k) of the gated component at every pixel; with "w" it is the soft cross-entropy (larger here).
    height, width = 10, 12
    target, source, K = _textured_pair(height, width, seed=3)
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(4))
    out = {}
    for rule in ("w", "gate"):
        method = MixtureMethod(automask=False, alpha_target=rule).double()
        out[rule] = method([raw], target, {"s": source}, {"s": _stereo()}, K)
        params, mean, var, valid = _component_errors(method, raw, target, source, _stereo(), K)
        weights = selection_weights(mean, var, params.alpha, method.selection)
        gate = component_gate(weights, params.alpha, method.gate)
        gate = torch.where(valid.all(dim=1, keepdim=True), gate, valid.to(gate.dtype))
        probabilities = torch.cat([1 - params.alpha, params.alpha], dim=1)
        chosen = gate if rule == "gate" else weights
        pixels = valid.any(dim=1)  # the loss averages over pixels with a usable warp
        expected = -(chosen * probabilities.log()).sum(1)[pixels].mean()
        torch.testing.assert_close(out[rule]["loss/alpha"], expected)
    assert not torch.isclose(out["w"]["loss/alpha"], out["gate"]["loss/alpha"])
    # L_mu and L_sigma do not depend on what alpha is taught
    for key in ("loss/mu", "loss/sigma"):
        torch.testing.assert_close(out["w"][key], out["gate"][key])
    with pytest.raises(ValueError, match="alpha_target"):
        MixtureMethod(alpha_target="posterior")


@pytest.mark.parametrize("choice", ["include", "exclude"])
def test_alpha_where_only_one_component_lands_in_view(choice):
    # Component 2 is near (a large disparity): at the left columns its warp leaves the right image, component 1's
    # (10 m, a fraction of a pixel) never does. There w = 1 for component 1 whatever the colours say.
    target, source, K = _textured_pair(12, 16, seed=5)
    raw = torch.zeros(1, 5, 12, 16, dtype=torch.float64)
    raw[:, 1] = 6.0
    raw.requires_grad_()
    method = MixtureMethod(alpha_out_of_view=choice, automask=False, smoothness_weight=0.0).double()
    out = method([raw], target, {"s": source}, {"s": _stereo(0.1)}, K)
    (grad,) = torch.autograd.grad(out["loss"], raw)
    alpha_grad = grad[0, 4]
    # Which warps stay in view, from the decoded disparities: u - fx * baseline * disparity >= 0 (right camera).
    disparity_px = K[0, 0, 0] * 0.1 * method.decode(raw.detach()).mu[0]
    columns = torch.arange(16, dtype=torch.float64).expand(12, 16)
    in_view = columns - disparity_px >= 0
    only_first = in_view[0] & ~in_view[1]
    both = in_view[0] & in_view[1]
    assert only_first.sum() >= 12 and both.sum() >= 12  # the case exists on both sides of the border
    assert torch.count_nonzero(alpha_grad[both]) == both.sum()
    if choice == "include":
        # w = 1 for the in-view component 1: the cross-entropy pushes alpha (the chance of component 2) down.
        assert (alpha_grad[only_first] > 0).all()
    else:
        assert torch.count_nonzero(alpha_grad[only_first]) == 0
    with pytest.raises(ValueError, match="alpha_out_of_view"):
        MixtureMethod(alpha_out_of_view="sometimes")


def losses_with_one_component_partly_out_of_view(option: str, values: tuple[float, ...], **fixed):
    """The mixture's loss terms for each value of ``option`` (the other options ``fixed``), on a case where
    component 2 is near enough that its warp leaves the stereo partner at the left columns (there only component 1
    is usable), and, by hand, the method's ``params``, error ``mean``, ``valid`` maps, usable-aware ``gate`` and
    where ``both`` are usable."""
    height, width = 12, 16
    target, source, K = _textured_pair(height, width, seed=6)
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(7))
    raw[:, 1] += 6.0
    out = {}
    for value in values:
        method = MixtureMethod(automask=False, **fixed, **{option: value}).double()
        out[value] = method([raw], target, {"s": source}, {"s": _stereo()}, K)
    params, mean, var, valid = _component_errors(method, raw, target, source, _stereo(), K)
    gate = component_gate(selection_weights(mean, var, params.alpha, method.selection), params.alpha, method.gate)
    both = valid.all(dim=1, keepdim=True)
    assert (~both).sum() >= height and both.sum() >= height  # both cases exist
    gate = torch.where(both, gate, valid.to(gate.dtype))
    return out, params, mean, valid, gate, both


def test_loser_weight_keeps_the_other_component_in_l_mu_where_both_warps_are_valid():
    # Where only component 1 is usable the loser term must not count the invalid error.
    out, _, mean, valid, gate, both = losses_with_one_component_partly_out_of_view("loser_weight", (0.0, 0.2))
    pixels = valid.any(dim=1)
    winner = (gate * mean).sum(1)[pixels].mean()
    loser = ((1 - gate) * mean * both).sum(1)[pixels].mean()
    torch.testing.assert_close(out[0.0]["loss/mu"], winner)
    torch.testing.assert_close(out[0.2]["loss/mu"], winner + 0.2 * loser)
    for key in ("loss/sigma", "loss/alpha"):
        torch.testing.assert_close(out[0.0][key], out[0.2][key])
    for bad in (-0.1, 1.0, True):
        with pytest.raises(ValueError, match="loser_weight"):
            MixtureMethod(loser_weight=bad)


def test_occluding_loser_marks_a_nearer_loser_that_is_decisively_worse():
    # Four pixels, component 1 picked everywhere: the loser (component 2) is nearer at pixels 0 and 1, farther at 2
    # and 3; decisively worse (w_2 <= 0.2) at pixels 0 and 2 only. Only pixel 0 is an occluding loser.
    disparity = torch.tensor([[[[0.1, 0.1, 0.3, 0.3]], [[0.3, 0.3, 0.1, 0.1]]]])
    w2 = torch.tensor([[[[0.05, 0.45, 0.05, 0.45]]]])
    weights = torch.cat([1 - w2, w2], dim=1)
    gate = torch.cat([torch.ones_like(w2), torch.zeros_like(w2)], dim=1)
    mask = occluding_loser(disparity, weights, gate)
    assert mask.tolist() == [[[[True, False, False, False]]]]
    # The roles swapped (component 2 picked, component 1 the loser) mark the same pixel of the swapped maps.
    swapped = occluding_loser(disparity.flip(1), weights.flip(1), gate.flip(1))
    assert swapped.tolist() == mask.tolist()
    for bad in (0.0, 0.6):
        with pytest.raises(ValueError, match="decisive"):
            occluding_loser(disparity, weights, gate, decisive=bad)
    with pytest.raises(ValueError, match="disparity and weights"):
        occluding_loser(disparity[:, :1], weights, gate)


def test_loser_pixels_occluding_trains_the_loser_only_where_it_is_nearer_and_decisively_worse():
    height, width = 12, 16
    target, source, K = _textured_pair(height, width, seed=8)
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(9))
    epsilon = 0.3
    method = MixtureMethod(automask=False, loser_weight=epsilon, loser_pixels="occluding").double()
    out = method([raw], target, {"s": source}, {"s": _stereo(0.02)}, K)
    params, mean, var, valid = _component_errors(method, raw, target, source, _stereo(0.02), K)
    weights = selection_weights(mean, var, params.alpha, method.selection)
    gate = torch.where(weights[:, 0:1] >= 0.5, 1.0, 0.0).to(torch.float64)
    gate = torch.cat([gate, 1 - gate], dim=1)
    both = valid.all(dim=1, keepdim=True)
    gate = torch.where(both, gate, valid.to(gate.dtype))
    # By hand: the loser's disparity above the winner's and its weight at most 0.2.
    loser_nearer = ((1 - gate) * params.mu).sum(1) > (gate * params.mu).sum(1)
    loser_decisive = ((1 - gate) * weights).sum(1) <= 0.2
    trained = (loser_nearer & loser_decisive & both[:, 0]).to(torch.float64)
    pixels = valid.any(dim=1)
    assert 0 < trained[pixels].sum() < both.sum() / 2  # the term is selective, not empty
    winner = (gate * mean).sum(1)[pixels].mean()
    loser = ((1 - gate) * mean).sum(1).mul(trained)[pixels].mean()
    torch.testing.assert_close(out["loss/mu"], winner + epsilon * loser)
    with pytest.raises(ValueError, match="loser_pixels"):
        MixtureMethod(loser_pixels="some")
    # Restricting a term whose weight is zero would change nothing: refused rather than silently ignored.
    with pytest.raises(ValueError, match="no effect without loser_weight"):
        MixtureMethod(loser_pixels="occluding")


def _shifted_stereo_pair(height: int, width: int, shift_px: float) -> tuple[torch.Tensor, torch.Tensor]:
    """A smooth texture and its right view at a constant disparity of ``shift_px`` px: right(x) = left(x + d)."""
    generator = torch.Generator().manual_seed(8)
    freq = torch.rand(3, 4, 2, generator=generator, dtype=torch.float64) * 0.25 + 0.05  # cycles per pixel
    phase = torch.rand(3, 4, generator=generator, dtype=torch.float64) * 6.28
    ys, xs = torch.meshgrid(torch.arange(height, dtype=torch.float64), torch.arange(width, dtype=torch.float64),
                            indexing="ij")  # fmt: skip

    def image(x_offset: float) -> torch.Tensor:
        arg = freq[..., 0, None, None] * (xs + x_offset) + freq[..., 1, None, None] * ys
        return (0.5 + 0.1 * torch.sin(6.2832 * arg + phase[..., None, None]).sum(1))[None]

    return image(0.0), image(shift_px)


@pytest.mark.parametrize("method_class", [BaselineMethod, MixtureMethod])
def test_loss_resolution_scale_compares_at_the_output_size_with_rescaled_intrinsics(method_class):
    # The right view is the left one shifted by 4 px at full resolution. A half-resolution output holding the true
    # (metric) disparity matches it only if the comparison uses intrinsics rescaled to half size: with the
    # full-resolution K the warp would shift by 4 half-resolution pixels, twice too far.
    height, width, shift, baseline = 32, 96, 4.0, 0.1
    left, right = _shifted_stereo_pair(height, width, shift)
    K = torch.tensor(
        [[[60.0, 0.0, width / 2 - 0.5], [0.0, 60.0, height / 2 - 0.5], [0.0, 0.0, 1.0]]], dtype=torch.float64
    )
    method = method_class(automask=False, smoothness_weight=0.0, loss_resolution="scale").double()

    def photometric(disparity: float) -> float:
        value = (disparity - 1.0 / method.max_depth) / (1.0 / method.min_depth - 1.0 / method.max_depth)
        logit = math.log(value / (1.0 - value)) - method.logit_offset
        raw = torch.full((1, method.out_channels, height // 2, width // 2), logit, dtype=torch.float64)
        out = method([raw], left, {"s": right}, {"s": _stereo(baseline)}, K)
        return float(out["loss/photometric" if method_class is BaselineMethod else "loss/mu"])

    true_disparity = shift / (60.0 * baseline)
    assert photometric(true_disparity) < 0.2 * photometric(2.0 * true_disparity)
    assert photometric(true_disparity) < 0.2 * photometric(0.5 * true_disparity)
    with pytest.raises(ValueError, match="loss_resolution"):
        method_class(loss_resolution="half")


def test_loss_resolution_full_is_the_default_and_scale_changes_only_coarse_scales():
    target, source, K = _textured_pair(16, 32, seed=9)
    raw = torch.randn(1, 1, 16, 32, dtype=torch.float64, generator=torch.Generator().manual_seed(10))
    coarse = torch.randn(1, 1, 8, 16, dtype=torch.float64, generator=torch.Generator().manual_seed(11))
    full, scale = (BaselineMethod(automask=False, loss_resolution=r).double() for r in ("full", "scale"))
    assert BaselineMethod().loss_resolution == "full"
    # The finest output is at the input size: both resolutions compare it identically.
    torch.testing.assert_close(full([raw], target, {"s": source}, {"s": _stereo()}, K)["loss"],
                               scale([raw], target, {"s": source}, {"s": _stereo()}, K)["loss"])  # fmt: skip
    two_full = full([raw, coarse], target, {"s": source}, {"s": _stereo()}, K)["loss"]
    two_scale = scale([raw, coarse], target, {"s": source}, {"s": _stereo()}, K)["loss"]
    assert not torch.isclose(two_full, two_scale)


def test_selection_error_pixel_compares_the_components_by_their_own_pixels_l1_error(captured_weights):
    from mixdepth.core.propagation import warp

    height, width = 12, 16
    target, source, K = _textured_pair(height, width, seed=10)
    raw = torch.randn(1, 5, height, width, dtype=torch.float64, generator=torch.Generator().manual_seed(11))
    transform = _stereo(0.02)
    method = MixtureMethod(automask=False, selection_error="pixel").double()
    out = method([raw], target, {"s": source}, {"s": transform}, K)
    pixel_w2 = captured_weights[-1][:, 1]
    MixtureMethod(automask=False).double()([raw], target, {"s": source}, {"s": transform}, K)
    loss_w2 = captured_weights[-1][:, 1]
    # By hand: each component's warped colour against the target, channel-mean absolute difference.
    params = method.decode(raw)
    l1, valids = [], []
    for k in range(2):
        color, valid = warp(source, params.mu[:, k : k + 1], K, transform)
        l1.append((color - target).abs().mean(1))
        valids.append(valid[:, 0])
    both = valids[0] & valids[1]
    assert float(both.double().mean()) > 0.8
    decided = both & ((l1[0] - l1[1]).abs() > 1e-6)
    assert bool(((pixel_w2 > 0.5) == (l1[1] < l1[0]))[decided].all())
    assert bool(((loss_w2 > 0.5) != (l1[1] < l1[0]))[decided].any())  # the SSIM + L1 comparison differs somewhere
    # L_mu still trains the SSIM + L1 error of the component the pixel weights pick (the valid one where only one is).
    _, mean, _, valid = _component_errors(method, raw, target, source, transform, K)
    second = torch.where(both, (pixel_w2 > 0.5).to(mean.dtype), valid[:, 1].to(mean.dtype))[:, None]
    trained = mean[:, :1] * (1 - second) + mean[:, 1:] * second
    usable = valid.any(dim=1, keepdim=True)
    torch.testing.assert_close(out["loss/mu"], trained[usable].mean())
    with pytest.raises(ValueError, match="selection_error"):
        MixtureMethod(selection_error="ssim")
