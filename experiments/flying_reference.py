"""How many flying points does a depth map that is exact except for a slight blur score on the synthetic test split?

Section 12 of docs/results/synthetic.md found every network of the log, even one trained on the ground truth, at
60-64 % FlyingPoints. This prints the pooled FlyingPoints (``flying_points_counts``, the metric's own definition)
of the ground truth degraded in three ways that any smooth network's output resembles, to size what the metric
gives a nearly right depth map: a 3x3 box blur of the disparity, the disparity downsampled by 2 and upsampled
bilinearly, and the ground truth shifted by one pixel sideways (a sharp step one pixel off). A network's output
is rarely that blurred but seldom exact either; a small leak across the step is sized by mixing 5 % or 20 % of
the 3x3 box blur into the exact disparity (or, for contrast, 20 % of the box blur of the depth into the depth).
Every map is counted on the foreground side (pixels whose GT depth is nearer the 3x3 window's foreground than its
background), the background side, and both. No training, no change to any run or metric: a reading aid.

    python experiments/flying_reference.py [--samples 64] [--height 64] [--width 320]
"""

from __future__ import annotations

import argparse

import torch
import torch.nn.functional as F
from boundary_breakdown import _flying, step_sides

from mixdepth.data.synthetic import SyntheticDataset

SIDES = ("foreground side", "background side", "both")


def degraded(gt: torch.Tensor) -> dict[str, torch.Tensor]:
    """``gt`` ``(H, W)`` metres -> each degraded depth map ``(H, W)`` (see the module docstring)."""
    disp = (1.0 / gt)[None, None]
    box = F.avg_pool2d(F.pad(disp, (1, 1, 1, 1), mode="replicate"), 3, stride=1)
    half = F.interpolate(F.avg_pool2d(disp, 2), size=tuple(gt.shape), mode="bilinear", align_corners=False)
    shifted = torch.cat([gt[:, :1], gt[:, :-1]], dim=1)
    depth_box = F.avg_pool2d(F.pad(gt[None, None], (1, 1, 1, 1), mode="replicate"), 3, stride=1)[0, 0]
    maps = {"3x3 box blur": 1.0 / box[0, 0], "half resolution, bilinear": 1.0 / half[0, 0], "1 px shift": shifted}
    for share in (0.05, 0.2):
        maps[f"{share:.0%} of the box blur in the disparity"] = 1.0 / ((1 - share) / gt + share * box[0, 0])
    maps["20% of the box blur of the depth in the depth"] = 0.8 * gt + 0.2 * depth_box
    return maps


def side_counts(depth: torch.Tensor, gt: torch.Tensor) -> dict[str, tuple[int, int]]:
    """``(flying, discontinuity pixels)`` of ``depth`` against ``gt`` (both ``(H, W)``) on each of ``SIDES``."""
    near, far, fg, bg = step_sides(gt)
    mask = near | far
    flying = _flying(depth, mask, fg, bg)
    sides = (near, far, mask)
    return {side: (int((flying & where).sum()), int(where.sum())) for side, where in zip(SIDES, sides, strict=True)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=64)
    parser.add_argument("--height", type=int, default=64)
    parser.add_argument("--width", type=int, default=320)
    args = parser.parse_args()
    dataset = SyntheticDataset("test", args.samples, args.height, args.width, ("s",))
    totals: dict[str, dict[str, list[int]]] = {}
    for index in range(len(dataset)):
        gt = dataset[index]["depth_gt"][0]
        for name, depth in degraded(gt).items():
            for side, (flying, pixels) in side_counts(depth, gt).items():
                total = totals.setdefault(name, {}).setdefault(side, [0, 0])
                total[0] += flying
                total[1] += pixels
    print(f"{len(dataset)} test images, {args.height}x{args.width}: pooled FlyingPoints of the degraded ground truth")
    print("| degraded map | " + " | ".join(SIDES) + " |")
    print("|---" * (len(SIDES) + 1) + "|")
    for name, by_side in totals.items():
        cells = [f"{100.0 * flying / max(pixels, 1):.1f} % of {pixels}" for flying, pixels in by_side.values()]
        print(f"| {name} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
