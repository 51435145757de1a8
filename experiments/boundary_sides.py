"""Which component does a mixture pick on each side of a boundary, and which one does training say wins there?

Builds on ``boundary_breakdown.py``: every GT discontinuity pixel (object or structure boundary) is on the *near*
side (its GT depth is nearer the 3x3 window's foreground than its background) or the *far* side. This prints, for
a trained mode-S mixture (a baseline gets the selected depth's rows only), per side and, on the test split, pooled
over the four sides (``all``), both sides of object boundaries again split by the foreground's GT depth (nearer or
farther than 10 m), and both sides of each kind split by the edge's direction (along the image rows, where a
horizontal stereo baseline shifts a pixel along the edge, or across them):

* on the test split (the evaluation protocol's scaling): FlyingPoints of the selected depth and of each component
  alone, the mean ratio of each to the GT depth, how often alpha selects component 2, and how often the selected
  depth lies on the *other* side (within the flying margin of it or beyond): a near-side pixel given the
  background depth, which erases the object there, or a far-side pixel given the foreground. Such a pixel is not
  flying, so FlyingPoints can fall by losing the object; this count, and that of pixels on their own side (within
  the margin of their own side's depth, or beyond it away from the other side), tell that apart from a sharper
  boundary; and, of the side's pixels, those flying with a pixel within 1, 2 or 4 pixels whose selected depth is at
  their own side's depth (``own_side_within``): the hypothesis that a propagation of that radius could carry there;
* on the validation split: the selection weight ``w_2`` of the training loss at the finest scale (the stereo
  source), its mean and how often it is decisive (``w_2 > 0.8`` or ``< 0.2``), and alpha's mean. If alpha follows
  ``w`` but ``w`` does not change from one side to the other, the selection cannot hold a boundary whatever alpha
  learns.

No training, no change to any run or metric: a reading aid for docs/results/synthetic.md.

    python experiments/boundary_sides.py logs/research/RUN [...] [--checkpoint best|last] [--val-samples 32]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
import torch.nn.functional as F
from boundary_breakdown import (
    ScoredRun,
    _flying,
    _near_side,
    _other_side,
    _window_any,
    captured_selection_weights,
    object_mask,
)

from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.evaluation.metrics.flying_points import depth_discontinuities

SIDES = ("object near", "object far", "structure near", "structure far")
# Both sides of object boundaries again, split by the window's GT foreground depth: section 6 found objects nearer
# than this unresolved by every model and farther ones largely resolved.
NEAR_OBJECT_DEPTH = 10.0
BY_OBJECT_DEPTH = (f"object, foreground < {NEAR_OBJECT_DEPTH:g} m", f"object, foreground >= {NEAR_OBJECT_DEPTH:g} m")
# How far a flying pixel may look for its own side's depth (model.propagation_radius is 1 at the loss resolution).
REACH_RADII = (1, 2, 4)


def own_side_within(
    depth: torch.Tensor, near: torch.Tensor, fg: torch.Tensor, bg: torch.Tensor, radius: int
) -> torch.Tensor:
    """``(H, W)`` bool: some pixel within ``radius`` (a ``(2 radius + 1)^2`` window) has a depth at this pixel's own
    side's GT depth or beyond it, away from the other side (the flying test's margin): the foreground's depth or
    nearer for a near-side pixel, the background's or farther for a far-side one.

    Args:
        depth: ``(H, W)`` predicted depth.
        near: ``(H, W)`` bool, the near-side pixels (the others are far-side).
        fg, bg: ``(H, W)`` the 3x3 window's GT foreground and background depths.
        radius: ``>= 1`` pixels.
    """
    if radius < 1:
        raise ValueError(f"radius must be >= 1, got {radius!r}")
    side = 2 * radius + 1
    padded = depth.double()[None, None]
    # max_pool2d pads with -inf, so the window's border never wins either extreme.
    farthest = F.max_pool2d(padded, side, stride=1, padding=radius)[0, 0]
    nearest = -F.max_pool2d(-padded, side, stride=1, padding=radius)[0, 0]
    # A pixel's own side is the other side of a pixel on the opposite side: the same test, the side flipped.
    extreme = torch.where(near, nearest, farthest)
    return _other_side(extreme, torch.ones_like(near), fg, bg, ~near)


def _orientation_key(kind: str, along: bool) -> str:
    return f"{kind}, edge {'along' if along else 'across'} the rows"


# Both kinds again, split by the edge's direction: the stereo baseline runs along the image rows, so shifting a
# pixel along an edge that itself runs along the rows (a roof line, a box's top) changes no colour and the
# photometric loss cannot tell the depths of such an edge's two sides apart; an edge across the rows it can.
BY_ORIENTATION = tuple(_orientation_key(kind, along) for kind in ("object", "structure") for along in (True, False))


def edge_along_rows(gt: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """``(H, W)`` bool: the log GT depth jumps more to the pixel's row neighbours (above / below) than to its column
    neighbours (left / right), i.e. the depth edge runs along the rows. Invalid neighbours count as no jump."""
    log_depth = torch.where(valid, gt.clamp_min(1e-6).log(), torch.nan)
    padded = F.pad(log_depth[None, None], (1, 1, 1, 1), value=float("nan"))[0, 0]
    centre = padded[1:-1, 1:-1]

    def jump(neighbour: torch.Tensor) -> torch.Tensor:
        return (neighbour - centre).abs().nan_to_num(0.0)

    vertical = torch.maximum(jump(padded[:-2, 1:-1]), jump(padded[2:, 1:-1]))
    horizontal = torch.maximum(jump(padded[1:-1, :-2]), jump(padded[1:-1, 2:]))
    return vertical > horizontal


def _sides(
    dataset: SyntheticDataset, index: int, gt: torch.Tensor, valid: torch.Tensor
) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(discontinuity masks by side and by object depth, near-side mask, fg, bg)`` for one ``(H, W)`` image."""
    disc, fg, bg = depth_discontinuities(gt, valid)
    near_object = _window_any(object_mask(dataset, index))
    near = _near_side(gt, fg, bg)
    masks = {
        "object near": disc & near_object & near,
        "object far": disc & near_object & ~near,
        "structure near": disc & ~near_object & near,
        "structure far": disc & ~near_object & ~near,
        BY_OBJECT_DEPTH[0]: disc & near_object & (fg < NEAR_OBJECT_DEPTH),
        BY_OBJECT_DEPTH[1]: disc & near_object & (fg >= NEAR_OBJECT_DEPTH),
    }
    along = edge_along_rows(gt, valid)
    for kind, region in (("object", near_object), ("structure", ~near_object)):
        masks[_orientation_key(kind, True)] = disc & region & along
        masks[_orientation_key(kind, False)] = disc & region & ~along
    return masks, near, fg, bg


