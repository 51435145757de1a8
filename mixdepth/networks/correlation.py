"""A correlation encoder for the pose network: the two frames' features compared at every small displacement.

Why it exists: a from-scratch ResNet on the stacked pair (Monodepth2's pose encoder) learns the nearly constant
forward translation of the synthetic sequences at once but, even trained on the true poses, no per-sample yaw in
hundreds of steps (``experiments/pose_only.py``, docs/results/synthetic.md). A camera rotation is a near-uniform image
shift of a few pixels; a cost volume (FlowNetC's correlation layer) makes that shift an explicit feature, which a
small head can read from the first steps. Monodepth2 reaches the same end with ImageNet-pretrained weights, which are
not available at synthetic scale.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

# Displacements compared, in feature pixels at a quarter of the input resolution: +-4 horizontally (+-16 input
# pixels, beyond the parallax of the synthetic and KITTI frames near the image centre) and +-2 vertically.
MAX_DISPLACEMENT = (2, 4)
FEATURE_REDUCTION = 4


def local_correlation(features_a: torch.Tensor, features_b: torch.Tensor, max_dy: int, max_dx: int) -> torch.Tensor:
    """Mean over channels of ``features_a(p) * features_b(p + d)`` for every displacement ``d`` in a window.

    Args:
        features_a, features_b: ``(B, C, H, W)`` feature maps of the two frames.
        max_dy, max_dx: the largest vertical and horizontal displacement (non-negative ints).

    Returns:
        ``(B, (2 max_dy + 1) (2 max_dx + 1), H, W)``; channel ``(dy + max_dy) (2 max_dx + 1) + dx + max_dx`` holds
        displacement ``(dy, dx)``, rows first. Positions whose ``p + d`` falls outside the map compare with zeros.
    """
    if features_a.ndim != 4 or features_a.shape != features_b.shape:
        raise ValueError(
            f"features_a and features_b must be (B, C, H, W) of one shape, got {tuple(features_a.shape)} and "
            f"{tuple(features_b.shape)}"
        )
    for name, value in (("max_dy", max_dy), ("max_dx", max_dx)):
        if not isinstance(value, int) or value < 0:
            raise ValueError(f"{name} must be a non-negative int, got {value!r}")
    height, width = features_a.shape[-2:]
    padded = F.pad(features_b, (max_dx, max_dx, max_dy, max_dy))
    maps = []
    for dy in range(-max_dy, max_dy + 1):
        for dx in range(-max_dx, max_dx + 1):
            shifted = padded[..., max_dy + dy : max_dy + dy + height, max_dx + dx : max_dx + dx + width]
            maps.append((features_a * shifted).mean(dim=1))
    return torch.stack(maps, dim=1)


def expected_displacement(
    cost: torch.Tensor, max_dy: int, max_dx: int, sharpness: torch.Tensor | float
) -> torch.Tensor:
    """Soft-argmax of a :func:`local_correlation` volume: the displacement expected under ``softmax(sharpness * cost)``.

    Args:
        cost: ``(B, (2 max_dy + 1) (2 max_dx + 1), H, W)`` in :func:`local_correlation`'s channel order.
        sharpness: scalar (tensor or float) multiplying the cost before the softmax.

    Returns:
        ``(B, 2, H, W)``: the expected ``(dx, dy)`` per position, in feature pixels.
    """
    expected = (2 * max_dy + 1) * (2 * max_dx + 1)
    if cost.ndim != 4 or cost.shape[1] != expected:
        raise ValueError(
            f"cost must be (B, {expected}, H, W) for max_dy={max_dy}, max_dx={max_dx}, got {tuple(cost.shape)}"
        )
    dys, dxs = torch.meshgrid(
        torch.arange(-max_dy, max_dy + 1, dtype=cost.dtype, device=cost.device),
        torch.arange(-max_dx, max_dx + 1, dtype=cost.dtype, device=cost.device),
        indexing="ij",
    )
    weights = torch.softmax(sharpness * cost, dim=1)
    dx = (weights * dxs.reshape(1, -1, 1, 1)).sum(dim=1)
    dy = (weights * dys.reshape(1, -1, 1, 1)).sum(dim=1)
    return torch.stack([dx, dy], dim=1)


def _conv(in_channels: int, out_channels: int, stride: int = 1) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(in_channels, out_channels, kernel_size=3, stride=stride, padding=1), nn.LeakyReLU(0.1, inplace=True)
    )


class CorrelationPoseEncoder(nn.Module):
    """Shared per-frame features at 1/4 resolution, their local correlation, and a strided head.

    The head sees the cost volume, its soft-argmax (a coarse optical flow, :func:`expected_displacement`), the first
    frame's features and two coordinate channels (x and y in [-1, 1]), so that it can tell a uniform shift (rotation)
    from a flow that changes sign across the image (forward motion).

    Args:
        width: feature channels of the per-frame encoder (the head uses twice as many).
        max_displacement: ``(max_dy, max_dx)`` of :func:`local_correlation`, in quarter-resolution pixels.

    Shape:
        - Input: ``image_a``, ``image_b``: (B, 3, H, W), normalised; H and W multiples of 32.
        - Output: (B, 2 ``width``, H / 32, W / 32), the feature the pose head reads.
    """

    def __init__(self, width: int = 64, max_displacement: tuple[int, int] = MAX_DISPLACEMENT) -> None:
        super().__init__()
        if not isinstance(width, int) or width <= 0:
            raise ValueError(f"width must be a positive int, got {width!r}")
        self.max_displacement = (int(max_displacement[0]), int(max_displacement[1]))
        half = width // 2
        self.features = nn.Sequential(
            _conv(3, half, stride=2), _conv(half, half), _conv(half, width, stride=2), _conv(width, width)
        )
        cost_channels = (2 * self.max_displacement[0] + 1) * (2 * self.max_displacement[1] + 1)
        head_width = 2 * width
        self.head = nn.Sequential(
            _conv(cost_channels + 2 + width + 2, head_width, stride=2),
            _conv(head_width, head_width, stride=2),
            _conv(head_width, head_width, stride=2),
        )
        self.out_channels = head_width
        # Cosines differ by a few tenths between neighbouring displacements: sharpen before the soft-argmax.
        self.sharpness = nn.Parameter(torch.tensor(10.0))

    def correlate(self, image_a: torch.Tensor, image_b: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The first frame's features ``(B, width, H / 4, W / 4)`` and the cosine cost volume of the two frames
        ``(B, (2 max_dy + 1) (2 max_dx + 1), H / 4, W / 4)``."""
        features_a = self.features(image_a)
        features_b = self.features(image_b)
        # Unit-length features: the correlation is a cosine in [-1, 1] whatever the image contrast.
        cost = (
            local_correlation(F.normalize(features_a, dim=1), F.normalize(features_b, dim=1), *self.max_displacement)
            * features_a.shape[1]
        )
        return features_a, cost

    def forward(self, image_a: torch.Tensor, image_b: torch.Tensor) -> torch.Tensor:
        features_a, cost = self.correlate(image_a, image_b)
        batch, _, height, width = features_a.shape
        ys = torch.linspace(-1.0, 1.0, height, device=image_a.device, dtype=image_a.dtype)
        xs = torch.linspace(-1.0, 1.0, width, device=image_a.device, dtype=image_a.dtype)
        grid = torch.stack(torch.meshgrid(ys, xs, indexing="ij")).expand(batch, 2, height, width)
        flow = expected_displacement(cost, *self.max_displacement, self.sharpness)
        return self.head(torch.cat([cost, flow, features_a, grid], dim=1))
