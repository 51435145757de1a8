"""Colour maps for depth, mixture weight and component difference images (the paper's Figure 3 panels).

(Line plots, formerly drawn here with OpenCV, are matplotlib figures in :mod:`mixdepth.report.plots`.)"""

from __future__ import annotations

import cv2
import numpy as np
import torch

__all__ = [
    "colorize_depth",
    "colorize_alpha",
    "colorize_relative_difference",
    "colorize_map",
    "disparity_range",
    "to_uint8_image",
]


def _to_numpy_map(x: torch.Tensor | np.ndarray, name: str) -> np.ndarray:
    array = x.detach().float().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, dtype=np.float32)
    array = np.squeeze(array)
    if array.ndim != 2:
        raise ValueError(f"{name} must be a single (H, W) map (singleton dims allowed), got shape {array.shape}")
    return array


def disparity_range(depths: list[torch.Tensor | np.ndarray], percentile: float = 95.0) -> tuple[float, float]:
    """Shared ``(low, top)`` disparity range of several ``(H, W)`` depth maps, as :func:`colorize_depth` computes it
    for one map (minimum and ``percentile`` of the inverse depth), so that several runs share one colour scale."""
    if not depths:
        raise ValueError("depths must hold at least one depth map")
    disps = [1.0 / np.clip(_to_numpy_map(d, "depth"), 1e-6, None) for d in depths]
    return float(min(d.min() for d in disps)), float(max(np.percentile(d, percentile) for d in disps))


def colorize_depth(
    depth: torch.Tensor | np.ndarray, percentile: float = 95.0, disp_range: tuple[float, float] | None = None
) -> np.ndarray:
    """Magma-coloured inverse depth (near = bright), normalised per image.

    Args:
        depth: ``(H, W)`` (or with singleton dims) positive depth.
        percentile: disparity percentile mapped to the top of the colour scale (robust to a few very near pixels).
        disp_range: fixed ``(low, top)`` disparity range instead of the per-image one (see
            :func:`disparity_range`).

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    depth = _to_numpy_map(depth, "depth")
    disp = 1.0 / np.clip(depth, 1e-6, None)
    if disp_range is None:
        low, top = disp.min(), np.percentile(disp, percentile)
    else:
        low, top = disp_range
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


def colorize_map(
    values: torch.Tensor | np.ndarray,
    colormap: int = cv2.COLORMAP_INFERNO,
    value_range: tuple[float, float] | None = None,
    percentile: float = 99.0,
) -> np.ndarray:
    """Any ``(H, W)`` map (e.g. the mixture's standard deviation) through an OpenCV colour map.

    Args:
        values: ``(H, W)`` finite values.
        colormap: ``cv2.COLORMAP_*`` constant.
        value_range: ``(low, high)`` shown at the bottom/top of the scale; default minimum and ``percentile``.

    Returns:
        ``(H, W, 3)`` uint8 RGB.
    """
    array = _to_numpy_map(values, "values")
    if value_range is None:
        low, high = float(array.min()), float(np.percentile(array, percentile))
    else:
        low, high = value_range
    norm = np.clip((array - low) / max(high - low, 1e-12), 0, 1)
    bgr = cv2.applyColorMap((norm * 255).astype(np.uint8), colormap)
    return bgr[..., ::-1].copy()
