"""Does alpha chase a moving target? A hinted mixture's ``L_alpha`` target at every epoch, on the same training scenes.

With ``model.hint_alpha=true`` training teaches alpha, at each pixel the stereo sweep matched, the component nearer
the hint. The hint is a sweep of the images and stays put, but the components move during training, so the
component it names can change from epoch to epoch. For a run saved once per epoch (``checkpoints/epoch{k}.ckpt``,
trained with ``callbacks=per_epoch``) this reads the run's first training scenes (un-augmented, never the test
split) at every epoch. Over the pixels that are decisive (the
components more than 10 % of the GT depth apart) and matched at every epoch, away from the objects and near them,
it prints:

- how often the target changes between consecutive epochs;
- how many pixels keep one target throughout ("stable");
- how often the last epoch's alpha agrees with its target on the stable pixels and on the others;
- how often the stable target is right.

With ``--features`` it also asks what the stable pixels alpha misses have in common: it splits them into terciles
of four properties at the last epoch and prints how often alpha fits the target in each (see :data:`FEATURES`).

No training, no change to any run or metric.

    python experiments/target_consistency.py logs/research/RUN [--samples 32] [--features]
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import torch
import torch.nn.functional as F
from boundary_breakdown import ScoredRun
from boundary_sides import run_split
from selection_diagnosis import REGIONS, _choice_masks, region_masks, run_hint

COUNTS = ("pixels", "pairs", "flips", "stable", "stable_learnt", "unstable_learnt", "stable_right")
FEATURES = {
    "texture": "mean absolute grey-level difference to the four neighbours",
    "component gap": "|log d_2 - log d_1| of the last epoch's components",
    "target agreement": "share of the matched pixels in the 5x5 window whose last target is the pixel's own",
    "image row": "row / height (0 top, 1 bottom)",
}
AGREEMENT_RADIUS = 2


def epoch_checkpoints(run: Path) -> list[str]:
    """The names of ``run``'s per-epoch checkpoints (``epoch0``, ``epoch1``, ...) in epoch order."""
    found = sorted(
        (int(match.group(1)), path.stem)
        for path in (run / "checkpoints").glob("epoch*.ckpt")
        if (match := re.fullmatch(r"epoch(\d+)", path.stem))
    )
    if len(found) < 2:
        raise ValueError(
            f"{run / 'checkpoints'} holds {len(found)} per-epoch checkpoint(s) (epoch<k>.ckpt); train with the "
            "callbacks=per_epoch override (conf/callbacks/per_epoch.yaml)"
        )
    return [name for _, name in found]


