"""Depth network: encoder plus disparity decoder."""

from __future__ import annotations

import torch
from torch import nn

from mixdepth.networks.encoder import TimmEncoder
from mixdepth.networks.hrdepth_decoder import HRDepthDecoder
from mixdepth.networks.md2_decoder import MD2Decoder

DECODER_KINDS: dict[str, type[nn.Module]] = {"md2": MD2Decoder, "hrdepth": HRDepthDecoder}


def build_decoder(kind: str, encoder: TimmEncoder, out_channels: int, num_scales: int = 4) -> nn.Module:
    """Build a decoder matching ``encoder``'s feature channels and strides.

    Args:
        kind: ``"md2"`` (:class:`MD2Decoder`) or ``"hrdepth"`` (:class:`HRDepthDecoder`).
        encoder: the encoder whose ``.channels`` and ``.reductions`` the decoder consumes.
        out_channels: channels per output scale (1 for a plain disparity, 5 for the mixture).
        num_scales: number of output scales.

    Raises:
        ValueError: unknown ``kind``.
    """
    if kind not in DECODER_KINDS:
        raise ValueError(f"unknown decoder kind={kind!r}; valid kinds: {sorted(DECODER_KINDS)}")
    if not isinstance(encoder, TimmEncoder):
        raise TypeError(f"encoder must be a TimmEncoder, got {type(encoder).__name__}")
    return DECODER_KINDS[kind](encoder.channels, encoder.reductions, out_channels, num_scales)


class DepthNet(nn.Module):
    """Encoder followed by a multi-scale decoder, and optionally a second decoder for the last output channel.

    Args:
        encoder: a :class:`TimmEncoder`.
        decoder: a decoder built for that encoder (see :func:`build_decoder`).
        last_channel_decoder: ``None``, or a decoder with one output channel whose outputs are appended to
            ``decoder``'s at every scale (a mixture's alpha with a decoder of its own, sharing only the encoder).

    Shape:
        - Input: (B, 3, H, W) image in [0, 1], H and W multiples of 32.
        - Output: list of raw outputs, item ``s`` of shape (B, out_channels, H / 2^s, W / 2^s); with
          ``last_channel_decoder``, ``out_channels`` is ``decoder``'s plus one.
    """

    def __init__(self, encoder: TimmEncoder, decoder: nn.Module, last_channel_decoder: nn.Module | None = None) -> None:
        super().__init__()
        self.encoder = encoder
        self.decoder = decoder
        self.last_channel_decoder = last_channel_decoder

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        features = self.encoder(image)
        outputs = self.decoder(features)
        if self.last_channel_decoder is None:
            return outputs
        last = self.last_channel_decoder(features)
        return [torch.cat([output, extra], dim=1) for output, extra in zip(outputs, last, strict=True)]
