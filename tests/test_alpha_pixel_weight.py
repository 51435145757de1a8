"""model.alpha_pixel_weight: L_alpha weighted by what a wrong choice costs (hand-worked cases and gradients)."""

from __future__ import annotations

import math

import pytest
import torch

import mixdepth.methods.mixture_terms as terms_module
from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.core.photometric import target_window_stats
from mixdepth.losses import choice_cost, weighted_mean
from mixdepth.methods import MixtureMethod

pytestmark = pytest.mark.usefixtures("single_thread")


def test_choice_cost_is_the_log_disparity_gap_and_detached():
    # (1, 2, 1, 3): three pixels with the means (2, 1), (1, 1), (0.5, 2)
    mu = torch.tensor([[[[2.0, 1.0, 0.5]], [[1.0, 1.0, 2.0]]]], dtype=torch.float64, requires_grad=True)
    cost = choice_cost(mu)
    assert cost.shape == (1, 1, 1, 3) and not cost.requires_grad
    torch.testing.assert_close(cost[0, 0, 0], torch.tensor([math.log(2), 0.0, math.log(4)], dtype=torch.float64))
    with pytest.raises(ValueError, match="mu must be"):
        choice_cost(torch.ones(1, 1, 2, 2))


def test_weighted_mean_by_hand():
    values = torch.tensor([1.0, 2.0, 3.0]).view(1, 1, 1, 3)
    assert float(weighted_mean(values, torch.tensor([0.0, 1.0, 3.0]).view(1, 1, 1, 3))) == pytest.approx(11 / 4)
    assert float(weighted_mean(values, torch.tensor([True, False, True]).view(1, 1, 1, 3))) == pytest.approx(2.0)
    assert float(weighted_mean(values, torch.zeros(1, 1, 1, 3))) == 0.0
    with pytest.raises(ValueError, match="weights must have"):
        weighted_mean(values, torch.ones(1, 1, 3, 1))


