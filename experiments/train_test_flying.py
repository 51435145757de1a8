"""Has a trained run fitted the outlines of its own training scenes, or only failed to carry them to the test scenes?

Section 13 of docs/results/synthetic.md separates not fitting from not generalising: it scores a run's checkpoint
on the first ``--images`` of its own training scenes (the run's data seed and size, without augmentation) and on
its test split, predicting once per split (``overfit_fit.predict``) and scoring it with ``overfit_fit.score``
(pooled FlyingPoints and mean AbsRel, no median scaling: for the metric runs of mode S; the test numbers equal the
run's ``metrics.json`` for them) and ``overfit_fit.gap_positions`` (where the prediction lies in the gap on each
side of a step). Prints one line per run and split; writes nothing.

    python experiments/train_test_flying.py logs/research/RUN [...] [--checkpoint best|last] [--images 64]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from omegaconf import OmegaConf
from overfit_fit import T_BINS, gap_positions, predict, score

from mixdepth.checkpoint import load_system
from mixdepth.data.synthetic import SyntheticDataset


def split_images(run: Path, split: str, count: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The first ``count`` images ``(N, 3, H, W)`` and depths ``(N, 1, H, W)`` of ``run``'s synthetic ``split``."""
    config = run / "config.yaml"
    if not config.is_file():
        raise FileNotFoundError(f"{config} not found: {run} is not a training run directory")
    data = OmegaConf.load(config).data
    train = data.datamodule.train
    if train.get("_target_") != "mixdepth.data.synthetic.SyntheticDataset":
        raise ValueError(f"{run} was not trained on synthetic data (data.datamodule.train: {train.get('_target_')})")
    dataset = SyntheticDataset(split, count, int(data.height), int(data.width), ("s",), seed=int(train.seed))
    samples = [dataset[i] for i in range(count)]
    return torch.stack([s["inputs"]["0"] for s in samples]), torch.stack([s["depth_gt"] for s in samples])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoint", default="best", choices=["best", "last"])
    parser.add_argument("--images", type=int, default=64, help="images of each split scored")
    args = parser.parse_args()
    if args.images < 1:
        parser.error("--images must be positive")
    intervals = " / ".join(f"{lo:g}-{hi:g}" for lo, hi in zip(T_BINS, T_BINS[1:], strict=False))
    print(f"| run | split | FlyingPoints | AbsRel | t, foreground side ({intervals}) | t, background side |")
    print("|---|---|---|---|---|---|")
    for run in args.runs:
        system = load_system(run / "checkpoints" / f"{args.checkpoint}.ckpt")[0]
        for split in ("train", "test"):
            images, gt = split_images(run, split, args.images)
            depth = predict(system, images)
            flying, abs_rel = score(depth, gt)
            sides = [" / ".join(f"{share:.1f}" for share in shares) for shares in gap_positions(depth, gt).values()]
            print(f"| `{run.name}` | {split} | {flying:.1f} | {abs_rel:.1f} | {sides[0]} | {sides[1]} |", flush=True)


if __name__ == "__main__":
    main()
