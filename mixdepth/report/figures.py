"""The paper's qualitative figures: the Figure 3 grid and side-by-side depth of two runs as images, the Figure 4
row profile and row profiles of several runs as matplotlib figures (:mod:`mixdepth.report.plots`: PNG and vector
PDF), plus :func:`save_eval_figures` for the evaluation task. The command line
(``python -m mixdepth.cli.figures grid|profile|compare ...``) lives in :mod:`mixdepth.cli.figures`.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from matplotlib.figure import Figure

from mixdepth.core.distribution import second_selected
from mixdepth.core.geometry import scale_intrinsics
from mixdepth.report.plots import LineSeries, line_plot, save_plot
from mixdepth.report.pointcloud_io import depth_to_pointcloud, write_ply
from mixdepth.viz.colormaps import (
    colorize_alpha,
    colorize_depth,
    colorize_relative_difference,
    disparity_range,
    to_uint8_image,
)

__all__ = [
    "COMPONENT_COLORS",
    "figure3_grid",
    "figure4_row_profile",
    "selection_rule",
    "side_by_side_depth",
    "predict_batch",
    "depth_at_training_size",
    "checkpoint_depths",
    "compare_checkpoints",
    "compare_row_profiles",
    "save_eval_figures",
    "save_png",
]

# Component 1 is chosen where alpha < 0.5 (blue in the alpha map), component 2 where alpha >= 0.5 (red).
COMPONENT_COLORS = ((30, 90, 230), (220, 40, 40))
GROUND_TRUTH_COLOR = (0, 0, 0)


def _numpy(x: torch.Tensor | np.ndarray) -> np.ndarray:
    return x.detach().float().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x, dtype=np.float32)


def _check_batch(name: str, x: torch.Tensor | np.ndarray, channels: int, n: int, size: tuple[int, int]) -> None:
    shape = tuple(x.shape)
    if len(shape) != 4 or shape[0] != n or shape[1] != channels or shape[2:] != size:
        raise ValueError(f"{name} must be ({n}, {channels}, {size[0]}, {size[1]}), got {shape}")


def _tile(panels: list[list[np.ndarray]], gap: int) -> np.ndarray:
    """Rows of equally sized RGB panels on a white background with ``gap`` pixels between them."""
    height, width = panels[0][0].shape[:2]
    rows, cols = len(panels), max(len(r) for r in panels)
    canvas = np.full((rows * height + (rows - 1) * gap, cols * width + (cols - 1) * gap, 3), 255, np.uint8)
    for r, row in enumerate(panels):
        for c, panel in enumerate(row):
            y, x = r * (height + gap), c * (width + gap)
            canvas[y : y + height, x : x + width] = panel
    return canvas


def figure3_grid(
    images: torch.Tensor,
    depth: torch.Tensor,
    alpha: torch.Tensor | None = None,
    mu: torch.Tensor | None = None,
    gap: int = 4,
) -> np.ndarray:
    """The paper's Figure 3: one column per image; rows input image, predicted depth, mixture weight (blue 0, white
    0.5, red 1) and relative difference of the component means. Without ``alpha``/``mu`` (a baseline model) only
    the first two rows.

    Args:
        images: ``(N, 3, H, W)`` in ``[0, 1]``.
        depth: ``(N, 1, H, W)`` selected depth.
        alpha: ``(N, 1, H, W)`` mixture weight, or ``None``.
        mu: ``(N, 2, H, W)`` component disparity means, or ``None`` (given together with ``alpha``).
        gap: white pixels between panels.

    Returns:
        ``(R H + (R - 1) gap, N W + (N - 1) gap, 3)`` uint8 RGB with R = 4 (or 2).
    """
    if images.ndim != 4:
        raise ValueError(f"images must be (N, 3, H, W), got {tuple(images.shape)}")
    n, size = images.shape[0], tuple(images.shape[-2:])
    _check_batch("images", images, 3, n, size)
    _check_batch("depth", depth, 1, n, size)
    if (alpha is None) != (mu is None):
        raise ValueError("give both alpha and mu (mixture model) or neither (baseline model)")
    if alpha is not None:
        _check_batch("alpha", alpha, 1, n, size)
        _check_batch("mu", mu, 2, n, size)
    if gap < 0:
        raise ValueError(f"gap must be non-negative, got {gap}")
    rows = [[to_uint8_image(images[i]) for i in range(n)], [colorize_depth(depth[i]) for i in range(n)]]
    if alpha is not None:
        rows.append([colorize_alpha(alpha[i]) for i in range(n)])
        rows.append([colorize_relative_difference(mu[i]) for i in range(n)])
    return _tile(rows, gap)


def selection_rule(method: object) -> dict[str, float | None]:
    """A mixture method's inference rule (``alpha_threshold``, ``nearer_threshold``) as
    :func:`figure4_row_profile`'s ``threshold`` and ``nearer_threshold`` (eq. 14 where the method has none)."""
    return {
        "threshold": getattr(method, "alpha_threshold", 0.5),
        "nearer_threshold": getattr(method, "nearer_threshold", None),
    }


