"""Colour maps for depth, mixture weight and component difference images (the paper's Figure 3 panels)."""

from __future__ import annotations

import cv2
import numpy as np
import torch

__all__ = ["colorize_depth", "colorize_alpha", "colorize_relative_difference", "to_uint8_image"]


def _to_numpy_map(x: torch.Tensor | np.ndarray, name: str) -> np.ndarray:
    array = x.detach().float().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, dtype=np.float32)
    array = np.squeeze(array)
    if array.ndim != 2:
        raise ValueError(f"{name} must be a single (H, W) map (singleton dims allowed), got shape {array.shape}")
    return array


def colorize_depth(depth: torch.Tensor | np.ndarray, percentile: float = 95.0) -> np.ndarray:
    """Magma-coloured inverse depth (near = bright), normalised per image.

    Args:
        depth: ``(H, W)`` (or with singleton dims) positive depth.
        percentile: disparity percentile mapped to the top of the colour scale (robust to a few very near pixels).

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    depth = _to_numpy_map(depth, "depth")
    disp = 1.0 / np.clip(depth, 1e-6, None)
    top = np.percentile(disp, percentile)
    low = disp.min()
    norm = np.clip((disp - low) / max(top - low, 1e-12), 0, 1)
    bgr = cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)
    return bgr[..., ::-1].copy()


def colorize_alpha(alpha: torch.Tensor | np.ndarray) -> np.ndarray:
    """Mixture weight as blue (0) - white (0.5) - red (1), as in the paper's Figure 3.

    Args:
        alpha: ``(H, W)`` values in ``[0, 1]``.

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    a = np.clip(_to_numpy_map(alpha, "alpha"), 0, 1)[..., None]
    blue, white, red = np.array([0, 0, 255.0]), np.array([255.0, 255, 255]), np.array([255.0, 0, 0])
    low = blue + (white - blue) * (a / 0.5)
    high = white + (red - white) * ((a - 0.5) / 0.5)
    return np.where(a < 0.5, low, high).round().astype(np.uint8)


def colorize_relative_difference(mu: torch.Tensor | np.ndarray, max_value: float = 0.5) -> np.ndarray:
    """Relative difference of the two component means ``|mu1 - mu2| / ((mu1 + mu2) / 2)``, viridis-coloured.

    Args:
        mu: ``(2, H, W)`` component disparity means.
        max_value: relative difference shown at the top of the scale.

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    mu = mu.detach().float().cpu().numpy() if isinstance(mu, torch.Tensor) else np.asarray(mu, dtype=np.float32)
    mu = np.squeeze(mu)
    if mu.ndim != 3 or mu.shape[0] != 2:
        raise ValueError(f"mu must be (2, H, W), got shape {mu.shape}")
    rel = np.abs(mu[0] - mu[1]) / np.clip(mu.mean(0), 1e-12, None)
    norm = np.clip(rel / max_value, 0, 1)
    bgr = cv2.applyColorMap((norm * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    return bgr[..., ::-1].copy()


def to_uint8_image(image: torch.Tensor) -> np.ndarray:
    """``(3, H, W)`` float image in ``[0, 1]`` -> ``(H, W, 3)`` uint8 RGB."""
    if image.ndim != 3 or image.shape[0] != 3:
        raise ValueError(f"image must be (3, H, W), got {tuple(image.shape)}")
    return (image.detach().float().clamp(0, 1).permute(1, 2, 0).cpu().numpy() * 255).round().astype(np.uint8)
