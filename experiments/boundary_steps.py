"""How large is the depth step at each kind of boundary, in metres and in stereo disparity pixels?

For a run's test split (its own data settings; the model is not used), every GT discontinuity pixel is sorted as
``boundary_sides.py`` sorts it (object or structure boundary, near or far side). Per side this prints the 10th,
50th and 90th percentiles of:

* the 3x3 window's GT foreground and background depths (metres) and the image row;
* the disparity step across the boundary, ``f b (1 / fg - 1 / bg)`` in pixels (``f`` the focal length of the
  target view in pixels, ``b`` the stereo baseline): how far apart the two hypotheses lie for a stereo match;
* the flying test's margin in disparity pixels at the background's end (``FLYING_MARGIN (bg - fg)`` of depth): how
  close to the background's disparity a far-side depth must come to stop counting as a flying point;

and the share of the side's pixels hidden in the right view by a nearer surface (``occluded_in_right`` on the GT
disparity): there the true disparity shows the nearer surface's colour, so a stereo-only loss cannot prefer it.

A boundary whose step is under a pixel is one the stereo photometric error barely tells apart from a smooth ramp.
With ``--costs N`` it also reads, on the first ``N`` scenes of the run's *validation* split (never the test split),
whether the photometric error itself prefers each side pixel's true depth: its error (SSIM + L1, the training
loss's) at the GT disparity against that at the other side's, and at the midway disparity, the rest of the image at
its GT disparity (``side_costs``), on all of a side's pixels and on its pixels visible in the right view only.
With ``--flying`` it reads the run's own test predictions too: of each side's pixels where the selected depth flies,
the share hidden in the right view (``hidden_flying``).
No training, no change to any run or metric: a reading aid for docs/results/synthetic.md (section 36).

    python experiments/boundary_steps.py logs/research/RUN [...] [--costs 16 [--window shiftable]] [--flying]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from boundary_breakdown import FLYING_MARGIN, ScoredRun, _flying
from boundary_sides import SIDES, _sides, run_split
from stereo_cost_basin import shift_right_image

from mixdepth.core.photometric import photometric_error
from mixdepth.data.synthetic_scene import STEREO_BASELINE
from mixdepth.losses.reprojection import best_window_errors

QUANTILES = (0.1, 0.5, 0.9)
# The loss's error windows side_costs reads: paper eq. 7's, and the best of the nine containing the pixel.
COST_WINDOWS = ("centred", "shiftable")


def disparity_step_px(fg: torch.Tensor, bg: torch.Tensor, focal_px: float, baseline_m: float) -> torch.Tensor:
    """``f b (1 / fg - 1 / bg)``: the disparity, in pixels, between a foreground at ``fg`` and a background at
    ``bg`` metres (any matching shapes) for a stereo pair ``baseline_m`` apart with focal length ``focal_px``."""
    if not (focal_px > 0 and baseline_m > 0):
        raise ValueError(f"focal_px and baseline_m must be positive, got {focal_px!r} and {baseline_m!r}")
    if bool((fg <= 0).any()) or bool((bg < fg).any()):
        raise ValueError("depths must satisfy 0 < fg <= bg")
    return focal_px * baseline_m * (1.0 / fg.double() - 1.0 / bg.double())


def side_steps(dataset, valid_range: tuple[float, float], baseline_m: float) -> dict[str, dict[str, list[float]]]:
    """Per side of :data:`boundary_sides.SIDES`, the pixel count, the share (%) hidden in the right view
    (:func:`occluded_in_right`) and the percentiles (:data:`QUANTILES`) of the foreground and background depths,
    the image row, the disparity step and the flying margin in pixels, over every
    image of ``dataset`` (samples with ``depth_gt (1, H, W)`` and ``K (3, 3)``), for a stereo pair ``baseline_m``
    apart (the test split carries no stereo frame)."""
    gathered: dict[str, list[torch.Tensor]] = {side: [] for side in SIDES}
    for index in range(len(dataset)):
        sample = dataset[index]
        gt = sample["depth_gt"][0]
        valid = (gt > valid_range[0]) & (gt < valid_range[1])
        focal = float(sample["K"][0, 0])
        masks, _, fg, bg = _sides(dataset, index, gt, valid)
        rows = torch.arange(gt.shape[0], dtype=torch.float64)[:, None].expand(gt.shape)
        hidden = occluded_in_right(gt_disparity(gt, focal, baseline_m))
        for side in SIDES:
            where = masks[side]
            near_fg, far_bg = fg[where], bg[where]
            step = disparity_step_px(near_fg, far_bg, focal, baseline_m)
            margin = disparity_step_px(far_bg - FLYING_MARGIN * (far_bg - near_fg), far_bg, focal, baseline_m)
            columns = [near_fg, far_bg, rows[where], step, margin, hidden[where].double()]
            gathered[side].append(torch.stack(columns, dim=1))
    names = ("fg m", "bg m", "row", "disparity step px", "flying margin px")
    out = {}
    for side, parts in gathered.items():
        values = torch.cat(parts) if parts else torch.empty(0, len(names) + 1, dtype=torch.float64)
        out[side] = {"pixels": [float(len(values))]}
        if len(values):
            out[side]["occluded in right %"] = round(100.0 * float(values[:, -1].mean()), 2)
            q = torch.tensor(QUANTILES, dtype=torch.float64)
            for column, name in enumerate(names):
                out[side][name] = [round(float(v), 3) for v in values[:, column].quantile(q)]
    return out


def gt_disparity(gt: torch.Tensor, focal_px: float, baseline_m: float) -> torch.Tensor:
    """``(H, W)`` float64 stereo disparity (px) of a ``(H, W)`` GT depth map; no-GT pixels (depth 0) take 0, so
    they hide nothing in :func:`occluded_in_right`."""
    return torch.where(gt > 0, focal_px * baseline_m / gt.double(), 0.0)


def _percent(count: int, of: int) -> float:
    return round(100.0 * count / max(of, 1), 2)


def occluded_in_right(disparity: torch.Tensor, step: float = 0.5) -> torch.Tensor:
    """``(H, W)`` bool: the left-view pixels hidden in the right view by a nearer surface, from a ``(H, W)``
    disparity map (px; the right view sees left pixel ``x`` at ``x - d(x)``).

    Pixel ``x`` is hidden when a pixel ``x' > x`` of larger disparity (by more than ``step``) lands within half a
    pixel of it (``|x' - d(x') - (x - d(x))| <= 0.5``): the nearer surface's samples lie one pixel apart in the
    right view, so one of them falls that close to every point it covers. Unlike a running minimum of ``x' - d(x')``
    this leaves visible the background that a thin foreground does not reach. Those are the pixels whose true
    disparity shows the nearer surface's colour in a stereo-only (mode S) loss.
    """
    if disparity.dim() != 2:
        raise ValueError(f"disparity must be (H, W), got {tuple(disparity.shape)}")
    width = disparity.shape[1]
    d = disparity.double()
    lands = torch.arange(width, dtype=torch.float64) - d  # (H, W): where each pixel lands in the right view
    to_the_right = torch.ones(width, width, dtype=torch.bool).triu(1)  # [x, x']: x' > x
    nearer = d[:, None, :] > d[:, :, None] + step  # (H, x, x')
    close = (lands[:, None, :] - lands[:, :, None]).abs() <= 0.5
    return (nearer & close & to_the_right).any(dim=2)


def _error_at(left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor, window: str) -> torch.Tensor:
    """``(H, W)`` photometric error (SSIM + L1) of ``left`` against ``right`` shifted by ``disparity`` (px)."""
    errors = photometric_error(shift_right_image(right, disparity), left)
    return (errors if window == "centred" else best_window_errors(errors)[0])[0, 0]


def side_costs(dataset, baseline_m: float, window: str = "centred") -> dict[str, dict[str, float]]:
    """Per side, the share (%) of its pixels where the photometric error at the GT disparity is below that at the
    other side's disparity, and below that at the midway disparity; the share hidden in the right view
    (:func:`occluded_in_right` on the GT disparity) and, of the visible ones only, the share where the truth beats the
    other side's disparity. The near-side pixels of an image take the
    other hypothesis together (the far-side ones, together, in a second pass) while every other pixel stays at its
    GT disparity. ``window`` is the loss's ``error_window``: ``"centred"`` (paper eq. 7) or ``"shiftable"`` (each
    pixel's error from the best of the nine 3x3 windows containing it, as ``model.error_window=shiftable`` trains).
    Samples need ``depth_gt (1, H, W)``, ``K (3, 3)`` and ``frames`` ``"0"`` and ``"s"`` (the right view
    ``baseline_m`` away)."""
    if window not in COST_WINDOWS:
        raise ValueError(f"window must be one of {COST_WINDOWS}, got {window!r}")
    keys = ("truth below other side", "truth below midway")
    visible_key = "truth below other side, visible"
    counts = {side: dict.fromkeys(("pixels", "visible", *keys, visible_key), 0) for side in SIDES}
    for index in range(len(dataset)):
        sample = dataset[index]
        gt = sample["depth_gt"][0]
        focal = float(sample["K"][0, 0])
        left, right = sample["frames"]["0"][None], sample["frames"]["s"][None]
        masks, _, fg, bg = _sides(dataset, index, gt, gt > 0)
        truth = focal * baseline_m / gt.double()
        at_truth = _error_at(left, right, truth, window)
        visible = ~occluded_in_right(gt_disparity(gt, focal, baseline_m))
        for sides_of_kind, on_near in (
            (("object near", "structure near"), True),
            (("object far", "structure far"), False),
        ):
            moved = masks[sides_of_kind[0]] | masks[sides_of_kind[1]]
            # fg and bg are finite at every discontinuity pixel; every other pixel keeps its GT depth.
            other = focal * baseline_m / torch.where(moved, bg if on_near else fg, gt.double())
            midway = (truth + other) / 2
            at_other, at_midway = (_error_at(left, right, d, window) for d in (other, midway))
            for side in sides_of_kind:
                where = masks[side]
                row = counts[side]
                row["pixels"] += int(where.sum())
                row["visible"] += int((where & visible).sum())
                row[keys[0]] += int((at_truth < at_other)[where].sum())
                row[keys[1]] += int((at_truth < at_midway)[where].sum())
                row[visible_key] += int((at_truth < at_other)[where & visible].sum())
    return {
        side: {
            "pixels": row["pixels"],
            **{k: _percent(row[k], row["pixels"]) for k in keys},
            "occluded in right %": _percent(row["pixels"] - row["visible"], row["pixels"]),
            visible_key: _percent(row[visible_key], row["visible"]),
        }
        for side, row in counts.items()
    }


@torch.no_grad()
def hidden_flying(scored, baseline_m: float) -> dict[str, dict[str, float]]:
    """Per side, on the test split: the share (%) of its pixels hidden in the right view (:func:`occluded_in_right`
    on the GT disparity) and, of those where the run's selected depth flies, the share hidden. ``scored`` is a
    :class:`boundary_breakdown.ScoredRun` (``dataset`` samples with ``depth_gt`` and ``K``; ``scored_components``
    gives ``gt``, ``pred`` and ``valid`` per image)."""
    counts = {side: dict.fromkeys(("pixels", "hidden", "flying", "flying hidden"), 0) for side in SIDES}
    for index in range(len(scored.dataset)):
        result = scored.scored_components(index)
        gt, pred = result["gt"], result["pred"]
        focal = float(scored.dataset[index]["K"][0, 0])
        hidden = occluded_in_right(gt_disparity(gt, focal, baseline_m))
        masks, _, fg, bg = _sides(scored.dataset, index, gt, result["valid"])
        for side in SIDES:
            where = masks[side]
            flying = _flying(pred, where, fg, bg)
            row = counts[side]
            row["pixels"] += int(where.sum())
            row["hidden"] += int((where & hidden).sum())
            row["flying"] += int(flying.sum())
            row["flying hidden"] += int((flying & hidden).sum())
    return {
        side: {
            "pixels": row["pixels"],
            "hidden %": _percent(row["hidden"], row["pixels"]),
            "flying %": _percent(row["flying"], row["pixels"]),
            "of the flying, hidden %": _percent(row["flying hidden"], row["flying"]),
        }
        for side, row in counts.items()
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--costs", type=int, default=0, help="validation scenes for side_costs (0: not read)")
    parser.add_argument("--window", choices=COST_WINDOWS, default="centred", help="side_costs' window")
    parser.add_argument("--flying", action="store_true", help="also the share of the flying pixels hidden (model)")
    args = parser.parse_args()
    for run in args.runs:
        scored = ScoredRun(run)
        baseline = scored.dataset.stereo_baseline or STEREO_BASELINE  # None: the renderer's default
        report = {"test": side_steps(scored.dataset, scored.range, baseline)}
        if args.flying:
            report["hidden_flying"] = hidden_flying(scored, baseline)
        if args.costs > 0:
            report["val_costs"] = side_costs(run_split(scored, args.costs), baseline, args.window)
        print(run.name, json.dumps(report), flush=True)


if __name__ == "__main__":
    main()
