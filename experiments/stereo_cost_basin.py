"""Can a stereo photometric loss find the synthetic objects? The cost curve per pixel, and its basin around the truth.

For every pixel of the synthetic test split, the photometric error (SSIM + L1, the training loss's per-pixel error)
of the left target against the right image shifted by a constant disparity ``d`` is a 1-D cost curve over ``d``
(a stereo cost volume). With the ground-truth disparity ``d*`` this prints, for object interiors binned by depth
and for the rest of the image:

* how often the curve's global minimum lies within 1 px of ``d*`` (does the data carry the signal at all?);
* the basin: from ``d*`` outwards the cost rises until its first local maximum; the median half-width (px) of that
  basin. Gradient descent on the depth can reach ``d*`` only from inside it;
* the coherent basin: the same, for the cost summed over a region's pixels of one image when every pixel's
  disparity is off its truth by the same ``delta`` (what a network that moves a whole object at once sees; per-pixel
  curves are ragged with 8-bit noise where the texture is weak, their sum is not); the median over images;
* with ``--run``, the trained model's prediction: median ``|d_pred - d*|`` and the share of pixels whose prediction
  lies inside the basin.

No training, no change to any run or metric: a diagnostic for docs/results/synthetic.md.

    python experiments/stereo_cost_basin.py [--run logs/research/RUN] [--samples 16] [--height 64 --width 320]
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import kornia
import torch
import torch.nn.functional as F

from mixdepth.core.photometric import photometric_error
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.data.synthetic_layout import SceneLayout
from mixdepth.data.synthetic_scene import STEREO_BASELINE

REGIONS = ("object 0-10 m", "object 10-20 m", "object >= 20 m", "rest")


def shift_right_image(right: torch.Tensor, disparity: float | torch.Tensor) -> torch.Tensor:
    """``(B, 3, H, W)`` right image sampled at ``x - disparity`` (a left target's view of it at that disparity):
    ``disparity`` is one number for every pixel or an ``(H, W)`` map, in pixels; the border repeats outside."""
    batch, _, height, width = right.shape
    grid_y, xs = torch.meshgrid(
        torch.arange(height, dtype=right.dtype), torch.arange(width, dtype=right.dtype), indexing="ij"
    )
    grid_x = xs - torch.as_tensor(disparity).to(right.dtype)
    grid = torch.stack([2 * grid_x / (width - 1) - 1, 2 * grid_y / (height - 1) - 1], dim=-1)
    return F.grid_sample(right, grid.expand(batch, -1, -1, -1), align_corners=True, padding_mode="border")


def basin_half_width(cost: torch.Tensor, hypotheses: torch.Tensor, truth: torch.Tensor) -> torch.Tensor:
    """Per pixel, the smaller distance (px) from ``d*`` to the first local maximum of the cost on either side.

    Args:
        cost: ``(D, N)`` cost per hypothesis and pixel.
        hypotheses: ``(D,)`` increasing disparities.
        truth: ``(N,)`` ground-truth disparities.
    """
    start = torch.searchsorted(hypotheses, truth).clamp(1, len(hypotheses) - 2)
    rises = cost[1:] > cost[:-1]  # (D-1, N): the cost increases from hypothesis k to k+1
    index = torch.arange(len(hypotheses) - 1)[:, None]
    # Going right from start: the first k >= start where the cost falls again ends the basin.
    falls_right = (~rises) & (index >= start[None])
    right_end = torch.where(falls_right, index, len(hypotheses) - 1).min(0).values
    # Going left from start: the first k < start (scanning down) where the cost rises towards start ends the basin.
    rises_left = rises & (index < start[None] - 1)
    left_end = torch.where(rises_left, index + 1, 0).max(0).values
    return torch.minimum(hypotheses[right_end] - truth, truth - hypotheses[left_end]).clamp(min=0)


COHERENT_STEPS = 64  # +-16 px around the truth in the 0.25 px steps of the hypotheses


def coherent_basin_half_width(cost: torch.Tensor, hypotheses: torch.Tensor, truth: torch.Tensor) -> float | None:
    """Basin half-width (px) of ``sum_pixels cost(d*_p + delta)`` over ``delta``; None if too few pixels stay in range.

    Args:
        cost: ``(D, N)`` cost per hypothesis and pixel.
        hypotheses: ``(D,)`` disparities in equal steps.
        truth: ``(N,)`` ground-truth disparities.
    """
    step = float(hypotheses[1] - hypotheses[0])
    offsets = torch.arange(-COHERENT_STEPS, COHERENT_STEPS + 1)
    index = torch.round((truth - hypotheses[0]) / step).long()[None] + offsets[:, None]  # (2S+1, N)
    usable = ((index >= 0) & (index < len(hypotheses))).all(0)
    if int(usable.sum()) < 20:
        return None
    summed = cost[:, usable].gather(0, index[:, usable]).sum(1, keepdim=True)  # (2S+1, 1)
    # Rounding each truth to the grid moves the summed minimum by a step or two: start from the lowest point within
    # 1 px of delta = 0, then walk out to the first local maximum on either side.
    near = (offsets.abs() * step <= 1.0).nonzero()[:, 0]
    start = near[summed[near, 0].argmin()]
    deltas = offsets.to(cost.dtype) * step
    return float(basin_half_width(summed, deltas, deltas[start : start + 1])[0])


@torch.no_grad()
def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=None, help="a trained mode-S run whose best.ckpt is read")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--height", type=int, default=64)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--max-disparity", type=float, default=48.0)
    parser.add_argument("--blur", type=float, default=0.0, help="Gaussian sigma (px) on both images before the cost")
    parser.add_argument("--seed", type=int, default=42, help="the data seed (the reproduction preset's: 42)")
    parser.add_argument("--object-texture-scale", type=float, default=1.0, help="SceneLayout.object_texture_scale")
    parser.add_argument("--object-texture-falloff", type=float, default=0.0, help="SceneLayout.object_texture_falloff")
    args = parser.parse_args()

    from boundary_breakdown import _window_any, object_mask  # noqa: PLC0415 - the sibling script (experiments/)

    layout = SceneLayout(
        object_texture_scale=args.object_texture_scale, object_texture_falloff=args.object_texture_falloff
    )
    dataset = SyntheticDataset(
        "test", args.samples, args.height, args.width, frame_ids=("0", "s"), seed=args.seed, layout=layout
    )
    focal = float(dataset.K[0, 0])
    system = None
    if args.run is not None:
        from mixdepth.checkpoint import load_system  # noqa: PLC0415

        system, _ = load_system(args.run / "checkpoints" / "best.ckpt")
        system.eval()
    hypotheses = torch.arange(0.0, args.max_disparity, 0.25)
    totals = {region: {"pixels": 0, "global_min_right": 0, "inside_basin": 0} for region in REGIONS}
    widths = {region: [] for region in REGIONS}
    coherent = {region: [] for region in REGIONS}
    errors = {region: [] for region in REGIONS}
    for index in range(len(dataset)):
        sample = dataset[index]
        left, right = sample["frames"]["0"][None], sample["frames"]["s"][None]
        if args.blur > 0:
            size = 2 * int(math.ceil(3 * args.blur)) + 1
            left, right = (
                kornia.filters.gaussian_blur2d(x, (size, size), (args.blur, args.blur)) for x in (left, right)
            )
        depth = sample["depth_gt"][0]
        truth = focal * STEREO_BASELINE / depth
        cost = torch.stack([photometric_error(shift_right_image(right, d), left)[0, 0] for d in hypotheses.tolist()])
        objects = object_mask(dataset, index)
        interior = ~_window_any(~objects)
        # The shifted image must stay inside the right view for the truth to be measurable.
        in_view = torch.arange(args.width)[None, :] - truth > 1
        regions = {
            "object 0-10 m": interior & (depth < 10),
            "object 10-20 m": interior & (depth >= 10) & (depth < 20),
            "object >= 20 m": interior & (depth >= 20),
            "rest": ~_window_any(objects),
        }
        predicted = None
        if system is not None:
            pred_depth = system.predict_depth(left, size=tuple(depth.shape))["depth"][0, 0]
            predicted = focal * STEREO_BASELINE / pred_depth
        for region, where in regions.items():
            where = where & in_view & (truth < args.max_disparity - 1)
            if not bool(where.any()):
                continue
            flat_cost, flat_truth = cost[:, where], truth[where]
            best = hypotheses[flat_cost.argmin(0)]
            width = basin_half_width(flat_cost, hypotheses, flat_truth)
            totals[region]["pixels"] += int(where.sum())
            totals[region]["global_min_right"] += int(((best - flat_truth).abs() <= 1.0).sum())
            widths[region].append(width)
            region_width = coherent_basin_half_width(flat_cost, hypotheses, flat_truth)
            if region_width is not None:
                coherent[region].append(region_width)
            if predicted is not None:
                error = (predicted[where] - flat_truth).abs()
                errors[region].append(error)
                totals[region]["inside_basin"] += int((error <= width).sum())
    report = {}
    for region in REGIONS:
        n = totals[region]["pixels"]
        if not n:
            continue
        row = {
            "pixels": n,
            "global_min_within_1px_%": 100.0 * totals[region]["global_min_right"] / n,
            "basin_half_width_median_px": float(torch.cat(widths[region]).median()),
            "coherent_basin_half_width_median_px": float(torch.tensor(coherent[region]).median())
            if coherent[region]
            else float("nan"),
        }
        if system is not None:
            row["pred_disparity_error_median_px"] = float(torch.cat(errors[region]).median())
            row["pred_inside_basin_%"] = 100.0 * totals[region]["inside_basin"] / n
        report[region] = {k: round(v, 2) if isinstance(v, float) else v for k, v in row.items()}
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()