@torch.no_grad()
def test_split_sides(scored: ScoredRun) -> dict[str, dict[str, float]]:
    """Per side (and pooled, and by object depth) the test split's counts as percentages, sums as means."""
    totals = {side: {} for side in (*SIDES, *BY_OBJECT_DEPTH, *BY_ORIENTATION)}
    for index in range(len(scored.dataset)):
        result = scored.scored_components(index)
        gt, pred, components = result["gt"], result["pred"], result["components"]
        # A baseline (no components) gets the selected depth's rows only, as the reference for a mixture's.
        depths = [("selected", pred)]
        if components is not None:
            depths += [("component 1", components[0]), ("component 2", components[1])]
        masks, near, fg, bg = _sides(scored.dataset, index, gt, result["valid"])
        reachable = {radius: own_side_within(pred, near, fg, bg, radius) for radius in REACH_RADII}
        for side, where in masks.items():
            row = totals[side]
            row["pixels"] = row.get("pixels", 0) + int(where.sum())
            flying = {name: _flying(depth, where, fg, bg) for name, depth in depths}
            for name, depth in depths:
                row[f"{name} flying"] = row.get(f"{name} flying", 0) + int(flying[name].sum())
                ratio = (depth.double() / gt.double())[where].sum()
                row[f"{name} / GT"] = row.get(f"{name} / GT", 0.0) + float(ratio)
            if components is not None:
                row["alpha > 0.5"] = row.get("alpha > 0.5", 0) + int((result["alpha"] > 0.5)[where].sum())
            other = _other_side(pred, where, fg, bg, near)
            own = where & ~other & ~flying["selected"]
            row["selected on the other side"] = row.get("selected on the other side", 0) + int(other.sum())
            row["selected on its own side"] = row.get("selected on its own side", 0) + int(own.sum())
            for radius, reach in reachable.items():
                key = f"flying, own side within {radius} px"
                row[key] = row.get(key, 0) + int((reach & flying["selected"]).sum())
    # Every key is a count or a sum over pixels, so the four sides pool by adding them.
    pooled: dict[str, float] = {}
    for side in SIDES:
        for key, value in totals[side].items():
            pooled[key] = pooled.get(key, 0) + value
    return {side: _normalise(row) for side, row in {**totals, "all": pooled}.items()}