def stable_pixels(usable: list[torch.Tensor], targets: list[torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
    """``(H, W)`` bool: the pixels usable at every epoch, and those of them whose target never changes (the arguments
    as in :func:`consistency_counts`)."""
    everywhere = torch.stack(usable).all(0)
    stacked = torch.stack(targets)
    return everywhere, everywhere & (stacked == stacked[0]).all(0)


def consistency_counts(
    usable: list[torch.Tensor], targets: list[torch.Tensor], alpha_last: torch.Tensor, truth: torch.Tensor
) -> dict[str, int]:
    """Counts of :data:`COUNTS` (and the flips by epoch) over the pixels usable at every epoch.

    Args:
        usable: per epoch, ``(H, W)`` bool: decisive and matched (and in the region).
        targets: per epoch, ``(H, W)`` bool: the target is component 2 (the one nearer the hint).
        alpha_last: ``(H, W)`` bool: the last epoch's alpha selects component 2.
        truth: ``(H, W)`` bool: at the last epoch, component 2 is the one nearer the truth.

    ``pairs`` counts pixel-epoch pairs (pixels times consecutive epoch pairs); ``flips`` those whose target changed,
    and ``flips k`` those between epochs ``k - 1`` and ``k`` (``k`` from 1).
    """
    everywhere, stable = stable_pixels(usable, targets)
    stacked = torch.stack(targets)
    flips = (stacked[1:] != stacked[:-1]) & everywhere
    last = stacked[-1]
    learnt = alpha_last == last
    return {
        "pixels": int(everywhere.sum()),
        "pairs": int(everywhere.sum()) * (len(targets) - 1),
        "flips": int(flips.sum()),
        "stable": int(stable.sum()),
        "stable_learnt": int((stable & learnt).sum()),
        "unstable_learnt": int((everywhere & ~stable & learnt).sum()),
        "stable_right": int((stable & (last == truth)).sum()),
        **{f"flips {k}": int(flips[k - 1].sum()) for k in range(1, len(targets))},
    }


def shares(counts: dict[str, int]) -> dict[str, float]:
    """Percentages: flips of the pairs, stable of the pixels, learnt of the stable / unstable pixels, right of the
    stable pixels."""
    unstable = counts["pixels"] - counts["stable"]
    by_epoch = {
        f"target flips into epoch {key.split()[1]}": 100.0 * value / max(counts["pixels"], 1)
        for key, value in counts.items()
        if key.startswith("flips ")
    }
    return {
        "pixels": float(counts["pixels"]),
        "target flips per epoch": 100.0 * counts["flips"] / max(counts["pairs"], 1),
        "stable": 100.0 * counts["stable"] / max(counts["pixels"], 1),
        "alpha learnt where stable": 100.0 * counts["stable_learnt"] / max(counts["stable"], 1),
        "alpha learnt where not": 100.0 * counts["unstable_learnt"] / max(unstable, 1),
        "stable target right": 100.0 * counts["stable_right"] / max(counts["stable"], 1),
        **by_epoch,
    }


def texture(image: torch.Tensor) -> torch.Tensor:
    """``(H, W)`` mean absolute grey-level difference of each pixel to its four neighbours (replicated border) for a
    ``(3, H, W)`` image."""
    grey = F.pad(image.mean(0)[None, None], (1, 1, 1, 1), mode="replicate")[0, 0]
    centre = grey[1:-1, 1:-1]
    shifted = (grey[:-2, 1:-1], grey[2:, 1:-1], grey[1:-1, :-2], grey[1:-1, 2:])
    return sum((centre - other).abs() for other in shifted) / 4


def target_agreement(target: torch.Tensor, matched: torch.Tensor, radius: int = AGREEMENT_RADIUS) -> torch.Tensor:
    """``(H, W)`` share of the other matched pixels in the ``(2 radius + 1)^2`` window whose ``target`` (``(H, W)``
    bool) equals the pixel's own; NaN where the window holds no other matched pixel. ``matched``: ``(H, W)`` bool."""
    size = 2 * radius + 1

    def window_sum(mask: torch.Tensor) -> torch.Tensor:  # zero padding: pixels outside the image are not matched
        return F.avg_pool2d(mask[None, None].double(), size, 1, radius, divisor_override=1)[0, 0]

    others = window_sum(matched) - matched.double()
    second = window_sum(target & matched) - (target & matched).double()
    first = window_sum(~target & matched) - (~target & matched).double()
    same = torch.where(target, second, first)
    return torch.where(others > 0, same / others.clamp(min=1), torch.full_like(same, float("nan")))


def tercile_shares(values: torch.Tensor, learnt: torch.Tensor) -> list[tuple[float, float, float]]:
    """Three ``(upper edge, pixels, alpha learnt %)`` rows, one per tercile of ``values`` (1-D float, NaN left out),
    for ``learnt`` (1-D bool, the same length). A value on an edge falls in the lower tercile."""
    keep = ~values.isnan()
    values, learnt = values[keep].double(), learnt[keep]
    edges = torch.quantile(values, torch.tensor([1 / 3, 2 / 3, 1.0], dtype=torch.double))
    rows, lower = [], torch.full_like(values, True, dtype=torch.bool)
    for edge in edges:
        inside = lower & (values <= edge)
        lower = lower & ~inside
        count = int(inside.sum())
        rows.append((float(edge), float(count), 100.0 * float(learnt[inside].sum()) / max(count, 1)))
    return rows


def _features(image: torch.Tensor, log_components: torch.Tensor, target: torch.Tensor, matched: torch.Tensor):
    """:data:`FEATURES` maps ``(H, W)`` of one scene at the last epoch."""
    height, width = target.shape
    image = F.interpolate(image[None], size=(height, width), mode="bilinear", align_corners=False)[0]
    rows = (torch.arange(height, dtype=torch.double)[:, None] + 0.5) / height
    return {
        "texture": texture(image),
        "component gap": (log_components[1] - log_components[0]).abs(),
        "target agreement": target_agreement(target, matched),
        "image row": rows.expand(height, width),
    }


@torch.no_grad()
def consistency(run: Path, samples: int, features: bool = False) -> dict[str, dict]:
    """:func:`shares` by region over the run's first ``samples`` training scenes; with ``features`` also, under the
    key ``"features"``, :func:`tercile_shares` of each of :data:`FEATURES` over the stable pixels."""
    names = epoch_checkpoints(run)
    scored = ScoredRun(run, checkpoint=names[0])
    if not getattr(scored.system.method, "hint_alpha", False):
        raise ValueError(f"{run}: not trained with model.hint_alpha=true, so L_alpha has no hint target")
    dataset = run_split(scored, samples, "train")
    # What does not change between epochs: the scenes, the hint (a sweep of the images) and the regions.
    scenes = []
    for index in range(len(dataset)):
        sample = dataset[index]
        gt = sample["depth_gt"][0]
        scenes.append((sample, gt, *run_hint(scored.system.method, sample), region_masks(dataset, index, gt)))
    per_epoch = []  # per epoch: per scene: per region (usable, target, alpha second, truth second)
    for name in names:
        if name != names[0]:
            scored = ScoredRun(run, checkpoint=name)
        method = scored.system.method
        rows = []
        for sample, gt, hint_depth, matched, regions in scenes:
            image = sample["inputs"]["0"][None]
            prediction = method.predict(scored.system.depth_net(image)[0], tuple(gt.shape), image)
            components, alpha_second = 1.0 / prediction["mu"][0], prediction["alpha"][0, 0] >= 0.5
            by_region = {}
            for region_name, region in regions.items():
                decisive, truth_second, hint_second = _choice_masks(components, gt, hint_depth, region)
                by_region[region_name] = (decisive & matched, hint_second, alpha_second, truth_second)
            if features and name == names[-1]:  # the target (hint_second) does not depend on the region
                by_region["features"] = _features(image[0], components.log(), hint_second, matched)
            rows.append(by_region)
        per_epoch.append(rows)
    results = {}
    for region_name in REGIONS:
        total: dict[str, int] = {}
        values = {feature: [] for feature in FEATURES}
        learnt = []
        for index in range(len(scenes)):
            epochs = [rows[index][region_name] for rows in per_epoch]
            _, _, alpha_last, truth_last = epochs[-1]
            counts = consistency_counts([e[0] for e in epochs], [e[1] for e in epochs], alpha_last, truth_last)
            for key, value in counts.items():
                total[key] = total.get(key, 0) + value
            if features:
                _, stable = stable_pixels([e[0] for e in epochs], [e[1] for e in epochs])
                maps = per_epoch[-1][index]["features"]
                for feature in FEATURES:
                    values[feature].append(maps[feature][stable])
                learnt.append((alpha_last == epochs[-1][1])[stable])
        results[region_name] = shares(total)
        if features:
            learnt_all = torch.cat(learnt)
            results[region_name]["features"] = {
                feature: tercile_shares(torch.cat(values[feature]), learnt_all) for feature in FEATURES
            }
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--samples", type=int, default=32, help="training scenes")
    parser.add_argument("--features", action="store_true", help="alpha's fit of the stable target by tercile")
    args = parser.parse_args()
    for run in args.runs:
        for name, values in consistency(run, args.samples, args.features).items():
            by_feature = values.pop("features", {})
            print(run.name, name, {key: round(value, 1) for key, value in values.items()}, flush=True)
            for feature, rows in by_feature.items():
                cells = [f"<= {edge:.4g}: {share:.1f} % of {count:.0f}" for edge, count, share in rows]
                print(f"  {feature} ({FEATURES[feature]}): " + "; ".join(cells), flush=True)


if __name__ == "__main__":
    main()
