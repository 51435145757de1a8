"""Monodepth2-style U-Net disparity decoder."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mixdepth.networks.layers import ConvELU, check_encoder_spec, check_features, conv3x3, upsample2x

DEFAULT_DECODER_CHANNELS: tuple[int, ...] = (16, 32, 64, 128, 256)


class MD2Decoder(nn.Module):
    """Monodepth2-style decoder producing raw (pre-activation) outputs at several scales.

    Decoder level ``i`` (``i = 4 .. 0``) works at stride ``2^i`` of the input image: it applies a 3x3 conv + ELU to
    the previous (coarser) level, upsamples x2 (nearest), concatenates the encoder feature of stride ``2^i`` when
    the encoder has one, and applies a second 3x3 conv + ELU. Level 4 starts from the deepest (stride-32) encoder
    feature. Skips are matched by stride, so a 4-stage ConvNeXt (strides 4..32) simply has no skip at stride 2,
    while a 5-stage ResNet (strides 2..32) does.

    Args:
        encoder_channels: channels of each encoder feature, shallowest first.
        encoder_reductions: stride of each encoder feature; must end at 32.
        out_channels: channels of each output (1 for a plain disparity, 5 for the mixture).
        num_scales: number of output scales, 1..5; output ``s`` has stride ``2^s``.
        decoder_channels: width of decoder levels 0..4 (strides 1..16).

    Shape:
        - Input: list of features as returned by :class:`~mixdepth.networks.encoder.TimmEncoder`.
        - Output: list of ``num_scales`` tensors; item ``s`` is (B, out_channels, H / 2^s, W / 2^s), where
          (H, W) is the input image size. Raw logits: no activation is applied.
    """

    def __init__(
        self,
        encoder_channels: Sequence[int],
        encoder_reductions: Sequence[int],
        out_channels: int,
        num_scales: int = 4,
        decoder_channels: Sequence[int] = DEFAULT_DECODER_CHANNELS,
    ) -> None:
        super().__init__()
        check_encoder_spec(encoder_channels, encoder_reductions)
        decoder_channels = list(decoder_channels)
        if len(decoder_channels) != 5 or any(c <= 0 for c in decoder_channels):
            raise ValueError(f"decoder_channels must be 5 positive integers, got {decoder_channels}")
        if not isinstance(out_channels, int) or out_channels <= 0:
            raise ValueError(f"out_channels must be a positive integer, got {out_channels!r}")
        if not isinstance(num_scales, int) or not 1 <= num_scales <= len(decoder_channels):
            raise ValueError(f"num_scales must be an integer in [1, {len(decoder_channels)}], got {num_scales!r}")
        self.encoder_channels = list(encoder_channels)
        self.encoder_reductions = list(encoder_reductions)
        self.out_channels = out_channels
        self.num_scales = num_scales

        # Skips are all features but the deepest, which is the decoder's starting point.
        self._skip_index = {r: i for i, r in enumerate(self.encoder_reductions[:-1])}

        self.pre_upsample = nn.ModuleList()
        self.post_upsample = nn.ModuleList()
        in_channels = self.encoder_channels[-1]
        for level in reversed(range(len(decoder_channels))):
            width = decoder_channels[level]
            self.pre_upsample.append(ConvELU(in_channels, width))
            skip = self._skip_index.get(2**level)
            skip_channels = self.encoder_channels[skip] if skip is not None else 0
            self.post_upsample.append(ConvELU(width + skip_channels, width))
            in_channels = width
        # Index 0 of the ModuleLists is level 4; keep the output heads indexed by scale.
        self.output_convs = nn.ModuleList(conv3x3(decoder_channels[s], out_channels) for s in range(num_scales))

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        check_features(features, self.encoder_channels, self.encoder_reductions)
        num_levels = len(self.pre_upsample)
        outputs: list[torch.Tensor | None] = [None] * self.num_scales
        x = features[-1]
        for step, (pre, post) in enumerate(zip(self.pre_upsample, self.post_upsample, strict=True)):
            level = num_levels - 1 - step
            x = upsample2x(pre(x))
            skip = self._skip_index.get(2**level)
            if skip is not None:
                x = torch.cat([x, features[skip]], dim=1)
            x = post(x)
            if level < self.num_scales:
                outputs[level] = self.output_convs[level](x)
        return outputs  # type: ignore[return-value]
