"""Does alpha chase a moving target? A hinted mixture's ``L_alpha`` target at every epoch, on the same training scenes.

With ``model.hint_alpha=true`` training teaches alpha, at each pixel the stereo sweep matched, the component nearer
the hint. The hint is a sweep of the images and stays put, but the components move during training, so the
component it names can change from epoch to epoch. For a run saved once per epoch (``checkpoints/epoch{k}.ckpt``,
the ``+callbacks.epoch_checkpoint`` overrides of docs/results/synthetic.md section 32) this reads the run's first
training scenes (un-augmented, never the test split) at every epoch. Over the pixels that are decisive (the
components more than 10 % of the GT depth apart) and matched at every epoch, away from the objects and near them,
it prints:

- how often the target changes between consecutive epochs;
- how many pixels keep one target throughout ("stable");
- how often the last epoch's alpha agrees with its target on the stable pixels and on the others;
- how often the stable target is right.

No training, no change to any run or metric.

    python experiments/target_consistency.py logs/research/RUN [--samples 32]
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

import torch
from boundary_breakdown import ScoredRun
from boundary_sides import run_split
from selection_diagnosis import REGIONS, _choice_masks, region_masks, run_hint

COUNTS = ("pixels", "pairs", "flips", "stable", "stable_learnt", "unstable_learnt", "stable_right")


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
            "+callbacks.epoch_checkpoint overrides of docs/results/synthetic.md section 32"
        )
    return [name for _, name in found]


def consistency_counts(
    usable: list[torch.Tensor], targets: list[torch.Tensor], alpha_last: torch.Tensor, truth: torch.Tensor
) -> dict[str, int]:
    """Counts of :data:`COUNTS` over the pixels usable at every epoch.

    Args:
        usable: per epoch, ``(H, W)`` bool: decisive and matched (and in the region).
        targets: per epoch, ``(H, W)`` bool: the target is component 2 (the one nearer the hint).
        alpha_last: ``(H, W)`` bool: the last epoch's alpha selects component 2.
        truth: ``(H, W)`` bool: at the last epoch, component 2 is the one nearer the truth.

    ``pairs`` counts pixel-epoch pairs (pixels times consecutive epoch pairs); ``flips`` those whose target changed.
    """
    everywhere = torch.stack(usable).all(0)
    stacked = torch.stack(targets)
    flips = (stacked[1:] != stacked[:-1]) & everywhere
    stable = everywhere & (stacked == stacked[0]).all(0)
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
    }


def shares(counts: dict[str, int]) -> dict[str, float]:
    """Percentages: flips of the pairs, stable of the pixels, learnt of the stable / unstable pixels, right of the
    stable pixels."""
    unstable = counts["pixels"] - counts["stable"]
    return {
        "pixels": float(counts["pixels"]),
        "target flips per epoch": 100.0 * counts["flips"] / max(counts["pairs"], 1),
        "stable": 100.0 * counts["stable"] / max(counts["pixels"], 1),
        "alpha learnt where stable": 100.0 * counts["stable_learnt"] / max(counts["stable"], 1),
        "alpha learnt where not": 100.0 * counts["unstable_learnt"] / max(unstable, 1),
        "stable target right": 100.0 * counts["stable_right"] / max(counts["stable"], 1),
    }


@torch.no_grad()
def consistency(run: Path, samples: int) -> dict[str, dict[str, float]]:
    """:func:`shares` by region over the run's first ``samples`` training scenes."""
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
            rows.append(by_region)
        per_epoch.append(rows)
    results = {}
    for region_name in REGIONS:
        total = dict.fromkeys(COUNTS, 0)
        for index in range(len(scenes)):
            epochs = [rows[index][region_name] for rows in per_epoch]
            _, _, alpha_last, truth_last = epochs[-1]
            counts = consistency_counts([e[0] for e in epochs], [e[1] for e in epochs], alpha_last, truth_last)
            for key, value in counts.items():
                total[key] += value
        results[region_name] = shares(total)
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--samples", type=int, default=32, help="training scenes")
    args = parser.parse_args()
    for run in args.runs:
        for name, values in consistency(run, args.samples).items():
            print(run.name, name, {key: round(value, 1) for key, value in values.items()}, flush=True)


if __name__ == "__main__":
    main()
