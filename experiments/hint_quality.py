"""How right is the stereo hint at boundaries, and what does a left-right consistency check keep?

For validation samples of the synthetic preset (64x320 unless told otherwise; never the test split) this computes
``mixdepth.losses.depth_hints.stereo_hint`` as training does (target view against its stereo partner, the data's
depth range, the SSIM window ``--window``) and again with its left-right check of ``--lr-px`` pixels (the partner
swept against the target too; the hint dropped where the two disagree). Per kind of GT discontinuity pixel (object /
structure boundary, near / far side, as in ``boundary_sides.py``) and for all pixels it prints how often the hint
lies on its own side, flies, or lies on the other side, before and after the check, and how many pixels the check
keeps. No training, no change to any run or metric: a reading aid for docs/results/synthetic.md.

    python experiments/hint_quality.py [--samples 16] [--window centred|shiftable] [--lr-px 1.0]
    python experiments/hint_quality.py --figure FILE.png [--images 0 1 2]   # the hints as pictures, no table
    python experiments/hint_quality.py --run logs/research/RUN [--window shiftable]   # where it wins against RUN
    python experiments/hint_quality.py --fit-images 2   # on overfit_fit.py's fitted images, both windows

With ``--fit-images N`` it prints, for the first ``N`` training scenes that ``overfit_fit.py`` fits (a training
split, as that script), where each window's hint lies in the gap at the discontinuity pixels, in
``overfit_fit.gap_positions``' table (its background side split by where the stereo partner sees it): the hint a
hinted fit of those images is pulled towards.

With ``--run`` the table is instead about training: on the run's own validation split it compares the hint's
error with the error of the run's (best checkpoint's) predicted depth warped the same way (the comparison
``hint_loss_map`` makes in the loss, at the finest scale and full resolution), and prints per kind of pixel how
often the hint wins there, and, among the pixels where it wins, where the hint lies and where the prediction lies
(own side / flying / other side). A hint that is right at the outline but loses there never pulls the model.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch
from boundary_breakdown import ScoredRun, _flying, _other_side, write_grid
from boundary_sides import SIDES, _sides, run_split
from omegaconf import OmegaConf

from mixdepth.core.photometric import SSIM_WEIGHT, photometric_error
from mixdepth.core.propagation import warp
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.losses.depth_hints import HINT_WINDOWS, stereo_hint
from mixdepth.losses.reprojection import INVALID_ERROR
from mixdepth.viz.colormaps import colorize_depth, disparity_range, to_uint8_image

# The depth range the hint sweeps in training: the synthetic data config's own, read rather than copied.
SYNTHETIC_DATA_CONFIG = Path(__file__).resolve().parents[1] / "conf" / "data" / "synthetic.yaml"
DEPTH_RANGE = tuple(OmegaConf.load(SYNTHETIC_DATA_CONFIG).depth_range)
KINDS = ("object near", "object far", "structure near", "structure far", "all boundary", "all pixels")


def figure(dataset: SyntheticDataset, path: Path, indices: list[int], lr_px: float, zoom: int = 2) -> None:
    """Per validation image a row: the input, the GT depth, the centred window's hint, the shiftable window's hint,
    and the shiftable hint after the left-right check with the dropped pixels black (one colour scale per row)."""
    rows = []
    for index in indices:
        sample = dataset[index]
        left, right = sample["frames"]["0"][None], sample["frames"]["s"][None]
        K, T = sample["K"][None], sample["T_stereo"][None]
        with torch.no_grad():
            hints = [stereo_hint(right, left, K, T, DEPTH_RANGE, window=window) for window in HINT_WINDOWS]
            checked = stereo_hint(right, left, K, T, DEPTH_RANGE, window="shiftable", lr_check_px=lr_px)
        gt = sample["depth_gt"][0]
        depths = [1.0 / hint.disp[0, 0] for hint in hints]
        disp_range = disparity_range([gt, *depths])
        tiles = [to_uint8_image(sample["inputs"]["0"]), colorize_depth(gt, disp_range=disp_range)]
        tiles += [colorize_depth(depth, disp_range=disp_range) for depth in depths]
        dropped = colorize_depth(1.0 / checked.disp[0, 0], disp_range=disp_range)
        dropped[(checked.error[0, 0] >= INVALID_ERROR).numpy()] = 0
        rows.append(np.concatenate([*tiles, dropped], axis=1))
    write_grid(rows, path, zoom)


def _kind_masks(dataset: SyntheticDataset, index: int, gt: torch.Tensor) -> tuple[dict, torch.Tensor, ...]:
    """``(boundary masks by kind, near-side mask, fg, bg)`` of one ``(H, W)`` GT depth: ``boundary_sides.py``'s four
    sides and all boundary pixels (their union)."""
    by_side, near, fg, bg = _sides(dataset, index, gt, gt > 0)
    masks = {side: by_side[side] for side in SIDES}
    masks["all boundary"] = torch.stack(list(masks.values())).any(0)
    return masks, near, fg, bg


def _placement(
    depth: torch.Tensor, where: torch.Tensor, fg: torch.Tensor, bg: torch.Tensor, near: torch.Tensor
) -> tuple[torch.Tensor, ...]:
    """``(own, flying, other)`` masks of ``depth`` at the boundary pixels ``where``."""
    flying = _flying(depth, where, fg, bg)
    other = _other_side(depth, where, fg, bg, near)
    return where & ~flying & ~other, flying, other


@torch.no_grad()
def against_run(run: Path, samples: int, window: str, lr_px: float) -> None:
    """Print where the hint wins against ``run``'s predicted depth on the run's validation split (see the module)."""
    scored = ScoredRun(run)
    dataset = run_split(scored, samples)
    keys = ("pixels", "wins", *(f"{who} {place}" for who in ("hint", "pred") for place in ("own", "flying", "other")))
    counts = {kind: dict.fromkeys(keys, 0) for kind in KINDS[:-1]}
    for index in range(len(dataset)):
        sample = dataset[index]
        left, right = sample["frames"]["0"][None], sample["frames"]["s"][None]
        K, T = sample["K"][None], sample["T_stereo"][None]
        gt = sample["depth_gt"][0]
        hint = stereo_hint(right, left, K, T, DEPTH_RANGE, window=window, lr_check_px=lr_px)
        pred_depth = scored.system.predict_depth(sample["inputs"]["0"][None], size=tuple(left.shape[-2:]))["depth"]
        warped, valid = warp(right, 1.0 / pred_depth, K, T)
        pred_error = torch.where(valid, photometric_error(warped, left, SSIM_WEIGHT), INVALID_ERROR)
        wins = ((hint.error < pred_error) & (hint.error < INVALID_ERROR))[0, 0]
        masks, near, fg, bg = _kind_masks(dataset, index, gt)
        depths = (("hint", 1.0 / hint.disp[0, 0]), ("pred", pred_depth[0, 0]))
        for kind, where in masks.items():
            row, won = counts[kind], where & wins
            row["pixels"] += int(where.sum())
            row["wins"] += int(won.sum())
            for who, depth in depths:
                for place, mask in zip(("own", "flying", "other"), _placement(depth, won, fg, bg, near), strict=True):
                    row[f"{who} {place}"] += int(mask.sum())
    print(f"{run.name}: {len(dataset)} validation samples, window {window}, left-right check {lr_px:g} px")
    print("| pixels | count | hint wins (%) | there, hint: own / flying / other | prediction: own / flying / other |")
    print("|---|---|---|---|---|")
    for kind, row in counts.items():
        n, w = max(row["pixels"], 1), max(row["wins"], 1)
        hint_cells = " / ".join(f"{100 * row[f'hint {p}'] / w:.1f}" for p in ("own", "flying", "other"))
        pred_cells = " / ".join(f"{100 * row[f'pred {p}'] / w:.1f}" for p in ("own", "flying", "other"))
        print(f"| {kind} | {row['pixels']} | {100 * row['wins'] / n:.1f} | {hint_cells} | {pred_cells} |")


def fit_images_table(count: int) -> None:
    """The ``--fit-images`` report (module docstring)."""
    # overfit_fit's batch (and so its images) comes from the training config's synthetic preset.
    from overfit_fit import GAP_INTERVALS, batch_visibility, fit_batch, gap_positions

    from mixdepth.config import compose_config

    batch = fit_batch(compose_config("train", ["experiment=synthetic_repro", "mode=S"]), count, "self")
    visibility = batch_visibility(batch["depth_gt"], batch["K"], batch["T_stereo"])
    header = " | ".join(GAP_INTERVALS)
    print(f"{count} training images of overfit_fit.py; where the hint lies in the gap, % of the row's pixels")
    print(f"| window | row | {header} |")
    print("|---" * (len(GAP_INTERVALS) + 2) + "|")
    for window in HINT_WINDOWS:
        with torch.no_grad():
            hint = stereo_hint(batch["frames"]["s"], batch["frames"]["0"], batch["K"], batch["T_stereo"],
                               DEPTH_RANGE, window=window)  # fmt: skip
        for row, shares in gap_positions(1.0 / hint.disp, batch["depth_gt"], visibility).items():
            print(f"| {window} | {row} | " + " | ".join(f"{share:.1f}" for share in shares) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--lr-px", type=float, default=1.0)
    parser.add_argument("--height", type=int, default=64)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--window", choices=HINT_WINDOWS, default="centred")
    parser.add_argument("--figure", type=Path, default=None, help="PNG of the hints (must not exist)")
    parser.add_argument("--images", type=int, nargs="+", default=[0, 1, 2], help="validation images of the figure")
    parser.add_argument("--run", type=Path, default=None, help="where the hint wins against this run's prediction")
    parser.add_argument("--fit-images", type=int, default=None, help="the hint on overfit_fit.py's fitted images")
    args = parser.parse_args()
    if args.fit_images is not None:
        if args.fit_images < 1:
            parser.error("--fit-images must be positive")
        fit_images_table(args.fit_images)
        return
    if args.run is not None:
        against_run(args.run, args.samples, args.window, args.lr_px)
        return
    if args.figure is not None and args.figure.exists():
        raise SystemExit(f"{args.figure} exists; not overwriting")
    dataset = SyntheticDataset("val", args.samples, args.height, args.width, ("s",))
    if args.figure is not None:
        figure(dataset, args.figure, args.images, args.lr_px)
        print(f"wrote {args.figure}")
        return
    counts = {
        kind: dict.fromkeys(("pixels", "own", "flying", "other", "kept", "kept own", "kept other"), 0) for kind in KINDS
    }
    for index in range(len(dataset)):
        sample = dataset[index]
        left, right = sample["frames"]["0"][None], sample["frames"]["s"][None]
        K, T = sample["K"][None], sample["T_stereo"][None]
        with torch.no_grad():
            hint_left = stereo_hint(right, left, K, T, DEPTH_RANGE, window=args.window)
            checked = stereo_hint(right, left, K, T, DEPTH_RANGE, window=args.window, lr_check_px=args.lr_px)
        kept = checked.error[0, 0] < INVALID_ERROR
        depth = 1.0 / hint_left.disp[0, 0]
        gt = sample["depth_gt"][0]
        masks, near, fg, bg = _kind_masks(dataset, index, gt)
        for kind, where in masks.items():
            own, flying, other = _placement(depth, where, fg, bg, near)
            row = counts[kind]
            row["pixels"] += int(where.sum())
            row["own"] += int(own.sum())
            row["flying"] += int(flying.sum())
            row["other"] += int(other.sum())
            row["kept"] += int((where & kept).sum())
            row["kept own"] += int((own & kept).sum())
            row["kept other"] += int((other & kept).sum())
        # Every pixel: "own" is within 10 % of the GT depth, "flying" anything else.
        right_depth = (depth - gt).abs() <= 0.1 * gt
        row = counts["all pixels"]
        row["pixels"] += gt.numel()
        row["own"] += int(right_depth.sum())
        row["flying"] += int((~right_depth).sum())
        row["kept"] += int(kept.sum())
        row["kept own"] += int((right_depth & kept).sum())
    setting = f"window {args.window}, left-right check {args.lr_px:g} px"
    print(f"{len(dataset)} validation samples, {args.height}x{args.width}, {setting}")
    print("| pixels | count | own / flying / other (%) | kept by the check (%) | own / other among kept (%) |")
    print("|---|---|---|---|---|")
    for kind, row in counts.items():
        n, k = max(row["pixels"], 1), max(row["kept"], 1)
        print(
            f"| {kind} | {row['pixels']} | {100 * row['own'] / n:.1f} / {100 * row['flying'] / n:.1f} / "
            f"{100 * row['other'] / n:.1f} | {100 * row['kept'] / n:.1f} | "
            f"{100 * row['kept own'] / k:.1f} / {100 * row['kept other'] / k:.1f} |"
        )


if __name__ == "__main__":
    main()
