"""Training curves of several runs in one matplotlib figure, read back from their TensorBoard event files.

Command line: ``python -m mixdepth.cli.curves out.png RUN_DIR [RUN_DIR ...] --tag val/AbsRel`` (PNG and PDF).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from mixdepth.report.plots import LineSeries, line_plot

__all__ = ["RUN_COLORS", "read_scalars", "smooth", "curves_figure", "run_curves"]

RUN_COLORS = ((30, 90, 230), (220, 40, 40), (30, 150, 60), (150, 60, 190), (230, 140, 20), (0, 0, 0), (120, 120, 120))


def read_scalars(run_dir: str | Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every scalar TensorBoard logged under ``run_dir``: ``{tag: (steps, values)}``, steps increasing.

    Raises:
        FileNotFoundError: naming ``run_dir`` when it holds no event file.
    """
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    files = sorted(Path(run_dir).rglob("events.out.tfevents.*"))
    if not files:
        raise FileNotFoundError(f"no TensorBoard event file under {run_dir}")
    scalars: dict[str, dict[int, float]] = {}
    for file in files:
        accumulator = EventAccumulator(str(file), size_guidance={"scalars": 0})
        accumulator.Reload()
        for tag in accumulator.Tags()["scalars"]:
            scalars.setdefault(tag, {}).update({event.step: event.value for event in accumulator.Scalars(tag)})
    return {
        tag: (np.array(sorted(points), dtype=np.float64), np.array([points[s] for s in sorted(points)]))
        for tag, points in scalars.items()
    }


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over ``window`` points (the first points average what exists so far)."""
    if window < 1:
        raise ValueError(f"window must be positive, got {window}")
    values = np.asarray(values, dtype=np.float64)
    cumulative = np.concatenate([[0.0], np.cumsum(values)])
    counts = np.minimum(np.arange(1, values.size + 1), window)
    ends = np.arange(1, values.size + 1)
    return (cumulative[ends] - cumulative[ends - counts]) / counts


def curves_figure(
    curves: Mapping[str, tuple[np.ndarray, np.ndarray]],
    title: str = "",
    y_label: str = "",
    x_label: str = "step",
    width: int = 900,
    height: int = 420,
) -> Figure:
    """One line per run on a shared step axis; each run is interpolated between its own logged steps only.

    Args:
        curves: ``{label: (steps, values)}``, at least one.

    Returns:
        the matplotlib figure (:func:`mixdepth.report.plots.save_plot` writes PNG and PDF).
    """
    if not curves:
        raise ValueError("curves_figure needs at least one curve")
    for label, (steps, values) in curves.items():
        if len(steps) == 0 or len(steps) != len(values):
            raise ValueError(f"curve {label!r} needs equally many steps and values, got {len(steps)}, {len(values)}")
    x = np.unique(np.concatenate([np.asarray(steps, dtype=np.float64) for steps, _ in curves.values()]))
    series = []
    for index, (label, (steps, values)) in enumerate(curves.items()):
        steps = np.asarray(steps, dtype=np.float64)
        y = np.interp(x, steps, np.asarray(values, dtype=np.float64))
        y[(x < steps.min()) | (x > steps.max())] = np.nan
        series.append(LineSeries(y, RUN_COLORS[index % len(RUN_COLORS)], label, 2))
    return line_plot(x, series, width=width, height=height, x_label=x_label, y_label=y_label, title=title)


def run_curves(
    run_dirs: Mapping[str, str | Path], tags: Sequence[str], window: int = 1
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``{run: (steps, values)}`` of the first of ``tags`` that each run logged (runs with none are left out),
    smoothed over ``window`` points."""
    curves = {}
    for name, run_dir in run_dirs.items():
        scalars = read_scalars(run_dir)
        tag = next((t for t in tags if t in scalars), None)
        if tag is not None:
            steps, values = scalars[tag]
            curves[name] = (steps, smooth(values, window))
    return curves
