"""Relative camera pose network."""

from __future__ import annotations

import os

import torch
from torch import nn

from mixdepth.networks.correlation import CorrelationPoseEncoder
from mixdepth.networks.encoder import create_feature_model
from mixdepth.networks.layers import check_image, imagenet_normalize

# Monodepth2 scales the raw pose output so that a freshly initialised network predicts near-identity motion.
POSE_OUTPUT_SCALE = 0.01
# Translation per unit raw output, as a share of the depth training starts from (translation_scale=None).
MOTION_FRACTION = 0.05
POSE_ARCHITECTURES = ("stacked", "correlation")
MOTION_MODELS = ("free", "vehicle")


def vehicle_translation(axisangle: torch.Tensor, translation: torch.Tensor) -> torch.Tensor:
    """Translation of a camera that moves along its own heading on a circular arc (a car, camera over the axle).

    A camera that turns by yaw ``theta`` while driving along the arc's chord moves at ``theta / 2`` from its initial
    heading; in the ``T_b_from_a`` convention that gives ``t_x = t_z tan(theta / 2)``. The lateral translation is
    therefore no free output: a sideways shift of the image cannot be explained by a sideways motion, only by the
    yaw (``docs/results/synthetic.md``, mode M: a free lateral translation stands in for the yaw at a flat depth).
    ``theta`` is the rotation vector's y component (exact for a pure yaw).

    Args:
        axisangle: ``(B, 3)`` rotation vector (radians).
        translation: ``(B, 3)`` translation; its x component is replaced.

    Returns:
        ``(B, 3)``: ``(t_z tan(theta / 2), t_y, t_z)``.
    """
    lateral = translation[:, 2] * torch.tan(axisangle[:, 1] / 2)
    return torch.stack([lateral, translation[:, 1], translation[:, 2]], dim=1)


def relative_translation_scale(start_depth: float, fraction: float = MOTION_FRACTION) -> float:
    """Translation scale that makes a unit raw pose output a motion of ``fraction`` times ``start_depth``.

    Monocular depth is only defined up to the scale of the predicted translation, and the depth output has a fixed
    range: a pose network that starts at a few millimetres per frame asks for depths far below that range, so
    neither network learns until the translation has grown by orders of magnitude (measured on the synthetic
    sequences: 0.04 m after 400 steps against 0.5-1 m per frame; docs/results/synthetic.md). Tying the scale to the
    depth start keeps the two consistent from the first step, for any data range.
    """
    if not start_depth > 0 or not fraction > 0:
        raise ValueError(f"start_depth and fraction must be positive, got {start_depth!r}, {fraction!r}")
    return fraction * start_depth


