"""Training augmentations for depth samples: consistent horizontal flip and colour jitter (torch, CPU).

The flip acts on the whole sample (images, depth, intrinsics, poses) so the geometry stays exact: mirroring the
image about its centre column is the same as mirroring the world about the camera's x = 0 plane, so
``cx -> W - 1 - cx`` and every camera transform becomes ``F T F`` with ``F = diag(-1, 1, 1, 1)`` (this flips the
sign of the stereo baseline). Colour jitter is meant for the network inputs only; the photometric loss must see
the un-jittered frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

_IMAGE_KEYS = ("frames", "inputs")
_MIRROR = torch.tensor([-1.0, 1.0, 1.0, 1.0])
# ITU-R BT.601 luma weights, the usual grayscale for colour jitter.
_LUMA = (0.299, 0.587, 0.114)


def mirror_transform(T: torch.Tensor) -> torch.Tensor:
    """Mirrors rigid transforms about the x = 0 plane: ``F T F`` with ``F = diag(-1, 1, 1, 1)``.

    Args:
        T: (..., 4, 4) transforms.

    Returns:
        (..., 4, 4) mirrored transforms (still proper rotations: the two reflections cancel).
    """
    if T.shape[-2:] != (4, 4):
        raise ValueError(f"T must have shape (..., 4, 4), got {tuple(T.shape)}")
    mirror = _MIRROR.to(dtype=T.dtype, device=T.device)
    return mirror[:, None] * T * mirror[None, :]


def hflip_intrinsics(K: torch.Tensor, width: int) -> torch.Tensor:
    """Intrinsics of the horizontally flipped image (pixel centres at integer coordinates).

    Args:
        K: (..., 3, 3) intrinsics.
        width: image width W in pixels.

    Returns:
        (..., 3, 3) intrinsics with ``cx' = W - 1 - cx`` and the skew negated.
    """
    if K.shape[-2:] != (3, 3):
        raise ValueError(f"K must have shape (..., 3, 3), got {tuple(K.shape)}")
    if width <= 0:
        raise ValueError(f"width must be positive, got {width}")
    flipped = K.clone()
    flipped[..., 0, 2] = (width - 1) - K[..., 0, 2]
    flipped[..., 0, 1] = -K[..., 0, 1]
    return flipped


def hflip_sample(sample: dict) -> dict:
    """Flips one (un-batched) sample horizontally, keeping images, depth, intrinsics and poses consistent.

    Args:
        sample: a data sample (see the project's data sample format): "frames"/"inputs" dicts of (3, H, W),
            optional "depth_gt" (1, H, W), "K" (3, 3), optional "T_stereo" (4, 4) and "poses_gt" dict of (4, 4).

    Returns:
        A new dict; entries not listed above are passed through unchanged.
    """
    if "K" not in sample or "frames" not in sample:
        raise ValueError(f"sample needs 'K' and 'frames', got keys {sorted(sample)}")
    width = next(iter(sample["frames"].values())).shape[-1]
    flipped = dict(sample)
    for key in _IMAGE_KEYS:
        if key in sample:
            flipped[key] = {fid: image.flip(-1) for fid, image in sample[key].items()}
    if "depth_gt" in sample:
        flipped["depth_gt"] = sample["depth_gt"].flip(-1)
    flipped["K"] = hflip_intrinsics(sample["K"], width)
    if "T_stereo" in sample:
        flipped["T_stereo"] = mirror_transform(sample["T_stereo"])
    if "poses_gt" in sample:
        flipped["poses_gt"] = {fid: mirror_transform(T) for fid, T in sample["poses_gt"].items()}
    return flipped


@dataclass(frozen=True)
class ColorJitterParams:
    """One draw of colour jitter, shared by all frames of a sample.

    Attributes:
        brightness: multiplicative factor (1 = unchanged).
        contrast: blend factor towards the image's mean grey (1 = unchanged).
        saturation: blend factor towards the per-pixel grey (1 = unchanged, 0 = grey).
        hue: hue shift as a fraction of the colour circle, in [-0.5, 0.5].
    """

    brightness: float
    contrast: float
    saturation: float
    hue: float


def sample_color_jitter_params(
    brightness: float = 0.2,
    contrast: float = 0.2,
    saturation: float = 0.2,
    hue: float = 0.1,
    generator: torch.Generator | None = None,
) -> ColorJitterParams:
    """Draws factors uniformly from ``[1 - b, 1 + b]`` (same for contrast, saturation) and a hue in ``[-h, h]``."""
    for name, value in (("brightness", brightness), ("contrast", contrast), ("saturation", saturation)):
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {value}")
    if not 0.0 <= hue <= 0.5:
        raise ValueError(f"hue must be in [0, 0.5], got {hue}")
    u = torch.rand(4, generator=generator, dtype=torch.float64).tolist()
    return ColorJitterParams(
        brightness=1.0 + brightness * (2.0 * u[0] - 1.0),
        contrast=1.0 + contrast * (2.0 * u[1] - 1.0),
        saturation=1.0 + saturation * (2.0 * u[2] - 1.0),
        hue=hue * (2.0 * u[3] - 1.0),
    )


def _grey(image: torch.Tensor) -> torch.Tensor:
    return _LUMA[0] * image[..., 0:1, :, :] + _LUMA[1] * image[..., 1:2, :, :] + _LUMA[2] * image[..., 2:3, :, :]


def rgb_to_hsv(image: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) RGB in [0, 1] -> (..., 3, H, W) HSV with hue as a fraction of the circle in [0, 1)."""
    r, g, b = image.unbind(-3)
    value, argmax = image.max(dim=-3)
    delta = value - image.min(dim=-3).values
    saturation = torch.where(value > 0, delta / value.clamp_min(1e-12), torch.zeros_like(value))
    safe_delta = delta.clamp_min(1e-12)
    hue = torch.stack([((g - b) / safe_delta) % 6.0, (b - r) / safe_delta + 2.0, (r - g) / safe_delta + 4.0], -3)
    hue = hue.gather(-3, argmax.unsqueeze(-3)).squeeze(-3)
    hue = torch.where(delta > 0, hue / 6.0, torch.zeros_like(hue)) % 1.0
    return torch.stack([hue, saturation, value], dim=-3)


def hsv_to_rgb(image: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) HSV (hue as a fraction of the circle) -> (..., 3, H, W) RGB."""
    hue, saturation, value = image.unbind(-3)
    offsets = torch.tensor([5.0, 3.0, 1.0], dtype=image.dtype, device=image.device).view(3, 1, 1)
    k = (offsets + 6.0 * hue.unsqueeze(-3)) % 6.0
    ramp = torch.minimum(k, 4.0 - k).clamp(0.0, 1.0)
    return value.unsqueeze(-3) * (1.0 - saturation.unsqueeze(-3) * ramp)


def color_jitter(image: torch.Tensor, params: ColorJitterParams) -> torch.Tensor:
    """Applies brightness, contrast, saturation and hue jitter, in that order, clamping to [0, 1] after each.

    Args:
        image: (3, H, W) or (B, 3, H, W) RGB in [0, 1].
        params: the jitter draw (use the same one for every frame of a sample).

    Returns:
        Jittered image, same shape and dtype.
    """
    if not isinstance(image, torch.Tensor):
        raise TypeError(f"image must be a torch.Tensor, got {type(image).__name__}")
    if image.dim() not in (3, 4) or image.shape[-3] != 3:
        raise ValueError(f"image must have shape (3, H, W) or (B, 3, H, W), got {tuple(image.shape)}")
    out = (image * params.brightness).clamp(0.0, 1.0)
    mean_grey = _grey(out).mean(dim=(-3, -2, -1), keepdim=True)
    out = (mean_grey + params.contrast * (out - mean_grey)).clamp(0.0, 1.0)
    grey = _grey(out)
    out = (grey + params.saturation * (out - grey)).clamp(0.0, 1.0)
    if params.hue != 0.0:
        hsv = rgb_to_hsv(out)
        hsv = torch.stack([(hsv[..., 0, :, :] + params.hue) % 1.0, hsv[..., 1, :, :], hsv[..., 2, :, :]], dim=-3)
        out = hsv_to_rgb(hsv).clamp(0.0, 1.0)
    return out


def augment_training_sample(sample: dict) -> dict:
    """The paper's training augmentation of one sample: a horizontal flip of the whole sample (frames, depth,
    intrinsics, stereo sign, poses) and colour jitter of the network inputs only, each with probability 0.5; the
    same jitter for every frame of the sample."""
    if torch.rand(()).item() < 0.5:
        sample = hflip_sample(sample)
    if torch.rand(()).item() < 0.5:
        params = sample_color_jitter_params()
        sample["inputs"] = {fid: color_jitter(image, params) for fid, image in sample["frames"].items()}
    return sample