def figure4_row_profile(
    mu: torch.Tensor | np.ndarray,
    alpha: torch.Tensor | np.ndarray,
    row: int,
    depth_gt: torch.Tensor | np.ndarray | None = None,
    columns: tuple[int, int] | None = None,
    step: int | None = None,
    width: int = 900,
    height: int = 420,
    threshold: float = 0.5,
    nearer_threshold: float | None = None,
) -> Figure:
    """The paper's Figure 4: depth of both mixture components along image row ``row``; the component selected by
    the mixture weight (component 1 where ``alpha < threshold``, the model's ``alpha_threshold``, or its
    ``nearer_threshold`` rule) is drawn with bold filled markers, the other with thin open ones; ground truth (if
    given, 0 = invalid) as a black line.

    Args:
        mu: ``(2, H, W)`` component disparity means (1/m).
        alpha: ``(H, W)`` mixture weight.
        row: image row.
        depth_gt: ``(H, W)`` ground-truth depth or ``None``.
        columns: ``(start, stop)`` column range to show (default the whole row).
        step: plot every ``step``-th column (default: markers at least 12 px apart).
        width, height: size in pixels of the PNG.
        threshold: alpha from which component 2 is the selected one (0.5: paper eq. 14).
        nearer_threshold: ``None`` or the depth-order rule of :func:`mixdepth.core.distribution.second_selected`.

    Returns:
        the matplotlib figure (:func:`mixdepth.report.plots.save_plot` writes PNG and PDF).
    """
    mu_np, alpha_np = np.squeeze(_numpy(mu)), np.squeeze(_numpy(alpha))
    if mu_np.ndim != 3 or mu_np.shape[0] != 2:
        raise ValueError(f"mu must be (2, H, W), got {tuple(mu.shape)}")
    if alpha_np.shape != mu_np.shape[1:]:
        raise ValueError(f"alpha must be (H, W) = {mu_np.shape[1:]}, got {tuple(alpha.shape)}")
    h, w = alpha_np.shape
    if not 0 <= row < h:
        raise ValueError(f"row must be in [0, {h}), got {row}")
    start, stop = columns if columns is not None else (0, w)
    if not 0 <= start < stop <= w:
        raise ValueError(f"columns must satisfy 0 <= start < stop <= {w}, got {columns}")
    if step is None:
        step = max(1, int(np.ceil((stop - start) * 12 / max(width - 90, 1))))
    if step < 1:
        raise ValueError(f"step must be positive, got {step}")
    cols = np.arange(start, stop, step)
    depth_components = 1.0 / np.clip(mu_np[:, row, cols].astype(np.float64), 1e-9, None)
    row_mu = torch.as_tensor(mu_np[:, row, cols])[None, :, None]
    row_alpha = torch.as_tensor(alpha_np[row, cols])[None, None, None]
    selected_second = second_selected(row_mu, row_alpha, threshold, nearer_threshold)[0, 0, 0].numpy()
    series = []
    if depth_gt is not None:
        gt = np.squeeze(_numpy(depth_gt)).astype(np.float64)
        if gt.shape != (h, w):
            raise ValueError(f"depth_gt must be (H, W) = {(h, w)}, got {gt.shape}")
        gt_row = gt[row, cols]
        series.append(LineSeries(np.where(gt_row > 0, gt_row, np.nan), GROUND_TRUTH_COLOR, "ground truth", 2))
    for k in range(2):
        selected = selected_second if k == 1 else ~selected_second
        markers = [(~selected, 5, False), (selected, 8, True)]
        series.append(LineSeries(depth_components[k], COMPONENT_COLORS[k], f"component {k + 1}", 1, markers))
    return line_plot(
        cols.astype(np.float64),
        series,
        width=width,
        height=height,
        x_label="column (px)",
        y_label="depth (m)",
        title=f"row {row}: bold = selected component",
    )