def _case(height: int = 8, width: int = 12):
    """A textured stereo pair and raw decoder outputs whose two means are equal in the left half of the image and
    differ by one logit in the right half."""
    generator = torch.Generator().manual_seed(7)
    target = torch.rand(1, 3, height, width, generator=generator, dtype=torch.float64)
    source = torch.rand(1, 3, height, width, generator=generator, dtype=torch.float64)
    K = torch.tensor([[[0.9 * width, 0.0, width / 2], [0.0, 0.9 * width, height / 2], [0.0, 0.0, 1.0]]])
    stereo = pose_vec_to_matrix(torch.zeros(1, 3), torch.tensor([[-0.1, 0.0, 0.0]]))
    raw = torch.randn(1, 5, height, width, generator=generator, dtype=torch.float64)
    raw[:, 1, :, : width // 2] = raw[:, 0, :, : width // 2]
    raw[:, 1, :, width // 2 :] = raw[:, 0, :, width // 2 :] + 1.0
    return target, source, K.double(), stereo.double(), raw


def _loss_and_alpha_grad(weighting: str):
    target, source, K, stereo, raw = _case()
    raw.requires_grad_()
    method = MixtureMethod(automask=False, smoothness_weight=0.0, alpha_pixel_weight=weighting).double()
    out = method([raw], target, {"s": source}, {"s": stereo}, K)
    (grad,) = torch.autograd.grad(out["loss"], raw)
    return out, grad[0, 4], method.decode(raw.detach())


def test_choice_cost_weighting_trains_alpha_only_where_the_components_differ():
    uniform, uniform_grad, _ = _loss_and_alpha_grad("uniform")
    weighted, weighted_grad, params = _loss_and_alpha_grad("choice_cost")
    half = weighted_grad.shape[-1] // 2
    # The decoded means really are equal on the left and apart on the right.
    gap = (params.mu[0, 0].log() - params.mu[0, 1].log()).abs()
    assert gap[:, :half].max() == 0 and gap[:, half:].min() > 0.05
    # Where they agree, the choice costs nothing: no gradient on alpha (uniform: a pull to w everywhere).
    assert torch.count_nonzero(weighted_grad[:, :half]) == 0
    # (Column 0 is out of the partner's view for any positive disparity, so outside L_alpha under both options.)
    assert torch.count_nonzero(uniform_grad[:, 1:half]) == uniform_grad[:, 1:half].numel()
    assert torch.count_nonzero(weighted_grad[:, half:]) == weighted_grad[:, half:].numel()
    # Only L_alpha changes: the depth and variance terms are the same.
    for key in ("loss/mu", "loss/sigma"):
        torch.testing.assert_close(weighted[key], uniform[key])
    assert not torch.isclose(weighted["loss/alpha"], uniform["loss/alpha"])
    with pytest.raises(ValueError, match="alpha_pixel_weight"):
        MixtureMethod(alpha_pixel_weight="gap")


def test_choice_cost_weighting_is_the_gap_weighted_mean_of_the_cross_entropy_map():
    """The weighted L_alpha is the mean of the method's own per-pixel cross-entropy map over the pixels where both
    warps are in view, weighted by the gap (zero on the left half): the right half's cross-entropy only."""
    target, source, K, stereo, raw = _case()
    captured = {}
    original = terms_module.mixture_loss_maps

    def capture(*args, **kwargs):
        captured["maps"] = original(*args, **kwargs)
        return captured["maps"]

    terms_module.mixture_loss_maps = capture
    try:
        method = MixtureMethod(automask=False, smoothness_weight=0.0, alpha_pixel_weight="choice_cost").double()
        out = method([raw], target, {"s": source}, {"s": stereo}, K)
    finally:
        terms_module.mixture_loss_maps = original
    params = method.decode(raw)
    targets = target.repeat(2, 1, 1, 1)
    _, _, valid = method._component_errors(params, targets, target_window_stats(targets), source, stereo, K)
    both_in_view = valid.all(dim=1, keepdim=True)  # L_alpha's pixels (alpha_out_of_view="exclude")
    assert 0 < both_in_view.sum() < both_in_view.numel()
    weights = choice_cost(params.mu) * both_in_view
    expected = (captured["maps"]["alpha"] * weights).sum() / weights.sum()
    torch.testing.assert_close(out["loss/alpha"], expected.detach())


def _alpha_head_gradient(system, batch) -> float:
    """The largest gradient of the loss on the decoder heads' alpha channel (channel 4 of each output conv)."""
    system.zero_grad()
    torch.manual_seed(0)
    system.compute_losses(batch)["loss"].backward()
    heads = system.depth_net.decoder.output_convs
    return max(float(p.grad[4].abs().max()) for head in heads for p in head.parameters() if p.grad is not None)


def test_alpha_start_step_trains_alpha_only_from_the_step(tmp_path):
    """system.alpha_start_step: before it no gradient reaches alpha's head (L_alpha is alpha's only teacher under
    gate=w), from it on L_alpha weighs model.alpha_weight again; bad values and a gate by alpha are refused."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    from mixdepth.config import compose_config

    tiny = ["encoder=convnext_atto", "data.height=64", "data.width=96", "data.batch_size=2", "data.train_samples=2"]
    cfg = compose_config("train", [*tiny, "mode=S", "model=mixture", "system.alpha_start_step=3"], tmp_path)
    system = instantiate(cfg.system)
    datamodule = instantiate(cfg.data.datamodule)
    datamodule.setup("fit")
    batch = next(iter(datamodule.train_dataloader()))
    for step, weight in ((0, 0.0), (2, 0.0), (3, 0.1), (7, 0.1), (1, 0.0)):  # the last: a run resumed before it
        system.apply_schedules(step)
        assert system.method.alpha_weight == pytest.approx(weight), step
        gradient = _alpha_head_gradient(system, batch)
        assert (gradient == 0.0) if weight == 0 else (gradient > 1e-8), (step, gradient)
    for bad in ("-1", "2.5"):
        cfg = compose_config("train", [*tiny, "mode=S", "model=mixture", f"system.alpha_start_step={bad}"], tmp_path)
        with pytest.raises(InstantiationException, match="alpha_start_step must be a non-negative integer"):
            instantiate(cfg.system)
    for overrides in (["model=mixture", "model.gate=alpha"], ["model=baseline"]):
        cfg = compose_config("train", [*tiny, "mode=S", *overrides, "system.alpha_start_step=3"], tmp_path)
        with pytest.raises(InstantiationException, match="gated by w"):
            instantiate(cfg.system)