class PoseNet(nn.Module):
    """Predict the relative motion between two frames from their channel-wise concatenation.

    A timm ResNet with 6 input channels encodes ``cat(normalise(image_a), normalise(image_b))``; its deepest
    feature goes through a 1x1 conv to 256 + ReLU, two 3x3 convs (256) + ReLU, and a 1x1 conv to 6 channels, which
    are averaged over space and scaled by 0.01.

    Convention: the network has no built-in notion of direction; it learns whatever motion the loss asks for. We
    follow Monodepth2 so that it always sees the pair in temporal order: with
    ``mixdepth.core.geometry.pose_vec_to_matrix``,

    - source after the target (frame id ``"1"``): ``T_src_from_tgt = pose_vec_to_matrix(*net(target, source))``;
    - source before the target (frame id ``"-1"``):
      ``T_src_from_tgt = pose_vec_to_matrix(*net(source, target), invert=True)``.

    The inversion is the caller's business; ``forward`` only returns the two vectors.

    The rotation (radians) is the raw output times ``rotation_scale``, the translation times ``translation_scale``
    (both 0.01 by default, Monodepth2's). Monocular depth is only defined up to the scale of this translation: a
    translation scale far below the scene's motion per frame makes the loss ask for depths below the depth output's
    range until the pose network has grown its output by as much, which takes many steps at a small learning rate.

    Args:
        encoder_name: timm ResNet-like architecture, default ``"resnet18"``.
        pretrained: load ImageNet weights; timm adapts the 3-channel first convolution to 6 channels.
        weights_path: local weights file of the full 3-channel timm model (see
            :func:`~mixdepth.networks.encoder.create_feature_model`); ``None`` with ``pretrained`` uses the hub.
        architecture: ``"stacked"`` (Monodepth2's: the timm encoder on the 6-channel pair) or ``"correlation"``
            (:class:`~mixdepth.networks.correlation.CorrelationPoseEncoder`: shared per-frame features and their cost
            volume; ``encoder_name``, ``pretrained`` and ``weights_path`` are then unused). From scratch the stacked
            encoder learns no per-sample rotation within the synthetic budget, even on the true poses; the
            correlation encoder is the from-scratch alternative (docs/results/synthetic.md, mode M).
        motion_model: ``"free"`` (six independent outputs, Monodepth2) or ``"vehicle"``: the lateral translation
            follows the yaw (:func:`vehicle_translation`), a prior for cameras on cars driving forward.
        rotation_scale, translation_scale: factors of the raw output (positive). ``translation_scale=None``
            follows the depth model: :class:`~mixdepth.system.DepthSystem` sets it to
            :data:`MOTION_FRACTION` times the depth that training starts from (see
            :func:`relative_translation_scale`).

    Shape:
        - Input: ``image_a``, ``image_b``: (B, 3, H, W) in [0, 1], H and W multiples of 32.
        - Output: ``axisangle`` (B, 3) and ``translation`` (B, 3).
    """

    def __init__(
        self,
        encoder_name: str = "resnet18",
        pretrained: bool = False,
        weights_path: str | os.PathLike[str] | None = None,
        rotation_scale: float = POSE_OUTPUT_SCALE,
        translation_scale: float | None = POSE_OUTPUT_SCALE,
        architecture: str = "stacked",
        motion_model: str = "free",
    ) -> None:
        super().__init__()
        if motion_model not in MOTION_MODELS:
            raise ValueError(f"motion_model must be one of {MOTION_MODELS}, got {motion_model!r}")
        self.motion_model = motion_model
        if architecture not in POSE_ARCHITECTURES:
            raise ValueError(f"architecture must be one of {POSE_ARCHITECTURES}, got {architecture!r}")
        if architecture == "correlation" and pretrained:
            raise ValueError("pretrained=true needs architecture='stacked': the correlation encoder has no weights")
        for name, value in (("rotation_scale", rotation_scale), ("translation_scale", translation_scale)):
            if name == "translation_scale" and value is None:
                continue
            if not isinstance(value, (int, float)) or not value > 0:
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        self.rotation_scale = float(rotation_scale)
        # None: set by the owner from the depth model's range (DepthSystem, see relative_translation_scale).
        self.translation_scale = None if translation_scale is None else float(translation_scale)
        self.architecture = architecture
        if architecture == "stacked":
            self.encoder = create_feature_model(
                encoder_name, pretrained=pretrained, weights_path=weights_path, in_chans=6
            )
            deepest_channels = self.encoder.feature_info.channels()[-1]
        else:
            self.encoder = CorrelationPoseEncoder()
            deepest_channels = self.encoder.out_channels
        width = 256
        self.head = nn.Sequential(
            nn.Conv2d(deepest_channels, width, kernel_size=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(width, width, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(width, width, kernel_size=3, padding=1),
            nn.ReLU(inplace=True),
            nn.Conv2d(width, 6, kernel_size=1),
        )
        # Small (but non-zero, so both inputs still matter) last layer: the first poses are near identity.
        last = self.head[-1]
        nn.init.normal_(last.weight, std=1e-2)
        nn.init.zeros_(last.bias)

    def forward(self, image_a: torch.Tensor, image_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        check_image(image_a, "image_a")
        check_image(image_b, "image_b")
        if image_a.shape != image_b.shape:
            raise ValueError(
                f"image_a and image_b must have the same shape, got {tuple(image_a.shape)} and {tuple(image_b.shape)}"
            )
        if self.translation_scale is None:
            raise RuntimeError("translation_scale is None: give a number, or build the pose net through DepthSystem")
        if self.architecture == "stacked":
            pair = torch.cat([imagenet_normalize(image_a), imagenet_normalize(image_b)], dim=1)
            deepest = self.encoder(pair)[-1]
        else:
            deepest = self.encoder(imagenet_normalize(image_a), imagenet_normalize(image_b))
        pose = self.head(deepest).mean(dim=(2, 3))
        axisangle, translation = self.rotation_scale * pose[:, :3], self.translation_scale * pose[:, 3:]
        if self.motion_model == "vehicle":
            translation = vehicle_translation(axisangle, translation)
        return axisangle, translation
