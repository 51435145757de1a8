"""Line plots through matplotlib (row profiles of Figure 4, training curves), saved as PNG and as vector PDF.

Figures are built on matplotlib's object API (``Figure`` with an Agg canvas), never through ``pyplot``: no global
state, no display needed, safe in worker processes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["LineSeries", "line_plot", "plot_to_rgb", "save_plot"]

DPI = 100


@dataclass
class LineSeries:
    """One curve of :func:`line_plot`.

    Args:
        y: ``(N,)`` values at the plot's x positions; NaN leaves a gap.
        color: RGB colour (0-255).
        label: legend text (empty: no legend entry).
        thickness: line width in points (0: markers only).
        markers: ``(mask (N,) bool, size, filled)`` triples; a marker of ``size`` points is drawn at every True
            position, filled or open.
    """

    y: np.ndarray
    color: tuple[int, int, int]
    label: str = ""
    thickness: float = 1.0
    markers: list[tuple[np.ndarray, float, bool]] = field(default_factory=list)


def line_plot(
    x: np.ndarray,
    series: Sequence[LineSeries],
    width: int = 900,
    height: int = 420,
    x_label: str = "",
    y_label: str = "",
    title: str = "",
    y_range: tuple[float, float] | None = None,
) -> Figure:
    """Curves sharing the x positions ``x`` ``(N,)``, drawn in order, with grid, axis labels, title and a legend.

    ``width`` x ``height`` is the size in pixels of the PNG (at 100 dpi); ``y_range`` defaults to the data range.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 or x.size < 1:
        raise ValueError(f"x must be a non-empty 1-D array, got shape {x.shape}")
    if width < 200 or height < 150:
        raise ValueError(f"width x height must be at least 200 x 150, got {width} x {height}")
    for index, item in enumerate(series):
        if np.asarray(item.y).shape != x.shape:
            raise ValueError(f"series {index} has shape {np.asarray(item.y).shape}, x has {x.shape}")
    figure = Figure(figsize=(width / DPI, height / DPI), dpi=DPI, layout="constrained")
    FigureCanvasAgg(figure)
    axes = figure.add_subplot()
    for item in series:
        color = tuple(c / 255.0 for c in item.color)
        y = np.asarray(item.y, dtype=np.float64)
        if item.thickness > 0:
            axes.plot(x, y, color=color, linewidth=item.thickness, label=item.label or None)
        for index, (mask, size, filled) in enumerate(item.markers):
            mask = np.asarray(mask, dtype=bool)
            label = item.label if item.thickness <= 0 and index == 0 and item.label else None
            axes.plot(x[mask], y[mask], linestyle="none", marker="o", markersize=size, color=color, label=label,
                      markerfacecolor=color if filled else "none", markeredgewidth=1.0)  # fmt: skip
    if y_range is not None:
        axes.set_ylim(*y_range)
    axes.set_xlabel(x_label)
    axes.set_ylabel(y_label)
    if title:
        axes.set_title(title, loc="left")
    axes.grid(True, color="0.85", linewidth=0.6)
    labelled = sum(1 for item in series if item.label)
    if labelled:
        # Above the axes, right of the title, so that it never hides data.
        axes.legend(loc="lower right", bbox_to_anchor=(1.0, 1.0), ncols=labelled, fontsize="small", frameon=False,
                    borderaxespad=0.2)  # fmt: skip
    return figure


def plot_to_rgb(figure: Figure) -> np.ndarray:
    """The figure rasterised as ``(height, width, 3)`` uint8 RGB (e.g. for TensorBoard or an image grid)."""
    canvas = figure.canvas if isinstance(figure.canvas, FigureCanvasAgg) else FigureCanvasAgg(figure)
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()


def save_plot(figure: Figure, path: str | Path) -> list[Path]:
    """Write ``figure`` as ``<path>.png`` and as vector ``<path>.pdf`` (the suffix of ``path`` is replaced; the folder
    is created); returns both paths, PNG first."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for suffix in (".png", ".pdf"):
        target = path.with_suffix(suffix)
        figure.savefig(target, dpi=DPI)
        written.append(target)
    return written
