"""HR-Depth style decoder (Lyu et al., AAAI 2021), written from the paper's description.

The decoder is a nested (UNet++-like) grid of nodes ``X[i][j]``. Row ``i`` works at stride ``2^(i+1)`` of the input
(strides 2, 4, 8, 16, 32), column 0 holds the encoder features, and every other node ``X[i][j]`` aggregates

- the upsampled next-deeper node ``X[i+1][j-1]`` (3x3 conv + ELU to the row width, then x2 nearest upsampling),
- all earlier nodes of its own row ``X[i][0] .. X[i][j-1]`` (dense skips).

Nodes on the deepest path, i.e. the anti-diagonal ``i + j = 4`` (``X[3][1], X[2][2], X[1][3], X[0][4]``), which carry
the stride-32 information up to full resolution, fuse their inputs with a feature-fusion squeeze-excitation block
(:class:`FeatureFusionSE`); the other nodes use a 3x3 conv + ELU. A last level upsamples ``X[0][4]`` to the input
resolution. Outputs: scale 0 from that last level, scale ``s >= 1`` from the diagonal node at stride ``2^s``.

Encoders without a stride-2 feature (ConvNeXt starts at stride 4) get one synthesised: the shallowest feature is
upsampled x2 (nearest) and passed through a 3x3 conv + ELU. This keeps the grid identical for both encoder families
at the cost of one cheap convolution; the synthesised node carries no new image detail, the finest real detail then
comes from the stride-4 feature. A stride-1 encoder map (the encoder's ``image_skip``) is concatenated at the last
level, after its upsampling.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from mixdepth.networks.layers import ConvELU, check_encoder_spec, check_features, conv3x3, upsample2x
from mixdepth.networks.md2_decoder import DEFAULT_DECODER_CHANNELS

NUM_ROWS = 5  # grid rows at strides 2, 4, 8, 16, 32


class FeatureFusionSE(nn.Module):
    """Feature-fusion squeeze-excitation ("fSE") block of HR-Depth.

    Channel weights ``w = sigmoid(FC2(ReLU(FC1(GAP(x)))))`` with ``FC1: C -> C/reduction`` and ``FC2`` back to ``C``
    reweight the (already concatenated) input, which a 1x1 conv + ReLU then projects to ``out_channels``.

    Args:
        in_channels: channels ``C`` of the concatenated input.
        out_channels: channels of the output.
        reduction: squeeze ratio of the hidden FC layer (at least one hidden unit is kept).

    Shape:
        - Input: (B, C, H, W).
        - Output: (B, out_channels, H, W).
    """

    def __init__(self, in_channels: int, out_channels: int, reduction: int = 16) -> None:
        super().__init__()
        if in_channels <= 0 or out_channels <= 0 or reduction <= 0:
            raise ValueError(
                f"in_channels, out_channels and reduction must be positive, got {in_channels}, {out_channels}, "
                f"{reduction}"
            )
        hidden = max(in_channels // reduction, 1)
        self.in_channels = in_channels
        self.squeeze = nn.Linear(in_channels, hidden)
        self.excite = nn.Linear(hidden, in_channels)
        self.project = nn.Conv2d(in_channels, out_channels, kernel_size=1)

    def channel_weights(self, x: torch.Tensor) -> torch.Tensor:
        """Per-channel weights in (0, 1): (B, C, H, W) -> (B, C)."""
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"x must have shape (B, {self.in_channels}, H, W), got {tuple(x.shape)}")
        pooled = x.mean(dim=(2, 3))
        return torch.sigmoid(self.excite(torch.relu(self.squeeze(pooled))))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weights = self.channel_weights(x)
        return torch.relu(self.project(x * weights[:, :, None, None]))


class HRDepthDecoder(nn.Module):
    """HR-Depth style nested decoder producing raw (pre-activation) outputs at several scales.

    See the module docstring for the grid layout and the stride-2 synthesis used with 4-stage encoders.

    Args:
        encoder_channels: channels of each encoder feature, shallowest first.
        encoder_reductions: stride of each encoder feature: consecutive powers of two ending at 32
            (``[2, 4, 8, 16, 32]`` or ``[4, 8, 16, 32]``; missing shallow strides are synthesised).
        out_channels: channels of each output (1 for a plain disparity, 5 for the mixture).
        num_scales: number of output scales, 1..5; output ``s`` has stride ``2^s``.
        decoder_channels: width of the stride-1 level and of grid rows at strides 2..16.
        se_reduction: squeeze ratio of the fSE blocks.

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
        se_reduction: int = 16,
    ) -> None:
        super().__init__()
        check_encoder_spec(encoder_channels, encoder_reductions)
        # A stride-1 map skips the grid (whose finest row is stride 2) and joins the last level.
        self.full_resolution_channels = encoder_channels[0] if encoder_reductions[0] == 1 else 0
        self.encoder_channels = list(encoder_channels)
        self.encoder_reductions = list(encoder_reductions)
        grid_start = 1 if self.full_resolution_channels else 0
        encoder_channels, reductions = list(encoder_channels)[grid_start:], list(encoder_reductions)[grid_start:]
        expected = [2**k for k in range(reductions[0].bit_length() - 1, NUM_ROWS + 1)]
        if reductions != expected:
            raise ValueError(
                f"encoder_reductions must be consecutive powers of two ending at 32, got {reductions} "
                f"(expected {expected})"
            )
        decoder_channels = list(decoder_channels)
        if len(decoder_channels) != 5 or any(c <= 0 for c in decoder_channels):
            raise ValueError(f"decoder_channels must be 5 positive integers, got {decoder_channels}")
        if not isinstance(out_channels, int) or out_channels <= 0:
            raise ValueError(f"out_channels must be a positive integer, got {out_channels!r}")
        if not isinstance(num_scales, int) or not 1 <= num_scales <= 5:
            raise ValueError(f"num_scales must be an integer in [1, 5], got {num_scales!r}")
        self.out_channels = out_channels
        self.num_scales = num_scales

        # Row i (stride 2^(i+1)) width; the stride-32 row only ever holds the encoder feature.
        row_width = decoder_channels[1:] + [encoder_channels[-1]]
        self.num_synthesised = NUM_ROWS - len(reductions)
        # Synthesised rows, built from the coarsest missing one down to stride 2.
        self.synthesis = nn.ModuleList()
        in_channels = encoder_channels[0]
        for row in reversed(range(self.num_synthesised)):
            self.synthesis.append(ConvELU(in_channels, row_width[row]))
            in_channels = row_width[row]
        column0 = [row_width[row] for row in range(self.num_synthesised)] + encoder_channels

        self.up_convs = nn.ModuleDict()
        self.fusions = nn.ModuleDict()
        for j in range(1, NUM_ROWS):
            for i in range(NUM_ROWS - j):
                deeper = column0[i + 1] if j == 1 else row_width[i + 1]
                self.up_convs[f"{i}_{j}"] = ConvELU(deeper, row_width[i])
                fused_in = column0[i] + (j - 1) * row_width[i] + row_width[i]
                if i + j == NUM_ROWS - 1:
                    self.fusions[f"{i}_{j}"] = FeatureFusionSE(fused_in, row_width[i], se_reduction)
                else:
                    self.fusions[f"{i}_{j}"] = ConvELU(fused_in, row_width[i])
        self.final_pre = ConvELU(row_width[0], decoder_channels[0])
        self.final_post = ConvELU(decoder_channels[0] + self.full_resolution_channels, decoder_channels[0])
        self.output_convs = nn.ModuleList(conv3x3(decoder_channels[s], out_channels) for s in range(num_scales))

    def forward(self, features: list[torch.Tensor]) -> list[torch.Tensor]:
        check_features(features, self.encoder_channels, self.encoder_reductions)
        full_resolution = features[0] if self.full_resolution_channels else None
        features = features[1:] if self.full_resolution_channels else features
        synthesised: list[torch.Tensor] = []
        x = features[0]
        for conv in self.synthesis:
            x = conv(upsample2x(x))
            synthesised.insert(0, x)
        grid: list[list[torch.Tensor]] = [[f] for f in synthesised + list(features)]
        for j in range(1, NUM_ROWS):
            for i in range(NUM_ROWS - j):
                key = f"{i}_{j}"
                up = upsample2x(self.up_convs[key](grid[i + 1][j - 1]))
                grid[i].append(self.fusions[key](torch.cat([*grid[i], up], dim=1)))

        outputs: list[torch.Tensor] = []
        for s in range(self.num_scales):
            if s == 0:
                x = upsample2x(self.final_pre(grid[0][NUM_ROWS - 1]))
                node = self.final_post(x if full_resolution is None else torch.cat([x, full_resolution], dim=1))
            else:
                # Diagonal node at stride 2^s: row s-1, column NUM_ROWS - s.
                node = grid[s - 1][NUM_ROWS - s]
            outputs.append(self.output_convs[s](node))
        return outputs
