"""Warm start (init_from=<checkpoint>) and the mixture's per-component validation diagnostics."""

from __future__ import annotations

import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from mixdepth.checkpoint import CheckpointError, warm_start
from mixdepth.config import compose_config
from mixdepth.evaluation import mixture_stability

pytestmark = pytest.mark.usefixtures("single_thread")

TINY = ["encoder=convnext_atto", "data.height=64", "data.width=96", "mode=S"]


def _system(model: str, *extra: str):
    cfg = compose_config("train", [*TINY, f"model={model}", *extra], output_dir="unused")
    torch.manual_seed(0)
    config = {key: OmegaConf.to_container(cfg[key], resolve=True) for key in ("model", "system")}
    return instantiate(cfg.system), config


def _save(tmp_path, system, config, name="baseline.ckpt"):
    path = tmp_path / name
    torch.save({"state_dict": system.state_dict(), "mixdepth": {"config": config}}, path)
    return path


def test_mixture_from_baseline_starts_as_the_baseline(tmp_path):
    baseline, config = _system("baseline")
    with torch.no_grad():  # a "trained" head: not the initialisation the mixture would have anyway
        for p in baseline.parameters():
            p.add_(0.01 * torch.randn_like(p))
    path = _save(tmp_path, baseline, config)
    mixture, _ = _system("mixture")
    alpha_head_before = mixture.depth_net.decoder.output_convs[0].weight[4].clone()
    counts = warm_start(mixture, path)
    assert counts["widened"] == 2 * len(mixture.depth_net.decoder.output_convs)  # weight and bias of every scale
    assert counts["copied"] > 0
    image = torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        expected = baseline.predict_depth(image)["disp"]
        pred = mixture.predict_depth(image)
    torch.testing.assert_close(pred["mu"][:, 0:1], expected, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(pred["mu"][:, 1:2], expected, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(pred["disp"], expected, rtol=1e-5, atol=1e-7)
    # alpha and the variances keep their own initialisation
    torch.testing.assert_close(mixture.depth_net.decoder.output_convs[0].weight[4], alpha_head_before)


def test_warm_start_refuses_another_range_or_encoder(tmp_path):
    baseline, config = _system("baseline", "data.depth_range=[1.0,5.0]")
    path = _save(tmp_path, baseline, config)
    mixture, _ = _system("mixture")
    with pytest.raises(CheckpointError, match="depth_range"):
        warm_start(mixture, path)
    other, other_config = _system("baseline", "encoder=resnet18")
    with pytest.raises(CheckpointError, match="another encoder"):
        warm_start(mixture, _save(tmp_path, other, other_config, "resnet.ckpt"))


def test_warm_start_refuses_components_started_apart(tmp_path):
    """Components that start apart cannot start from a baseline's one head."""
    baseline, config = _system("baseline")
    mixture, _ = _system("mixture", "model.init_spread=2.0")
    with pytest.raises(CheckpointError, match="init_spread=2.0"):
        warm_start(mixture, _save(tmp_path, baseline, config))


def test_separate_alpha_decoder_starts_as_the_baseline_decoder_below_its_heads(tmp_path):
    baseline, config = _system("baseline")
    with torch.no_grad():
        for p in baseline.parameters():
            p.add_(0.01 * torch.randn_like(p))
    mixture, _ = _system("mixture", "system.alpha_decoder=separate")
    alpha_decoder = mixture.depth_net.last_channel_decoder
    heads_before = {name: p.clone() for name, p in alpha_decoder.named_parameters() if name.startswith("output_convs.")}
    warm_start(mixture, _save(tmp_path, baseline, config))
    source = dict(baseline.depth_net.decoder.named_parameters())
    body = [name for name, _ in alpha_decoder.named_parameters() if name not in heads_before]
    assert body and heads_before
    started = dict(alpha_decoder.named_parameters())
    for name in body:
        torch.testing.assert_close(started[name], source[name], rtol=0, atol=0)
    for name, before in heads_before.items():
        torch.testing.assert_close(started[name], before, rtol=0, atol=0)
    image = torch.rand(1, 3, 64, 96)
    with torch.no_grad():  # the components start as the baseline, as with the shared decoder
        expected = baseline.predict_depth(image)["disp"]
        pred = mixture.predict_depth(image)
    torch.testing.assert_close(pred["mu"][:, 0:1], expected, rtol=1e-5, atol=1e-7)
    torch.testing.assert_close(pred["mu"][:, 1:2], expected, rtol=1e-5, atol=1e-7)


def test_warm_start_refuses_a_mixture_trained_apart(tmp_path):
    """Nor from a mixture whose heads were trained with their own offsets."""
    spread, spread_config = _system("mixture", "model.init_spread=2.0")
    plain, _ = _system("mixture")
    with pytest.raises(CheckpointError, match="trained with model.init_spread=2.0"):
        warm_start(plain, _save(tmp_path, spread, spread_config, "spread.ckpt"))


def test_init_from_and_ckpt_path_together_are_refused(tmp_path):
    from mixdepth.cli.train import train

    cfg = compose_config("train", [*TINY, "init_from=a.ckpt", "ckpt_path=b.ckpt"], output_dir=tmp_path)
    with pytest.raises(ValueError, match="init_from"):
        train(cfg)


def test_mixture_stability_by_hand():
    gt = torch.full((1, 1, 4, 5), 10.0)
    gt[..., 3:] = 40.0  # a depth edge between columns 2 and 3
    mu = torch.empty(1, 2, 4, 5)
    mu[:, 0], mu[:, 1] = 1 / 10.0, 1 / 40.0  # component 1 on the foreground, component 2 on the background
    alpha = torch.zeros(1, 1, 4, 5)
    alpha[..., 2:] = 1.0  # alpha picks component 2 from column 2 on: one column too early
    second = alpha >= 0.5  # as predict_mixture returns it, at the paper's threshold
    pred = {"depth": torch.where(second, 1 / mu[:, 1:], 1 / mu[:, :1]), "mu": mu, "alpha": alpha, "second": second}
    values = mixture_stability(pred, gt, 1e-3, 80.0, median_scaling=False, dense_gt=True)
    # component 1: 0 on the 12 foreground pixels, |10 - 40| / 40 on the 8 background ones
    assert values["AbsRel_component1"].item() == pytest.approx(8 * 0.75 / 20)
    assert values["AbsRel_component2"].item() == pytest.approx(12 * 3.0 / 20)
    assert values["AbsRel_oracle"].item() == pytest.approx(0.0)
    assert values["OracleAgreement"].item() == pytest.approx(16 / 20)
    # the two components straddle every discontinuity pixel
    assert values["ComponentSplit"].item() == pytest.approx(1.0)
