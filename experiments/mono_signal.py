"""How much monocular signal the synthetic sequences carry: the Monodepth2 loss with the *true* depth and pose.

For each validation sample (no augmentation) and each candidate depth (the truth, the truth scaled by 0.7 and
1.3, and a constant at the truth's median), the minimum reprojection over the previous and next frames with
automasking, exactly as the baseline trains it. Reports, per candidate, the automasked share and the mean error
over the pixels the automask keeps *for the true depth*, and the per-pixel parallax of the true geometry.

    python experiments/mono_signal.py [--height 64 --width 320 --samples 16 --step-scale 1.0]

A correct pipeline can only learn monocular depth where the true depth wins this comparison by a margin.
"""

from __future__ import annotations

import argparse

import torch

from mixdepth.core.geometry import homogeneous_pixel_grid, project_disparity, reprojection_terms
from mixdepth.core.photometric import photometric_error
from mixdepth.core.propagation import warp
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.losses.reprojection import identity_errors, min_over_sources


def candidates(depth: torch.Tensor) -> dict[str, torch.Tensor]:
    return {
        "true": depth,
        "x0.7": depth * 0.7,
        "x1.3": depth * 1.3,
        "constant": torch.full_like(depth, float(depth.median())),
    }


def measure(sample: dict) -> dict[str, dict[str, float]]:
    target = sample["frames"]["0"][None]
    K = sample["K"][None]
    depth = sample["depth_gt"][None]
    sources = {k: sample["frames"][k][None] for k in ("-1", "1")}
    poses = {k: sample["poses_gt"][k][None] for k in ("-1", "1")}
    identity = identity_errors([photometric_error(s, target) for s in sources.values()])
    out = {}
    keep = None
    for name, candidate in candidates(depth).items():
        errors, valids = [], []
        for key, source in sources.items():
            warped, valid = warp(source, 1.0 / candidate, K, poses[key])
            errors.append(photometric_error(warped, target))
            valids.append(valid)
        error, _, usable, automasked = min_over_sources(errors, None, valids, identity)
        if keep is None:
            keep = usable & ~automasked
        out[name] = {"automasked": float(automasked.float().mean()), "error_kept": float(error[keep].mean())}
    # Parallax of the true geometry (pixels), next frame: where the pixel moves between the two frames.
    r, t_prime = reprojection_terms(K, K, poses["1"], *depth.shape[-2:])
    uv, _ = project_disparity(1.0 / depth, r, t_prime)
    grid = homogeneous_pixel_grid(*depth.shape[-2:], dtype=depth.dtype)[:, :2]
    flow = (uv - grid).norm(dim=1)
    out["parallax"] = {"median_px": float(flow.median()), "share_below_0.5px": float((flow < 0.5).float().mean())}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--height", type=int, default=64)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--samples", type=int, default=16)
    args = parser.parse_args()
    dataset = SyntheticDataset("val", args.samples, args.height, args.width, frame_ids=["-1", "1"])
    totals: dict[str, dict[str, float]] = {}
    for index in range(args.samples):
        for name, values in measure(dataset[index]).items():
            for key, value in values.items():
                totals.setdefault(name, {}).setdefault(key, 0.0)
                totals[name][key] += value / args.samples
    print(f"{args.samples} validation samples at {args.height}x{args.width}")
    for name, values in totals.items():
        print(f"  {name:9s} " + "  ".join(f"{k}={v:.4f}" for k, v in values.items()))


if __name__ == "__main__":
    main()
