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
from boundary_breakdown import ScoredRun, _window_any, object_mask
from boundary_sides import run_split
from selection_diagnosis import _choice_masks

from mixdepth.losses.depth_hints import stereo_hint
from mixdepth.losses.reprojection import INVALID_ERROR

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
    regions = ("away from objects", "near objects")
    per_epoch = []  # per epoch: per sample: per region (usable, target, alpha second, truth second)
    dataset = None
    for name in names:
        scored = ScoredRun(run, checkpoint=name)
        method = scored.system.method
        if not getattr(method, "hint_alpha", False):
            raise ValueError(f"{run}: not trained with model.hint_alpha=true, so L_alpha has no hint target")
        sweep = method.hint_sweep
        dataset = run_split(scored, samples, "train")
        rows = []
        for index in range(len(dataset)):
            sample = dataset[index]
            gt, image, frames = sample["depth_gt"][0], sample["inputs"]["0"][None], sample["frames"]
            prediction = method.predict(scored.system.depth_net(image)[0], tuple(gt.shape), image)
            hint = stereo_hint(frames["s"][None], frames["0"][None], sample["K"][None], sample["T_stereo"][None],
                               sweep.depths, method.ssim_weight, window=sweep.window,
                               lr_check_px=sweep.lr_check_px)  # fmt: skip
            components, hint_depth = 1.0 / prediction["mu"][0], 1.0 / hint.disp[0, 0]
            matched = hint.error[0, 0] < INVALID_ERROR
            near_object = _window_any(object_mask(dataset, index))
            valid = gt > 0
            by_region = []
            for region in (~near_object & valid, near_object & valid):
                decisive, truth_second, hint_second = _choice_masks(components, gt, hint_depth, region)
                by_region.append((decisive & matched, hint_second, prediction["alpha"][0, 0] >= 0.5, truth_second))
            rows.append(by_region)
        per_epoch.append(rows)
    results = {}
    for r, name in enumerate(regions):
        total = dict.fromkeys(COUNTS, 0)
        for index in range(len(dataset)):
            epochs = [rows[index][r] for rows in per_epoch]
            _, _, alpha_last, truth_last = epochs[-1]
            counts = consistency_counts([e[0] for e in epochs], [e[1] for e in epochs], alpha_last, truth_last)
            for key, value in counts.items():
                total[key] += value
        results[name] = shares(total)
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
