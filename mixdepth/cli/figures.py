"""``python -m mixdepth.cli.figures grid|profile|compare ...``: the paper's figures for checkpoints on your own
images (the grid and the side by side as PNG, the row profile as PNG and vector PDF)."""

from __future__ import annotations

import argparse
import sys

import cv2
import numpy as np
import torch

from mixdepth.report.figures import (
    compare_checkpoints,
    figure3_grid,
    figure4_row_profile,
    predict_batch,
    save_png,
    selection_rule,
)
from mixdepth.report.plots import save_plot

__all__ = ["main"]


def _load_images(paths: list[str], size: tuple[int, int] | None) -> torch.Tensor:
    from mixdepth.cli.infer import list_inputs, load_image

    files = [f for p in paths for f in list_inputs(p)]
    arrays = [load_image(f) for f in files]
    if not arrays:
        raise ValueError(f"no images in {paths}")
    target = size or arrays[0].shape[:2]
    arrays = [cv2.resize(a, (target[1], target[0]), interpolation=cv2.INTER_AREA) for a in arrays]
    return torch.from_numpy(np.stack(arrays)).permute(0, 3, 1, 2).float().div(255.0)


def main(argv: list[str] | None = None) -> int:
    """``python -m mixdepth.cli.figures {grid,profile,compare} ...``; returns the exit status."""
    from mixdepth.checkpoint import CheckpointError, load_system

    parser = argparse.ArgumentParser(
        prog="python -m mixdepth.cli.figures",
        description="The paper's figures (Figure 3 grid, Figure 4 row profile, side by side) for checkpoints on "
        "your own images.",
    )
    sub = parser.add_subparsers(dest="figure", required=True)
    grid = sub.add_parser("grid", help="Figure 3 grid of a mixture checkpoint on images")
    profile = sub.add_parser("profile", help="Figure 4 row profile of one image")
    compare = sub.add_parser("compare", help="side-by-side depth of two checkpoints")
    for p in (grid, profile):
        p.add_argument("--ckpt", required=True)
    compare.add_argument("--ckpt", nargs=2, required=True, metavar=("CKPT_A", "CKPT_B"))
    compare.add_argument("--labels", nargs=2, default=None)
    profile.add_argument("--row", type=float, default=0.5, help="row as a fraction of the height (default 0.5)")
    for p in (grid, profile, compare):
        p.add_argument("--input", nargs="+", required=True, help="image files or folders")
        p.add_argument("--size", nargs=2, type=int, default=None, metavar=("H", "W"), help="resize images to H W")
        p.add_argument("-o", "--output", required=True, help="output PNG (profile: also its .pdf)")
    args = parser.parse_args(argv)
    try:
        images = _load_images(args.input, tuple(args.size) if args.size else None)
        if args.figure == "compare":
            figure = compare_checkpoints(args.ckpt[0], args.ckpt[1], images, args.labels)
        else:
            system, config = load_system(args.ckpt)
            pred = predict_batch(system, images, (config["data"]["height"], config["data"]["width"]))
            if args.figure == "grid":
                figure = figure3_grid(images, pred["depth"], pred.get("alpha"), pred.get("mu"))
            else:
                if "alpha" not in pred:
                    raise ValueError(f"{args.ckpt} is not a mixture model; the row profile needs two components")
                row = int(args.row * (images.shape[-2] - 1))
                figure = figure4_row_profile(pred["mu"][0], pred["alpha"][0], row, **selection_rule(system.method))
    except (CheckpointError, FileNotFoundError, ValueError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    written = save_plot(figure, args.output) if args.figure == "profile" else [save_png(args.output, figure)]
    print("\n".join(str(path) for path in written))
    return 0


if __name__ == "__main__":
    sys.exit(main())
