"""Feature encoders built from timm backbones."""

from __future__ import annotations

import os
from typing import Any

import timm
import torch
from torch import nn

from mixdepth.networks.layers import DEEPEST_REDUCTION, check_image, imagenet_normalize


def create_feature_model(
    name: str,
    pretrained: bool = False,
    weights_path: str | os.PathLike[str] | None = None,
    in_chans: int = 3,
    **timm_kwargs: Any,
) -> nn.Module:
    """Build a timm backbone in ``features_only`` mode, optionally from a local weights file.

    Args:
        name: timm architecture name, e.g. ``"convnext_base"`` or ``"resnet18"``.
        pretrained: load ImageNet weights. With ``weights_path`` they come from that file, otherwise from the
            Hugging Face hub (needs internet access).
        weights_path: local checkpoint of the *full* timm classification model (a ``state_dict`` saved with
            ``torch.save`` or a ``.safetensors`` file, as distributed by timm). Only allowed with
            ``pretrained=True``. When ``in_chans != 3``, timm adapts the first convolution of the 3-channel
            checkpoint itself.
        in_chans: number of input channels.
        **timm_kwargs: forwarded to ``timm.create_model``.

    Returns:
        The timm ``features_only`` module; its ``feature_info`` gives channels and strides.

    Raises:
        FileNotFoundError: ``weights_path`` does not name an existing file.
        ValueError: ``weights_path`` given with ``pretrained=False``, or an unknown architecture.
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty timm model name, got {name!r}")
    if weights_path is not None and not pretrained:
        raise ValueError(f"weights_path={str(weights_path)!r} was given but pretrained=False; set pretrained=True")
    if not timm.is_model(name):
        raise ValueError(f"unknown timm architecture name={name!r}")
    kwargs: dict[str, Any] = dict(timm_kwargs)
    if pretrained and weights_path is not None:
        weights_path = os.fspath(weights_path)
        if not os.path.isfile(weights_path):
            raise FileNotFoundError(f"pretrained weights file not found: {weights_path}")
        kwargs["pretrained_cfg_overlay"] = dict(file=weights_path)
    return timm.create_model(name, features_only=True, pretrained=pretrained, in_chans=in_chans, **kwargs)


class TimmEncoder(nn.Module):
    """Multi-scale image encoder wrapping a timm backbone.

    ImageNet mean/std normalisation happens inside ``forward``, so the input is an image in [0, 1].

    Args:
        name: timm architecture, e.g. ``"convnext_base"`` (4 maps, strides 4, 8, 16, 32) or ``"resnet18"``
            (5 maps, strides 2, 4, 8, 16, 32).
        pretrained: load ImageNet weights (see :func:`create_feature_model`).
        weights_path: local weights file for ``pretrained=True``; ``None`` downloads from the hub.
        stem_skip: for a backbone whose shallowest map has stride 4 (ConvNeXt), add a stride-2 map from a small
            convolution of the image (``stem_channels``, trained from scratch even with pretrained weights), so that
            the decoders get the stride-2 skip a ResNet provides. Without it the decoders' two finest levels see
            nothing finer than stride 4, and depth and alpha cannot follow an image edge to the pixel. Ignored
            (no extra map) for a backbone that has a stride-2 map.
        stem_channels: width of that map.
        image_skip: add a stride-1 map, two 3x3 convolutions of the image at full resolution (``image_channels``,
            trained from scratch), that the decoders concatenate at their last, full-resolution level. Every other
            map is at least stride 2 (stride 4 for ConvNeXt), so without it the full-resolution output must place
            a depth step between the pixels of a coarser grid from features that do not see where the image edge
            is.
        image_channels: width of that map.

    Attributes:
        channels: channel count of each returned feature map, shallowest first.
        reductions: stride of each returned feature map relative to the input, shallowest first.

    Shape:
        - Input: (B, 3, H, W), values in [0, 1], H and W multiples of 32.
        - Output: list, item i of shape (B, channels[i], H / reductions[i], W / reductions[i]).
    """

    def __init__(
        self,
        name: str,
        pretrained: bool = False,
        weights_path: str | None = None,
        stem_skip: bool = False,
        stem_channels: int = 32,
        image_skip: bool = False,
        image_channels: int = 16,
    ) -> None:
        super().__init__()
        self.name = name
        self.model = create_feature_model(name, pretrained=pretrained, weights_path=weights_path)
        self.channels: list[int] = list(self.model.feature_info.channels())
        self.reductions: list[int] = list(self.model.feature_info.reduction())
        if self.reductions[-1] != DEEPEST_REDUCTION:
            raise ValueError(
                f"encoder {name!r} has feature strides {self.reductions}; the decoders need the deepest at "
                f"{DEEPEST_REDUCTION}"
            )
        if not isinstance(stem_channels, int) or stem_channels <= 0:
            raise ValueError(f"stem_channels must be a positive integer, got {stem_channels!r}")
        self.stem: nn.Module | None = None
        if stem_skip and self.reductions[0] == 4:
            self.stem = nn.Sequential(
                nn.Conv2d(3, stem_channels, kernel_size=3, stride=2, padding=1, padding_mode="reflect"),
                nn.ELU(inplace=True),
                nn.Conv2d(stem_channels, stem_channels, kernel_size=3, padding=1, padding_mode="reflect"),
                nn.ELU(inplace=True),
            )
            self.channels.insert(0, stem_channels)
            self.reductions.insert(0, 2)
        if not isinstance(image_channels, int) or image_channels <= 0:
            raise ValueError(f"image_channels must be a positive integer, got {image_channels!r}")
        self.image_map: nn.Module | None = None
        if image_skip:
            self.image_map = nn.Sequential(
                nn.Conv2d(3, image_channels, kernel_size=3, padding=1, padding_mode="reflect"),
                nn.ELU(inplace=True),
                nn.Conv2d(image_channels, image_channels, kernel_size=3, padding=1, padding_mode="reflect"),
                nn.ELU(inplace=True),
            )
            self.channels.insert(0, image_channels)
            self.reductions.insert(0, 1)

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        check_image(image, "image")
        normalized = imagenet_normalize(image)
        features = list(self.model(normalized))
        if self.stem is not None:
            features.insert(0, self.stem(normalized))
        if self.image_map is not None:
            features.insert(0, self.image_map(normalized))
        return features
