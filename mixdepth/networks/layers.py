"""Small building blocks and input checks shared by the depth and pose networks."""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

# ImageNet statistics used by every timm ImageNet checkpoint we rely on.
IMAGENET_MEAN: tuple[float, float, float] = (0.485, 0.456, 0.406)
IMAGENET_STD: tuple[float, float, float] = (0.229, 0.224, 0.225)

# Every encoder must reach this total stride: both decoders have five levels (strides 1..16 after upsampling).
DEEPEST_REDUCTION = 32


def conv3x3(in_channels: int, out_channels: int) -> nn.Conv2d:
    """3x3 convolution with reflection padding, keeping the spatial size.

    Reflection rather than zero padding avoids dark borders in predicted disparity maps.
    """
    return nn.Conv2d(in_channels, out_channels, kernel_size=3, padding=1, padding_mode="reflect")


class ConvELU(nn.Module):
    """Reflect-padded 3x3 convolution followed by ELU: (B, C_in, H, W) -> (B, C_out, H, W)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = conv3x3(in_channels, out_channels)
        self.act = nn.ELU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv(x))


def upsample2x(x: torch.Tensor) -> torch.Tensor:
    """Nearest-neighbour x2 upsampling: (B, C, H, W) -> (B, C, 2H, 2W)."""
    return F.interpolate(x, scale_factor=2.0, mode="nearest")


def imagenet_normalize(image: torch.Tensor) -> torch.Tensor:
    """Map an image in [0, 1] to ImageNet-standardised values: (B, 3, H, W) -> (B, 3, H, W)."""
    mean = image.new_tensor(IMAGENET_MEAN).view(1, 3, 1, 1)
    std = image.new_tensor(IMAGENET_STD).view(1, 3, 1, 1)
    return (image - mean) / std


def check_image(image: object, name: str = "image", multiple: int = DEEPEST_REDUCTION) -> None:
    """Raise if ``image`` is not a float tensor of shape (B, 3, H, W) with H, W multiples of ``multiple``."""
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor of shape (B, 3, H, W), got {type(image).__name__}")
    if image.ndim != 4 or image.shape[1] != 3:
        raise ValueError(f"{name} must have shape (B, 3, H, W), got {tuple(image.shape)}")
    if not image.is_floating_point():
        raise TypeError(f"{name} must be a floating-point tensor with values in [0, 1], got dtype {image.dtype}")
    height, width = image.shape[-2:]
    if height == 0 or width == 0 or height % multiple or width % multiple:
        raise ValueError(
            f"{name} height and width must be positive multiples of {multiple} (the encoder's total stride), "
            f"got H={height}, W={width}; resize or crop the input, e.g. to 192x640"
        )


def check_encoder_spec(channels: Sequence[int], reductions: Sequence[int]) -> None:
    """Validate encoder feature channels and strides given to a decoder.

    Strides must be strictly increasing powers of two ending at 32 (e.g. ConvNeXt ``[4, 8, 16, 32]``, ResNet
    ``[2, 4, 8, 16, 32]``); a leading stride 1 is the encoder's full-resolution image map (``image_skip``).
    """
    channels, reductions = list(channels), list(reductions)
    if len(channels) == 0 or len(channels) != len(reductions):
        raise ValueError(
            "encoder_channels and encoder_reductions must be non-empty and of equal length, "
            f"got {channels} and {reductions}"
        )
    if any(not isinstance(c, int) or c <= 0 for c in channels):
        raise ValueError(f"encoder_channels must be positive integers, got {channels}")
    for r in reductions:
        if not isinstance(r, int) or r < 1 or r & (r - 1):
            raise ValueError(f"encoder_reductions must be powers of two, got {reductions}")
    if any(b <= a for a, b in zip(reductions, reductions[1:], strict=False)):
        raise ValueError(f"encoder_reductions must be strictly increasing, got {reductions}")
    if reductions[-1] != DEEPEST_REDUCTION:
        raise ValueError(
            f"the deepest encoder feature must have stride {DEEPEST_REDUCTION}, got encoder_reductions={reductions}"
        )


def check_features(features: object, channels: Sequence[int], reductions: Sequence[int]) -> None:
    """Check encoder features against the declared channels and strides.

    Args:
        features: list of tensors, item i of shape (B, channels[i], H / reductions[i], W / reductions[i]).
        channels: channel count per feature.
        reductions: stride per feature (relative to the input image).
    """
    if not isinstance(features, list | tuple) or not all(isinstance(f, torch.Tensor) for f in features):
        raise TypeError(f"features must be a list of tensors, got {type(features).__name__}")
    if len(features) != len(channels):
        raise ValueError(f"expected {len(channels)} encoder features (strides {list(reductions)}), got {len(features)}")
    deepest = features[-1]
    if deepest.ndim != 4:
        raise ValueError(f"features must be 4-D (B, C, h, w), got deepest of shape {tuple(deepest.shape)}")
    if deepest.shape[-2] < 2 or deepest.shape[-1] < 2:
        raise ValueError(
            f"the stride-{reductions[-1]} feature is {tuple(deepest.shape[-2:])}; reflection padding needs at "
            f"least 2x2, i.e. input images of at least {2 * reductions[-1]}x{2 * reductions[-1]}"
        )
    batch, deep_h, deep_w = deepest.shape[0], deepest.shape[-2], deepest.shape[-1]
    for i, (feature, c, r) in enumerate(zip(features, channels, reductions, strict=True)):
        scale = reductions[-1] // r
        expected = (batch, c, deep_h * scale, deep_w * scale)
        if tuple(feature.shape) != expected:
            raise ValueError(
                f"features[{i}] (stride {r}) should have shape {expected} given the deepest feature "
                f"{tuple(deepest.shape)}, got {tuple(feature.shape)}"
            )
