"""Tests for mixdepth.networks: encoders, decoders, pose and depth networks (tiny models, tiny images)."""

from __future__ import annotations

import pytest
import timm
import torch
import torch.nn.functional as F

from mixdepth.networks import (
    DepthNet,
    FeatureFusionSE,
    HRDepthDecoder,
    MD2Decoder,
    PoseNet,
    TimmEncoder,
    build_decoder,
)

HEIGHT, WIDTH = 64, 96
ENCODERS = ["convnext_atto", "resnet18"]
DECODERS = {"md2": MD2Decoder, "hrdepth": HRDepthDecoder}
IMAGENET_MEAN = torch.tensor([0.485, 0.456, 0.406]).view(1, 3, 1, 1)
IMAGENET_STD = torch.tensor([0.229, 0.224, 0.225]).view(1, 3, 1, 1)


@pytest.fixture(scope="module")
def encoders() -> dict[str, TimmEncoder]:
    torch.manual_seed(0)
    return {name: TimmEncoder(name).eval() for name in ENCODERS}


def _random_features(encoder: TimmEncoder) -> list[torch.Tensor]:
    layout = zip(encoder.channels, encoder.reductions, strict=True)
    return [torch.randn(1, c, HEIGHT // r, WIDTH // r) for c, r in layout]


def test_encoder_feature_layout(encoders):
    # Published layouts of these timm models.
    assert encoders["convnext_atto"].channels == [40, 80, 160, 320]
    assert encoders["convnext_atto"].reductions == [4, 8, 16, 32]
    assert encoders["resnet18"].channels == [64, 64, 128, 256, 512]
    assert encoders["resnet18"].reductions == [2, 4, 8, 16, 32]
    image = torch.rand(1, 3, HEIGHT, WIDTH)
    for encoder in encoders.values():
        features = encoder(image)
        for feature, c, r in zip(features, encoder.channels, encoder.reductions, strict=True):
            assert feature.shape == (1, c, HEIGHT // r, WIDTH // r)


@pytest.mark.parametrize("encoder_name", ENCODERS)
@pytest.mark.parametrize("kind", list(DECODERS))
@pytest.mark.parametrize("out_channels", [1, 5])
def test_decoder_output_shapes(encoders, encoder_name, kind, out_channels):
    encoder = encoders[encoder_name]
    decoder = build_decoder(kind, encoder, out_channels)
    assert isinstance(decoder, DECODERS[kind])
    with torch.no_grad():
        outputs = DepthNet(encoder, decoder)(torch.rand(2, 3, HEIGHT, WIDTH))
    assert len(outputs) == 4
    for s, output in enumerate(outputs):
        assert output.shape == (2, out_channels, HEIGHT // 2**s, WIDTH // 2**s)
        assert torch.isfinite(output).all()
    # Raw logits: nothing squashes them into (0, 1).
    assert any((o < 0).any() for o in outputs)


@pytest.mark.parametrize("kind", list(DECODERS))
def test_five_scales(encoders, kind):
    decoder = build_decoder(kind, encoders["resnet18"], 1, num_scales=5)
    with torch.no_grad():
        outputs = decoder(encoders["resnet18"](torch.rand(1, 3, HEIGHT, WIDTH)))
    assert [o.shape[-2:] for o in outputs] == [(HEIGHT // 2**s, WIDTH // 2**s) for s in range(5)]


@pytest.mark.parametrize("encoder_name", ENCODERS)
@pytest.mark.parametrize("kind", list(DECODERS))
def test_skip_routing_by_stride(encoders, encoder_name, kind):
    """Output scale s (stride 2^s) may only depend on encoder features of stride >= 2^s; a finer one must
    reach every scale at or below its stride (both decoders work deep-to-fine)."""
    encoder = encoders[encoder_name]
    torch.manual_seed(1)
    decoder = build_decoder(kind, encoder, 1).eval()
    torch.manual_seed(2)
    features = _random_features(encoder)
    with torch.no_grad():
        reference = decoder(features)
        for index, stride in enumerate(encoder.reductions[:-1]):
            perturbed = list(features)
            perturbed[index] = features[index] + torch.randn_like(features[index])
            outputs = decoder(perturbed)
            for s, (out, ref) in enumerate(zip(outputs, reference, strict=True)):
                changed = not torch.allclose(out, ref)
                assert changed == (2**s <= stride), (index, stride, s)


@pytest.mark.parametrize("encoder_name", ENCODERS)
@pytest.mark.parametrize("kind", list(DECODERS))
def test_gradients_reach_encoder_stem_from_every_scale(encoder_name, kind):
    torch.manual_seed(0)
    encoder = TimmEncoder(encoder_name)
    net = DepthNet(encoder, build_decoder(kind, encoder, 5))
    first_name, first_param = next(iter(encoder.model.named_parameters()))
    outputs = net(torch.rand(1, 3, HEIGHT, WIDTH))
    for s, output in enumerate(outputs):
        net.zero_grad(set_to_none=True)
        output.sum().backward(retain_graph=s < len(outputs) - 1)
        grad = first_param.grad
        assert grad is not None and torch.isfinite(grad).all(), (first_name, s)
        assert grad.abs().sum() > 0, (first_name, s)


@pytest.mark.parametrize("kind", list(DECODERS))
def test_stem_skip_gives_convnext_a_stride2_map_that_the_decoders_use(encoders, kind):
    torch.manual_seed(0)
    plain = encoders["convnext_atto"]
    encoder = TimmEncoder("convnext_atto", stem_skip=True, stem_channels=24)
    encoder.model.load_state_dict(plain.model.state_dict())
    assert encoder.reductions == [2, 4, 8, 16, 32] and encoder.channels == [24, 40, 80, 160, 320]
    image = torch.rand(1, 3, HEIGHT, WIDTH)
    features = encoder(image)
    assert features[0].shape == (1, 24, HEIGHT // 2, WIDTH // 2)
    with torch.no_grad():
        for ours, reference in zip(features[1:], plain(image), strict=True):
            torch.testing.assert_close(ours, reference)  # the backbone's maps are untouched
    # The finest output depends on the stem (the skip is wired into the decoder), the coarsest cannot.
    outputs = DepthNet(encoder, build_decoder(kind, encoder, 5))(image)
    stem_weight = encoder.stem[0].weight
    (finest_grad,) = torch.autograd.grad(outputs[0].sum(), stem_weight, retain_graph=True)
    assert finest_grad.abs().sum() > 0
    coarsest_grad = torch.autograd.grad(outputs[-1].sum(), stem_weight, allow_unused=True)[0]
    assert coarsest_grad is None or coarsest_grad.abs().sum() == 0


@pytest.mark.parametrize("kind", list(DECODERS))
@pytest.mark.parametrize("stem_skip", [False, True])
def test_image_skip_adds_a_full_resolution_map_that_only_the_finest_output_uses(encoders, kind, stem_skip):
    torch.manual_seed(0)
    encoder = TimmEncoder("convnext_atto", stem_skip=stem_skip, image_skip=True, image_channels=12)
    encoder.model.load_state_dict(encoders["convnext_atto"].model.state_dict())
    assert encoder.reductions == [1] + ([2] if stem_skip else []) + [4, 8, 16, 32]
    assert encoder.channels[0] == 12
    image = torch.rand(1, 3, HEIGHT, WIDTH)
    features = encoder(image)
    assert features[0].shape == (1, 12, HEIGHT, WIDTH)
    net = DepthNet(encoder, build_decoder(kind, encoder, 5))
    outputs = net(image)
    assert [tuple(o.shape) for o in outputs] == [(1, 5, HEIGHT // 2**s, WIDTH // 2**s) for s in range(4)]
    weight = encoder.image_map[0].weight
    (finest_grad,) = torch.autograd.grad(outputs[0].sum(), weight, retain_graph=True)
    assert finest_grad.abs().sum() > 0
    for coarser in outputs[1:]:
        grad = torch.autograd.grad(coarser.sum(), weight, retain_graph=True, allow_unused=True)[0]
        assert grad is None or grad.abs().sum() == 0
    with pytest.raises(ValueError, match="image_channels"):
        TimmEncoder("convnext_atto", image_skip=True, image_channels=0)


def test_stem_skip_is_ignored_where_the_backbone_has_a_stride2_map(encoders):
    encoder = TimmEncoder("resnet18", stem_skip=True)
    assert encoder.stem is None and encoder.reductions == encoders["resnet18"].reductions
    with pytest.raises(ValueError, match="stem_channels"):
        TimmEncoder("convnext_atto", stem_skip=True, stem_channels=0)


@pytest.mark.parametrize("encoder_name", ENCODERS)
def test_imagenet_normalisation_applied(encoders, encoder_name):
    encoder = encoders[encoder_name]
    raw = timm.create_model(encoder_name, features_only=True, pretrained=False).eval()
    raw.load_state_dict(encoder.model.state_dict())
    image = torch.rand(2, 3, HEIGHT, WIDTH)
    with torch.no_grad():
        ours = encoder(image)
        expected = raw((image - IMAGENET_MEAN) / IMAGENET_STD)
        unnormalised = raw(image)
    for a, b in zip(ours, expected, strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)
    assert not torch.allclose(ours[-1], unnormalised[-1], atol=1e-3)


def _save_full_model(name: str, path, seed: int = 123) -> dict[str, torch.Tensor]:
    torch.manual_seed(seed)
    state = timm.create_model(name, pretrained=False).state_dict()
    torch.save(state, path)
    return state


@pytest.mark.parametrize(
    ("name", "key_pairs"),
    [
        ("resnet18", [("conv1.weight", "conv1.weight"), ("layer4.1.conv2.weight", "layer4.1.conv2.weight")]),
        (
            "convnext_atto",
            [
                ("stem_0.weight", "stem.0.weight"),
                ("stages_3.blocks.1.conv_dw.weight", "stages.3.blocks.1.conv_dw.weight"),
            ],
        ),
    ],
)
def test_encoder_loads_local_weights(tmp_path, name, key_pairs):
    path = tmp_path / f"{name}.pth"
    saved = _save_full_model(name, path)
    torch.manual_seed(999)  # a different random init, so a silent failure to load would show
    loaded = TimmEncoder(name, pretrained=True, weights_path=str(path)).model.state_dict()
    for ours, theirs in key_pairs:
        torch.testing.assert_close(loaded[ours], saved[theirs], rtol=0, atol=0)
    # Every backbone tensor (all but the classifier head) comes from the file, in registration order.
    backbone = [v for k, v in saved.items() if not k.startswith(("fc.", "head."))]
    assert len(backbone) == len(loaded)
    for a, b in zip(loaded.values(), backbone, strict=True):
        assert torch.equal(a, b)


def test_pose_net_adapts_local_three_channel_weights(tmp_path):
    path = tmp_path / "resnet18.pth"
    saved = _save_full_model("resnet18", path)
    pose = PoseNet(pretrained=True, weights_path=path)
    first = pose.encoder.conv1.weight
    assert first.shape == (64, 6, 7, 7)
    # timm spreads the 3-channel filters over both images, halving them so the response scale is kept.
    torch.testing.assert_close(first[:, :3] + first[:, 3:], saved["conv1.weight"])
    torch.testing.assert_close(pose.encoder.layer3[0].conv1.weight, saved["layer3.0.conv1.weight"])


def test_missing_weights_file_names_path(tmp_path):
    missing = tmp_path / "does_not_exist.pth"
    with pytest.raises(FileNotFoundError, match="does_not_exist.pth"):
        TimmEncoder("resnet18", pretrained=True, weights_path=str(missing))
    with pytest.raises(FileNotFoundError, match="does_not_exist.pth"):
        PoseNet(pretrained=True, weights_path=str(missing))
    with pytest.raises(ValueError, match="pretrained=False"):
        TimmEncoder("resnet18", pretrained=False, weights_path=str(missing))
    with pytest.raises(ValueError, match="unknown timm"):
        TimmEncoder("not_a_model")


@pytest.fixture(scope="module")
def pose_net() -> PoseNet:
    torch.manual_seed(0)
    return PoseNet().eval()


def test_pose_net_shapes_small_and_order_sensitive(pose_net):
    torch.manual_seed(3)
    a, b = torch.rand(2, 3, HEIGHT, WIDTH), torch.rand(2, 3, HEIGHT, WIDTH)
    with torch.no_grad():
        axisangle, translation = pose_net(a, b)
        axisangle_swapped, translation_swapped = pose_net(b, a)
    assert axisangle.shape == (2, 3) and translation.shape == (2, 3)
    assert axisangle.abs().max() < 1e-3 and translation.abs().max() < 1e-3
    assert (axisangle.abs().max() > 0) and (translation.abs().max() > 0)
    forward = torch.cat([axisangle, translation], dim=1)
    swapped = torch.cat([axisangle_swapped, translation_swapped], dim=1)
    assert (forward - swapped).abs().max() > 1e-3 * forward.abs().max()


def test_pose_net_trains():
    """The output head and the 6-channel stem both receive gradients."""
    net = PoseNet()
    axisangle, translation = net(torch.rand(1, 3, HEIGHT, WIDTH), torch.rand(1, 3, HEIGHT, WIDTH))
    (axisangle.sum() + translation.sum()).backward()
    for param in (net.encoder.conv1.weight, net.head[0].weight, net.head[-1].weight):
        assert param.grad is not None and param.grad.abs().sum() > 0


@pytest.mark.parametrize(
    ("bad", "match"),
    [
        (torch.rand(3, HEIGHT, WIDTH), r"\(B, 3, H, W\)"),
        (torch.rand(1, 4, HEIGHT, WIDTH), r"\(B, 3, H, W\)"),
        (torch.rand(1, 3, 70, WIDTH), "multiples of 32"),
        (torch.rand(1, 3, HEIGHT, 100), "multiples of 32"),
    ],
)
def test_bad_image_shapes_raise(encoders, pose_net, bad, match):
    with pytest.raises(ValueError, match=match):
        encoders["resnet18"](bad)
    with pytest.raises(ValueError, match=match):
        pose_net(bad, bad)


def test_bad_inputs_raise(encoders, pose_net):
    with pytest.raises(TypeError, match="floating"):
        encoders["resnet18"](torch.zeros(1, 3, HEIGHT, WIDTH, dtype=torch.uint8))
    with pytest.raises(ValueError, match="same shape"):
        pose_net(torch.rand(1, 3, HEIGHT, WIDTH), torch.rand(1, 3, HEIGHT, 2 * WIDTH))
    with pytest.raises(ValueError, match="md2.*hrdepth|hrdepth.*md2"):
        build_decoder("unet", encoders["resnet18"], 1)
    encoder = encoders["convnext_atto"]
    features = encoder(torch.rand(1, 3, HEIGHT, WIDTH))
    for cls in DECODERS.values():
        decoder = cls(encoder.channels, encoder.reductions, 1)
        with pytest.raises(ValueError, match="expected 4 encoder features"):
            decoder(features[1:])
        with pytest.raises(ValueError, match=r"features\[1\]"):
            decoder([features[0], features[1][:, :10], *features[2:]])
        with pytest.raises(ValueError, match="at least 64x64"):
            decoder(encoder(torch.rand(1, 3, 32, 64)))
    with pytest.raises(ValueError, match="stride 32"):
        MD2Decoder([8, 16], [2, 4], 1)
    with pytest.raises(ValueError, match="consecutive"):
        HRDepthDecoder([8, 16, 32], [4, 16, 32], 1)
    with pytest.raises(ValueError, match="num_scales"):
        MD2Decoder(encoder.channels, encoder.reductions, 1, num_scales=6)


def test_fse_block():
    torch.manual_seed(0)
    block = FeatureFusionSE(48, 20)
    x = torch.randn(2, 48, 5, 7) * 3
    weights = block.channel_weights(x)
    assert weights.shape == (2, 48)
    assert (weights > 0).all() and (weights < 1).all()
    out = block(x)
    assert out.shape == (2, 20, 5, 7) and (out >= 0).all()
    # With both FC layers zeroed every channel weight is sigmoid(0) = 1/2; the rest is a 1x1 conv + ReLU.
    with torch.no_grad():
        for fc in (block.squeeze, block.excite):
            fc.weight.zero_()
            fc.bias.zero_()
        expected = torch.einsum("oc,bchw->bohw", block.project.weight[:, :, 0, 0], 0.5 * x)
        expected = F.relu(expected + block.project.bias.view(1, -1, 1, 1))
        torch.testing.assert_close(block.channel_weights(x), torch.full((2, 48), 0.5))
        torch.testing.assert_close(block(x), expected)
    assert block.squeeze.out_features == 3  # 48 / 16


def test_hrdepth_structure(encoders):
    for name, num_synth in [("convnext_atto", 1), ("resnet18", 0)]:
        decoder = build_decoder("hrdepth", encoders[name], 1)
        assert len(decoder.synthesis) == num_synth
        # The four nodes of the deepest path (X31, X22, X13, X04) fuse with fSE.
        assert sum(isinstance(m, FeatureFusionSE) for m in decoder.modules()) == 4


def test_hrdepth_outputs_come_from_deepest_path_nodes(encoders):
    """Scale s >= 1 is read from the fSE node X[s-1][5-s]: it receives gradient from that scale, while the
    finer diagonal nodes do not."""
    encoder = encoders["resnet18"]
    decoder = build_decoder("hrdepth", encoder, 1)
    features = _random_features(encoder)
    outputs = decoder(features)
    diagonal = {s: decoder.fusions[f"{s - 1}_{5 - s}"] for s in range(1, 5)}
    for s in range(1, 4):
        decoder.zero_grad(set_to_none=True)
        outputs[s].sum().backward(retain_graph=True)
        for t, node in diagonal.items():
            grad = node.project.weight.grad
            reached = grad is not None and grad.abs().sum() > 0
            assert reached == (t >= s), (s, t)


def test_pose_output_scales_multiply_rotation_and_translation_separately():
    from mixdepth.networks import PoseNet

    images = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(0)), torch.rand(2, 3, 64, 64)
    torch.manual_seed(0)
    default = PoseNet().eval()
    torch.manual_seed(0)
    scaled = PoseNet(rotation_scale=0.01, translation_scale=0.75).eval()
    with torch.no_grad():
        (r0, t0), (r1, t1) = default(*images), scaled(*images)
    torch.testing.assert_close(r1, r0)
    torch.testing.assert_close(t1, 75.0 * t0)
    with pytest.raises(ValueError, match="translation_scale"):
        PoseNet(translation_scale=0.0)


def test_separate_alpha_decoder_shares_only_the_encoder(tmp_path):
    """system.alpha_decoder=separate: the mixture's five channels, alpha (channel 4) from a decoder of its own, so
    alpha's gradient reaches the encoder and its own decoder but not the depth decoder, and the other channels'
    not alpha's decoder; the state round-trips; a baseline is refused."""
    from hydra.errors import InstantiationException
    from hydra.utils import instantiate

    from mixdepth.config import compose_config

    tiny = ["encoder=convnext_atto", "data.height=64", "data.width=96"]
    cfg = compose_config("train", [*tiny, "model=mixture", "system.alpha_decoder=separate"], tmp_path)
    torch.manual_seed(0)
    system = instantiate(cfg.system)
    net = system.depth_net
    assert [conv.out_channels for conv in net.decoder.output_convs] == [4] * 4
    assert [conv.out_channels for conv in net.last_channel_decoder.output_convs] == [1] * 4
    outputs = net(torch.rand(1, 3, 64, 96))
    assert [tuple(o.shape[:2]) for o in outputs] == [(1, 5)] * 4
    outputs[0][:, 4].sum().backward()
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in net.decoder.parameters())
    assert any(p.grad is not None and p.grad.abs().max() > 0 for p in net.last_channel_decoder.parameters())
    assert any(p.grad is not None and p.grad.abs().max() > 0 for p in net.encoder.parameters())
    net.zero_grad(set_to_none=True)
    outputs = net(torch.rand(1, 3, 64, 96))
    outputs[0][:, :4].sum().backward()
    assert all(p.grad is None or p.grad.abs().max() == 0 for p in net.last_channel_decoder.parameters())
    rebuilt = instantiate(cfg.system)
    rebuilt.load_state_dict(system.state_dict())  # strict: the same modules by name
    shared = instantiate(compose_config("train", [*tiny, "model=mixture"], tmp_path).system)
    assert shared.depth_net.last_channel_decoder is None
    assert [conv.out_channels for conv in shared.depth_net.decoder.output_convs] == [5] * 4
    for overrides in (["model=baseline", "system.alpha_decoder=separate"], ["system.alpha_decoder=own"]):
        with pytest.raises(InstantiationException, match="alpha_decoder"):
            instantiate(compose_config("train", [*tiny, *overrides], tmp_path).system)
