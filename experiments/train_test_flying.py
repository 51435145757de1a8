"""Has a trained run fitted the outlines of its own training scenes, or only failed to carry them to the test scenes?

Section 13 of docs/results/synthetic.md separates not fitting from not generalising: it scores a run's checkpoint
on the first ``--images`` of its own training scenes (the run's data seed and size, without augmentation) and on
its test split, predicting once per split (``overfit_fit.predict``) and scoring it with ``overfit_fit.score``
(pooled FlyingPoints and mean AbsRel, no median scaling: for the metric runs of mode S; the test numbers equal the
run's ``metrics.json`` for them) and ``overfit_fit.gap_positions`` (where the prediction lies in the gap on each
side of a step, the background side also split by where the stereo partner sees it, ``overfit_fit.partner_visibility``).
Prints one line per run and split; writes nothing.

    python experiments/train_test_flying.py logs/research/RUN [...] [--checkpoint best|last] [--images 64]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from omegaconf import OmegaConf
from overfit_fit import (
    BACKGROUND_ROWS,
    GAP_INTERVALS,
    HIDDEN,
    background_visibility_shares,
    batch_visibility,
    gap_positions,
    predict,
    score,
)
from torch.utils.data import default_collate

from mixdepth.checkpoint import load_system
from mixdepth.data.synthetic import SyntheticDataset


def split_images(run: Path, split: str, count: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The first ``count`` images ``(N, 3, H, W)``, depths ``(N, 1, H, W)`` and stereo-partner visibility codes
    ``(N, H, W)`` (``overfit_fit.partner_visibility``) of ``run``'s synthetic ``split``."""
    config = run / "config.yaml"
    if not config.is_file():
        raise FileNotFoundError(f"{config} not found: {run} is not a training run directory")
    data = OmegaConf.load(config).data
    train = data.datamodule.train
    if train.get("_target_") != "mixdepth.data.synthetic.SyntheticDataset":
        raise ValueError(f"{run} was not trained on synthetic data (data.datamodule.train: {train.get('_target_')})")
    dataset = SyntheticDataset(split, count, int(data.height), int(data.width), ("s",), seed=int(train.seed))
    samples = [dataset[i] for i in range(count)]
    batch = default_collate(samples)
    return batch["inputs"]["0"], batch["depth_gt"], batch_visibility(batch["depth_gt"], batch["K"], batch["T_stereo"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoint", default="best", choices=["best", "last"])
    parser.add_argument("--images", type=int, default=64, help="images of each split scored")
    args = parser.parse_args()
    if args.images < 1:
        parser.error("--images must be positive")
    intervals = " / ".join(GAP_INTERVALS)
    background = " | ".join(f"t, {row}" for row in BACKGROUND_ROWS.values())
    print(
        f"| run | split | FlyingPoints | AbsRel | t, foreground side ({intervals}) | t, background side | "
        f"{background} | hidden, % of the background side |"
    )
    print("|---" * 10 + "|")
    for run in args.runs:
        system = load_system(run / "checkpoints" / f"{args.checkpoint}.ckpt")[0]
        for split in ("train", "test"):
            images, gt, visibility = split_images(run, split, args.images)
            depth = predict(system, images)
            flying, abs_rel = score(depth, gt)
            positions = gap_positions(depth, gt, visibility).values()
            sides = " | ".join(" / ".join(f"{share:.1f}" for share in shares) for shares in positions)
            hidden = background_visibility_shares(gt, visibility)[BACKGROUND_ROWS[HIDDEN]]
            print(f"| `{run.name}` | {split} | {flying:.1f} | {abs_rel:.1f} | {sides} | {hidden:.1f} |", flush=True)


if __name__ == "__main__":
    main()
