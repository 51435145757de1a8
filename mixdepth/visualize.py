"""Colour maps for depth, mixture weight and component difference images (the paper's Figure 3 panels), and a small
OpenCV line-plot renderer (matplotlib is not a dependency) for the row profiles of Figure 4."""

from __future__ import annotations

from dataclasses import dataclass, field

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
    "LineSeries",
    "draw_line_plot",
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


@dataclass
class LineSeries:
    """One curve of :func:`draw_line_plot`.

    Args:
        y: ``(N,)`` values at the plot's x positions; NaN leaves a gap.
        color: RGB colour.
        label: legend text (empty: no legend entry).
        thickness: line thickness in pixels (0: markers only).
        markers: ``(mask (N,) bool, radius, filled)`` triples; a marker is drawn at every True position.
    """

    y: np.ndarray
    color: tuple[int, int, int]
    label: str = ""
    thickness: int = 1
    markers: list[tuple[np.ndarray, int, bool]] = field(default_factory=list)


def _nice_ticks(low: float, high: float, count: int = 5) -> list[float]:
    span = max(high - low, 1e-9)
    raw = span / max(count - 1, 1)
    magnitude = 10 ** np.floor(np.log10(raw))
    step = min((m * magnitude for m in (1, 2, 2.5, 5, 10) if m * magnitude >= 0.7 * raw), default=raw)
    start = np.ceil(low / step) * step
    return [float(v) for v in np.arange(start, high + step * 1e-6, step)]


def draw_line_plot(
    x: np.ndarray,
    series: list[LineSeries],
    width: int = 900,
    height: int = 420,
    x_label: str = "",
    y_label: str = "",
    title: str = "",
    y_range: tuple[float, float] | None = None,
) -> np.ndarray:
    """Render curves with axes, ticks, labels and a legend into an image (OpenCV drawing, white background).

    Args:
        x: ``(N,)`` increasing x positions shared by all series.
        series: the curves, drawn in order (later ones on top).
        width, height: image size in pixels (at least 200 x 150).
        y_range: ``(low, high)`` of the y axis; default the finite data range with 5 % padding.

    Returns:
        ``(height, width, 3)`` uint8 RGB.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 or x.size < 1:
        raise ValueError(f"x must be a non-empty 1-D array, got shape {x.shape}")
    if width < 200 or height < 150:
        raise ValueError(f"width x height must be at least 200 x 150, got {width} x {height}")
    for index, item in enumerate(series):
        if np.asarray(item.y).shape != x.shape:
            raise ValueError(f"series {index} has shape {np.asarray(item.y).shape}, x has {x.shape}")
    if y_range is None:
        finite = np.concatenate([np.asarray(s.y, dtype=np.float64)[np.isfinite(s.y)] for s in series] or [[0.0]])
        finite = finite if finite.size else np.array([0.0, 1.0])
        pad = 0.05 * max(finite.max() - finite.min(), 1e-6)
        y_range = (float(finite.min() - pad), float(finite.max() + pad))
    # The legend sits in the strip above the plot so it never hides data.
    left, right, top, bottom = 70, 20, 48, 50
    plot_w, plot_h = width - left - right, height - top - bottom
    x_low, x_high = float(x.min()), float(x.max()) if x.max() > x.min() else float(x.min()) + 1.0

    def to_pixel(xv: float, yv: float) -> tuple[int, int]:
        px = left + (xv - x_low) / (x_high - x_low) * plot_w
        py = top + (1.0 - (yv - y_range[0]) / max(y_range[1] - y_range[0], 1e-12)) * plot_h
        return int(round(px)), int(round(py))

    canvas = np.full((height, width, 3), 255, dtype=np.uint8)
    font, grey, black = cv2.FONT_HERSHEY_SIMPLEX, (200, 200, 200), (0, 0, 0)
    for tick in _nice_ticks(*y_range):
        _, py = to_pixel(x_low, tick)
        cv2.line(canvas, (left, py), (left + plot_w, py), grey, 1)
        cv2.putText(canvas, f"{tick:g}", (5, py + 4), font, 0.4, black, 1, cv2.LINE_AA)
    for tick in _nice_ticks(x_low, x_high):
        px, _ = to_pixel(tick, y_range[0])
        cv2.line(canvas, (px, top + plot_h), (px, top + plot_h + 4), black, 1)
        cv2.putText(canvas, f"{tick:g}", (px - 10, top + plot_h + 18), font, 0.4, black, 1, cv2.LINE_AA)
    cv2.rectangle(canvas, (left, top), (left + plot_w, top + plot_h), black, 1)
    cv2.putText(canvas, x_label, (left + plot_w // 2 - 40, height - 10), font, 0.5, black, 1, cv2.LINE_AA)
    cv2.putText(canvas, y_label, (5, top - 8), font, 0.45, black, 1, cv2.LINE_AA)
    if title:
        cv2.putText(canvas, title, (left, 18), font, 0.55, black, 1, cv2.LINE_AA)
    for item in series:
        y = np.asarray(item.y, dtype=np.float64)
        points = [to_pixel(xv, yv) if np.isfinite(yv) else None for xv, yv in zip(x, y, strict=True)]
        if item.thickness > 0:
            for a, b in zip(points[:-1], points[1:], strict=True):
                if a is not None and b is not None:
                    cv2.line(canvas, a, b, item.color, item.thickness, cv2.LINE_AA)
        for mask, radius, filled in item.markers:
            for point, on in zip(points, np.asarray(mask, dtype=bool), strict=True):
                if on and point is not None:
                    cv2.circle(canvas, point, radius, item.color, -1 if filled else 1, cv2.LINE_AA)
    legend_x = width - right
    for item in reversed(series):
        if item.label:
            (text_w, _), _ = cv2.getTextSize(item.label, font, 0.45, 1)
            legend_x -= text_w
            cv2.putText(canvas, item.label, (legend_x, top - 8), font, 0.45, item.color, 1, cv2.LINE_AA)
            legend_x -= 14
    return canvas