def side_by_side_depth(
    images: torch.Tensor,
    depth_a: torch.Tensor,
    depth_b: torch.Tensor,
    labels: Sequence[str] = ("run A", "run B"),
    gap: int = 4,
    header: int = 22,
) -> np.ndarray:
    """One row per image: input, depth of run A, depth of run B, both depths on the same colour scale.

    Args:
        images: ``(N, 3, H, W)``; depth_a, depth_b: ``(N, 1, H, W)``.
        labels: column titles of the two runs (written in a ``header``-pixel strip on top; 0 for none).

    Returns:
        ``(header + N H + (N - 1) gap, 3 W + 2 gap, 3)`` uint8 RGB.
    """
    if images.ndim != 4:
        raise ValueError(f"images must be (N, 3, H, W), got {tuple(images.shape)}")
    n, size = images.shape[0], tuple(images.shape[-2:])
    _check_batch("images", images, 3, n, size)
    _check_batch("depth_a", depth_a, 1, n, size)
    _check_batch("depth_b", depth_b, 1, n, size)
    if len(labels) != 2:
        raise ValueError(f"labels must name the two runs, got {labels}")
    rows = []
    for i in range(n):
        shared = disparity_range([depth_a[i], depth_b[i]])
        rows.append(
            [
                to_uint8_image(images[i]),
                colorize_depth(depth_a[i], disp_range=shared),
                colorize_depth(depth_b[i], disp_range=shared),
            ]
        )
    grid = _tile(rows, gap)
    if header <= 0:
        return grid
    strip = np.full((header, grid.shape[1], 3), 255, np.uint8)
    width = size[1]
    for index, text in enumerate(["input", *labels]):
        x = index * (width + gap) + 3
        cv2.putText(strip, str(text), (x, header - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    return np.concatenate([strip, grid], axis=0)


@torch.no_grad()
def predict_batch(system: Any, images: torch.Tensor, input_size: tuple[int, int] | None = None) -> dict:
    """``system.predict_depth`` for ``images`` ``(N, 3, H, W)``, resized to the network ``input_size`` first (if
    given) and predicted back at ``(H, W)``."""
    size = tuple(images.shape[-2:])
    x = images
    if input_size is not None and tuple(input_size) != size:
        x = torch.nn.functional.interpolate(images, size=tuple(input_size), mode="bilinear", align_corners=False)
    return system.predict_depth(x, size=size)


def depth_at_training_size(
    system: Any, config: dict, images: torch.Tensor, device: torch.device | str = "cpu"
) -> torch.Tensor:
    """Depth ``(N, 1, H, W)`` (on the CPU) of a loaded model for ``images`` ``(N, 3, H, W)``, which it sees at the
    input size of its training ``config``."""
    size = (config["data"]["height"], config["data"]["width"])
    return predict_batch(system.to(device), images.to(device), size)["depth"].cpu()


def checkpoint_depths(
    checkpoints: Sequence[str | Path], images: torch.Tensor, device: torch.device | str = "cpu"
) -> list[torch.Tensor]:
    """:func:`depth_at_training_size` of each checkpoint for the same ``images`` ``(N, 3, H, W)``."""
    from mixdepth.checkpoint import load_system

    return [depth_at_training_size(*load_system(ckpt), images, device) for ckpt in checkpoints]


def compare_checkpoints(
    ckpt_a: str | Path,
    ckpt_b: str | Path,
    images: torch.Tensor,
    labels: Sequence[str] | None = None,
    device: torch.device | str = "cpu",
) -> np.ndarray:
    """:func:`side_by_side_depth` of two checkpoints on the same ``images`` ``(N, 3, H, W)`` (see
    :func:`checkpoint_depths`). Default labels: the run directories' names."""
    depths = checkpoint_depths([ckpt_a, ckpt_b], images, device)
    if labels is None:
        labels = [Path(c).resolve().parent.parent.name or str(c) for c in (ckpt_a, ckpt_b)]
    return side_by_side_depth(images.cpu(), depths[0], depths[1], labels)


def compare_row_profiles(
    depths: dict[str, torch.Tensor | np.ndarray],
    row: int,
    depth_gt: torch.Tensor | np.ndarray | None = None,
    width: int = 900,
    height: int = 420,
) -> Figure:
    """Depth of several runs along image row ``row`` in one plot (e.g. baseline against mixture), ground truth (if
    given, 0 = invalid) in black.

    Args:
        depths: ``{label: (H, W) depth}``, all of one size.
        row: image row.

    Returns:
        the matplotlib figure.
    """
    maps = {label: np.squeeze(_numpy(d)).astype(np.float64) for label, d in depths.items()}
    shapes = {m.shape for m in maps.values()}
    if not maps or len(shapes) != 1 or len(next(iter(shapes))) != 2:
        raise ValueError(f"depths must be (H, W) maps of one size, got {[m.shape for m in maps.values()]}")
    h, w = next(iter(shapes))
    if not 0 <= row < h:
        raise ValueError(f"row must be in [0, {h}), got {row}")
    series = []
    if depth_gt is not None:
        gt = np.squeeze(_numpy(depth_gt)).astype(np.float64)
        if gt.shape != (h, w):
            raise ValueError(f"depth_gt must be (H, W) = {(h, w)}, got {gt.shape}")
        series.append(LineSeries(np.where(gt[row] > 0, gt[row], np.nan), GROUND_TRUTH_COLOR, "ground truth", 2))
    for index, (label, depth) in enumerate(maps.items()):
        series.append(LineSeries(depth[row], COMPONENT_COLORS[index % 2] if index < 2 else (30, 150, 60), label, 2))
    x = np.arange(w, dtype=np.float64)
    return line_plot(x, series, width, height, x_label="column (px)", y_label="depth (m)", title=f"row {row}")


def save_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Write an ``(H, W, 3)`` uint8 RGB image as PNG (creating the folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), np.ascontiguousarray(rgb[..., ::-1])):
        raise OSError(f"cannot write {path}")
    return path


@torch.no_grad()
def save_eval_figures(
    system: Any,
    batches: Iterable[dict[str, Any]],
    output_dir: str | Path,
    num_images: int = 4,
    row: float = 0.5,
    ply: bool = False,
    ply_binary: bool = True,
    device: torch.device | str = "cpu",
) -> list[Path]:
    """Figures for the first ``num_images`` images of evaluation ``batches`` (dataset samples with ``inputs["0"]``,
    ``K`` and optionally ``depth_gt``), predicted at the ground-truth size when there is one.

    Writes under ``output_dir``: ``figure3_grid.png`` (all images), per image ``NNN_profile.png`` and its vector
    ``NNN_profile.pdf`` (Figure 4 at row ``row * H``, mixture models only) and with ``ply`` a coloured
    ``NNN_pointcloud.ply`` of the prediction.

    Returns:
        the written paths.
    """
    if num_images < 1:
        raise ValueError(f"num_images must be positive, got {num_images}")
    if not 0.0 <= row <= 1.0:
        raise ValueError(f"row is a fraction of the image height in [0, 1], got {row}")
    system.eval().to(device)
    output_dir = Path(output_dir)
    collected: dict[str, list[torch.Tensor]] = {"image": [], "depth": [], "alpha": [], "mu": []}
    written = []
    for batch in batches:
        image = batch["inputs"]["0"].to(device)
        gt = batch.get("depth_gt")
        size = tuple(gt.shape[-2:]) if gt is not None else tuple(image.shape[-2:])
        pred = system.predict_depth(image, size=size)
        shown = torch.nn.functional.interpolate(image, size=size, mode="bilinear", align_corners=False)
        K = scale_intrinsics(batch["K"].double(), tuple(image.shape[-2:]), size)
        for i in range(image.shape[0]):
            index = len(collected["image"])
            if index >= num_images:
                break
            collected["image"].append(shown[i].cpu())
            collected["depth"].append(pred["depth"][i].cpu())
            if "alpha" in pred:
                collected["alpha"].append(pred["alpha"][i].cpu())
                collected["mu"].append(pred["mu"][i].cpu())
                gt_i = gt[i, 0] if gt is not None else None
                profile = figure4_row_profile(
                    pred["mu"][i],
                    pred["alpha"][i],
                    int(row * (size[0] - 1)),
                    gt_i,
                    **selection_rule(system.method),
                )
                written.extend(save_plot(profile, output_dir / f"{index:03d}_profile.png"))
            if ply:
                points, colors = depth_to_pointcloud(pred["depth"][i], K[i], shown[i])
                written.append(write_ply(output_dir / f"{index:03d}_pointcloud.ply", points, colors, ply_binary))
        if len(collected["image"]) >= num_images:
            break
    if not collected["image"]:
        raise ValueError("no images in the evaluation batches")
    stack = {k: torch.stack(v) if v else None for k, v in collected.items()}
    grid = figure3_grid(stack["image"], stack["depth"], stack["alpha"], stack["mu"])
    written.insert(0, save_png(output_dir / "figure3_grid.png", grid))
    return written