def run_split(
    scored: ScoredRun, samples: int, split: str = "val", frame_ids: tuple[str, ...] = ("s",)
) -> SyntheticDataset:
    """The validation split of the run's own data settings (never its test split), or with ``split="train"`` its
    first training scenes (un-augmented), with the stereo partner that the loss compares against (and the temporal
    neighbours with their true poses where ``frame_ids`` names them)."""
    if split not in ("val", "train"):
        raise ValueError(f"split must be 'val' or 'train' (never the test split), got {split!r}")
    data = scored.dataset
    return SyntheticDataset(
        split, samples, data.height, data.width, frame_ids=frame_ids, seed=data.seed, supersample=data.supersample,
        stereo_baseline=data.stereo_baseline, yaw_rate_deg=data.yaw_rate_deg, layout=data.layout,
    )  # fmt: skip


@torch.no_grad()
def val_split_weights(scored: ScoredRun, samples: int) -> dict[str, dict[str, float]]:
    system = scored.system
    dataset = run_split(scored, samples)
    totals = {side: {} for side in (*SIDES, *BY_OBJECT_DEPTH, *BY_ORIENTATION)}
    with captured_selection_weights() as captured:
        for index in range(len(dataset)):
            sample = dataset[index]
            captured.clear()
            outputs = system.depth_net(sample["inputs"]["0"][None])
            frames = sample["frames"]
            system.method(
                outputs, frames["0"][None], {"s": frames["s"][None]}, {"s": sample["T_stereo"][None]}, sample["K"][None]
            )
            w2 = captured[0][0, 1]  # the finest scale's weights
            alpha = system.method.decode(outputs[0]).alpha[0, 0]
            gt = sample["depth_gt"][0]
            masks, _, _, _ = _sides(dataset, index, gt, gt > 0)
            for side, where in masks.items():
                row = totals[side]
                row["pixels"] = row.get("pixels", 0) + int(where.sum())
                row["w2"] = row.get("w2", 0.0) + float(w2[where].sum())
                row["w2 > 0.8"] = row.get("w2 > 0.8", 0) + int((w2[where] > 0.8).sum())
                row["w2 < 0.2"] = row.get("w2 < 0.2", 0) + int((w2[where] < 0.2).sum())
                row["alpha"] = row.get("alpha", 0.0) + float(alpha[where].sum())
    return {side: _normalise(row) for side, row in totals.items()}


def _normalise(row: dict[str, float]) -> dict[str, float]:
    """Counts to percentages of the side's pixels and sums to means (keys with '/' or plain 'w2'/'alpha')."""
    pixels = max(row["pixels"], 1)
    out = {"pixels": row["pixels"]}
    for key, value in row.items():
        if key == "pixels":
            continue
        mean = "/" in key or key in ("w2", "alpha")
        out[key if mean else f"{key} %"] = round(value / pixels if mean else 100.0 * value / pixels, 3)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoint", default="best", choices=["best", "last"])
    parser.add_argument("--val-samples", type=int, default=32)
    args = parser.parse_args()
    for run in args.runs:
        scored = ScoredRun(run, args.checkpoint)
        report = {"test": test_split_sides(scored)}
        if scored.system.method.out_channels > 1:  # the training loss's w exists only for a mixture
            report["val_weights"] = val_split_weights(scored, args.val_samples)
        print(run.name, json.dumps(report, indent=1), flush=True)


if __name__ == "__main__":
    main()
