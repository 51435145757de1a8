"""Does the monocular loss tell the true rotation apart? The loss of the true depth under scaled yaw.

For each validation sample (no augmentation), with the *true* depth, the minimum reprojection over the previous and
next frames with automasking (as the baseline trains it) for candidate poses whose yaw (rotation about the camera's
vertical axis) is the true one times ``f``, translation unchanged; and, for ``f = 0``, with the best lateral
translation offset from a grid (a sideways motion can mimic part of a yaw's image motion). Prints the mean error per
candidate over the pixels the automask keeps for the true pose, and the share of samples whose best candidate is
the truth. If the truth does not win clearly, a pose network cannot learn the rotation from this loss.

    python experiments/pose_signal.py [--height 64 --width 320 --samples 16]
"""

from __future__ import annotations

import argparse
import math

import torch

from mixdepth.core.photometric import photometric_error
from mixdepth.core.propagation import warp
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.losses.reprojection import identity_errors, min_over_sources
from mixdepth.losses.yaw_search import with_yaw_offset

YAW_FACTORS = (-1.0, 0.0, 0.5, 1.0, 1.5, 2.0)
LATERAL_OFFSETS_M = tuple(0.02 * k for k in range(-15, 16))


def yaw_of(rotation: torch.Tensor) -> float:
    """Rotation angle about the y axis of a (3, 3) rotation, from its x-z block."""
    return math.atan2(float(rotation[0, 2]), float(rotation[2, 2]))


def with_yaw(T: torch.Tensor, factor: float, lateral: float = 0.0) -> torch.Tensor:
    """``T`` with its yaw scaled by ``factor`` (pitch and roll kept) and ``lateral`` metres added to t_x."""
    delta = torch.tensor([(factor - 1.0) * yaw_of(T[:3, :3])], dtype=T.dtype)
    out = with_yaw_offset(T[None], delta)[0]
    out[0, 3] += lateral
    return out


def loss_map(sample: dict, poses: dict[str, torch.Tensor], identity: list) -> tuple[torch.Tensor, torch.Tensor]:
    target, K, depth = sample["frames"]["0"][None], sample["K"][None], sample["depth_gt"][None]
    errors, valids = [], []
    for key, T in poses.items():
        warped, valid = warp(sample["frames"][key][None], 1.0 / depth, K, T[None])
        errors.append(photometric_error(warped, target))
        valids.append(valid)
    error, _, usable, automasked = min_over_sources(errors, None, valids, identity)
    return error, usable & ~automasked


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--height", type=int, default=64)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--seed", type=int, default=42)
    parser.add_argument("--factors", type=float, nargs="+", default=list(YAW_FACTORS), help="yaw factors to score")
    args = parser.parse_args()
    dataset = SyntheticDataset("val", args.samples, args.height, args.width, frame_ids=["-1", "1"], seed=args.seed)
    factors = sorted(set(args.factors) | {1.0})
    totals = {f"yaw x{f:g}": 0.0 for f in factors}
    totals["yaw x0, best lateral offset"] = 0.0
    truth_wins, yaws = 0, []
    for index in range(args.samples):
        sample = dataset[index]
        target = sample["frames"]["0"][None]
        identity = identity_errors([photometric_error(sample["frames"][k][None], target) for k in ("-1", "1")])
        truth = {k: sample["poses_gt"][k] for k in ("-1", "1")}
        yaws.append(abs(math.degrees(yaw_of(truth["1"][:3, :3]))))
        _, keep = loss_map(sample, truth, identity)
        scores = {}
        for factor in factors:
            error, _ = loss_map(sample, {k: with_yaw(T, factor) for k, T in truth.items()}, identity)
            scores[f"yaw x{factor:g}"] = float(error[keep].mean())
        # Frame "-1" moves the other way: its lateral offset has the opposite sign.
        scores["yaw x0, best lateral offset"] = min(
            float(loss_map(sample, {"-1": with_yaw(truth["-1"], 0.0, -d), "1": with_yaw(truth["1"], 0.0, d)},
                           identity)[0][keep].mean())
            for d in LATERAL_OFFSETS_M
        )  # fmt: skip
        for key, value in scores.items():
            totals[key] += value / args.samples
        truth_wins += int(min(scores, key=scores.get) == "yaw x1")
    print(f"{args.samples} validation samples at {args.height}x{args.width}, |yaw| of frame 1: "
          f"{min(yaws):.2f}-{max(yaws):.2f} deg")  # fmt: skip
    for key, value in totals.items():
        print(f"  {key:28s} mean error at kept pixels {value:.5f}")
    print(f"  the true yaw is the best candidate in {truth_wins} of {args.samples} samples")


if __name__ == "__main__":
    main()
