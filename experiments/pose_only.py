"""Can the pose network learn the rotation at all? Train it alone, with the true depth held fixed.

Mode M stalls because the pose network learns the forward translation but not the yaw (docs/results/synthetic.md,
section 3). This script takes the depth network out of the question: a fresh :class:`~mixdepth.networks.PoseNet`
trains on the synthetic training split with the *true* depth of every target frame, either on the monocular
photometric loss the baseline uses (minimum reprojection over the previous and next frames, automasking) or,
as a capacity check, on the true poses directly (``--loss supervised``, L1 on the rotation vector and the
translation). Every ``--eval-every`` steps it prints, on the validation split, the yaw error against the error of
predicting no yaw, the slope of the predicted against the true yaw, the rotation error and the translation
direction error.

    python experiments/pose_only.py [--loss photometric|supervised] [--steps 400] [--lr 2e-4] [--seed 42]
    python experiments/pose_only.py --untrained-flow    # the untrained cost volume's mean flow against the yaw
    python experiments/pose_only.py --raw-shift         # the best global shift of the raw frames against the yaw
"""

from __future__ import annotations

import argparse
import math
import time

import torch
from kornia.geometry.conversions import rotation_matrix_to_axis_angle

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.core.photometric import photometric_error
from mixdepth.core.pose_comparison import pose_errors
from mixdepth.core.propagation import warp
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.losses.reprojection import identity_errors, min_over_sources
from mixdepth.networks.correlation import FEATURE_REDUCTION, CorrelationPoseEncoder, expected_displacement
from mixdepth.networks.layers import imagenet_normalize
from mixdepth.networks.pose import PoseNet

SOURCES = ("-1", "1")


def collate(samples: list[dict]) -> dict:
    """Stack the fields this script uses: frames, inputs, K, depth_gt, poses_gt."""
    return {
        "frames": {k: torch.stack([s["frames"][k] for s in samples]) for k in samples[0]["frames"]},
        "inputs": {k: torch.stack([s["inputs"][k] for s in samples]) for k in samples[0]["inputs"]},
        "K": torch.stack([s["K"] for s in samples]),
        "depth_gt": torch.stack([s["depth_gt"] for s in samples]),
        "poses_gt": {k: torch.stack([s["poses_gt"][k] for s in samples]) for k in SOURCES},
    }


def predict(net: PoseNet, batch: dict) -> tuple[dict[str, torch.Tensor], dict[str, tuple[torch.Tensor, ...]]]:
    """``T_src_from_tgt`` per source in the system's order (:meth:`mixdepth.system.DepthSystem`), and raw vectors."""
    inputs = batch["inputs"]
    vec_next = net(inputs["0"], inputs["1"])
    vec_prev = net(inputs["-1"], inputs["0"])
    transforms = {"1": pose_vec_to_matrix(*vec_next), "-1": pose_vec_to_matrix(*vec_prev, invert=True)}
    return transforms, {"1": vec_next, "-1": vec_prev}


def photometric_loss(batch: dict, transforms: dict[str, torch.Tensor]) -> torch.Tensor:
    """The baseline's monocular loss with the true disparity: mean minimum reprojection at the kept pixels."""
    target = batch["frames"]["0"]
    disp = 1.0 / batch["depth_gt"]
    identity = identity_errors([photometric_error(batch["frames"][k], target) for k in SOURCES])
    errors, valids = [], []
    for key in SOURCES:
        warped, valid = warp(batch["frames"][key], disp, batch["K"], transforms[key])
        errors.append(photometric_error(warped, target))
        valids.append(valid)
    error, _, usable, automasked = min_over_sources(errors, None, valids, identity)
    keep = (usable & ~automasked).to(error.dtype)
    return (error * keep).sum() / keep.sum().clamp(min=1.0)


def supervised_loss(net: PoseNet, batch: dict, vectors: dict[str, tuple[torch.Tensor, ...]]) -> torch.Tensor:
    """L1 between the raw outputs and the true poses expressed in the same raw units (capacity check)."""
    loss = 0.0
    for key, (axisangle, translation) in vectors.items():
        # The network's vector for "-1" describes the inverse motion (frame -1 -> 0), as in ``predict``.
        T = batch["poses_gt"][key] if key == "1" else torch.linalg.inv(batch["poses_gt"][key])
        true_axisangle = rotation_matrix_to_axis_angle(T[:, :3, :3].contiguous())
        loss = loss + (axisangle - true_axisangle).abs().sum(-1).mean() / net.rotation_scale
        loss = loss + (translation - T[:, :3, 3]).abs().sum(-1).mean() / net.translation_scale
    return loss


def yaw(T: torch.Tensor) -> torch.Tensor:
    """Rotation about the camera's vertical axis of ``(B, 4, 4)`` transforms, radians."""
    return torch.atan2(T[:, 0, 2], T[:, 2, 2])


def fit_with_intercept(predicted: torch.Tensor, truth: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Least-squares slope of ``predicted`` on ``truth`` (both ``(N,)``) with an intercept, and their correlation."""
    centred_truth, centred_pred = truth - truth.mean(), predicted - predicted.mean()
    slope = (centred_pred * centred_truth).sum() / (centred_truth * centred_truth).sum()
    return slope, torch.nn.functional.cosine_similarity(centred_pred, centred_truth, dim=0)


@torch.no_grad()
def evaluate(net: PoseNet, batch: dict) -> dict[str, float]:
    """Yaw error (deg) against predicting no yaw, how the predicted yaw follows the true one, and :func:`pose_errors`.

    ``yaw_slope`` and ``yaw_correlation`` are least-squares slope and correlation *with an intercept*, per source,
    averaged over the two: a network that predicts the same yaw for every pair has slope and correlation 0 (without
    the intercept a constant yaw shows up as a slope whose sign depends on the sample's mean yaw).
    """
    net.eval()
    transforms, _ = predict(net, batch)
    net.train()
    stats = {k.split("/")[-1]: float(v) for k, v in pose_errors(transforms, batch["poses_gt"]).items()}
    errors, zero, slopes, correlations = [], [], [], []
    for key in SOURCES:
        true_yaw, pred_yaw = yaw(batch["poses_gt"][key]), yaw(transforms[key])
        errors.append((pred_yaw - true_yaw).abs().mean())
        zero.append(true_yaw.abs().mean())
        slope, correlation = fit_with_intercept(pred_yaw, true_yaw)
        slopes.append(slope)
        correlations.append(correlation)
    stats["yaw_error_deg"] = math.degrees(float(torch.stack(errors).mean()))
    stats["zero_yaw_error_deg"] = math.degrees(float(torch.stack(zero).mean()))
    stats["yaw_slope"] = float(torch.stack(slopes).mean())
    stats["yaw_correlation"] = float(torch.stack(correlations).mean())
    return stats


@torch.no_grad()
def untrained_flow(batch: dict, sharpness: float) -> tuple[float, float]:
    """Correlation and slope (feature pixels per radian) of an *untrained* correlation encoder's mean horizontal
    flow (:func:`~mixdepth.networks.correlation.expected_displacement` of frames 0 and 1) against the true yaw."""
    encoder = CorrelationPoseEncoder()
    _, cost = encoder.correlate(*(imagenet_normalize(batch["inputs"][k]) for k in ("0", "1")))
    flow = expected_displacement(cost, *encoder.max_displacement, sharpness)
    slope, correlation = fit_with_intercept(yaw(batch["poses_gt"]["1"]), flow[:, 0].mean(dim=(1, 2)))
    # fit_with_intercept(x, y) regresses x on y: invert to feature pixels per radian of yaw.
    return float(correlation), float(1.0 / slope) * float(correlation) ** 2


@torch.no_grad()
def raw_shift(batch: dict, max_shift: float = 12.0, step: float = 0.5, margin: int = 40) -> torch.Tensor:
    """Per sample, the horizontal shift (pixels) of frame 1's grey values that best matches frame 0 (mean L1 away
    from ``margin`` columns at each side, linear interpolation): how visible the yaw is without any network."""
    grey = {k: batch["frames"][k].mean(dim=1) for k in ("0", "1")}
    width = grey["0"].shape[-1]
    shifts = torch.arange(-max_shift, max_shift + step / 2, step)
    errors = []
    for shift in shifts:
        x = torch.arange(width, dtype=torch.float32) + shift
        left = x.floor().long().clamp(0, width - 1)
        right = (left + 1).clamp(0, width - 1)
        w = x - x.floor()
        moved = grey["1"][..., left] * (1 - w) + grey["1"][..., right] * w
        errors.append((moved - grey["0"])[..., margin : width - margin].abs().mean(dim=(1, 2)))
    return shifts[torch.stack(errors, dim=1).argmin(dim=1)]


def describe(name: str, stats: dict[str, float]) -> str:
    """One line of :func:`evaluate`'s numbers."""
    return (
        f"{name} yaw error {stats['yaw_error_deg']:.2f} deg (no yaw: {stats['zero_yaw_error_deg']:.2f}),"
        f" slope {stats['yaw_slope']:+.2f}, correlation {stats['yaw_correlation']:+.2f},"
        f" rotation {stats['pose_rotation_error_deg']:.2f} deg,"
        f" translation direction {stats['pose_translation_angle_deg']:.1f} deg,"
        f" length ratio {stats['pose_translation_ratio']:.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loss", choices=("photometric", "supervised"), default="photometric")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--lr", type=float, default=2e-4)
    parser.add_argument("--architecture", choices=("stacked", "correlation"), default="stacked")
    parser.add_argument("--rotation-scale", type=float, default=0.05)
    parser.add_argument("--translation-scale", type=float, default=0.75)
    parser.add_argument("--train-samples", type=int, default=320)
    parser.add_argument("--height", type=int, default=64)
    parser.add_argument("--width", type=int, default=320)
    parser.add_argument("--eval-every", type=int, default=50)
    parser.add_argument("--seed", type=int, default=42)
    parser.add_argument("--raw-shift", action="store_true", help="only score the raw frames' best global shift")
    parser.add_argument("--untrained-flow", action="store_true", help="only score the untrained cost volume's flow")
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    size = (args.height, args.width)
    if args.raw_shift:
        val = SyntheticDataset("val", 32, *size, frame_ids=list(SOURCES), seed=args.seed)
        batch = collate([val[i] for i in range(len(val))])
        _, correlation = fit_with_intercept(raw_shift(batch), yaw(batch["poses_gt"]["1"]))
        print(f"best raw global shift vs yaw on {len(val)} validation samples: correlation {float(correlation):+.3f}")
        return
    if args.untrained_flow:
        val = SyntheticDataset("val", 32, *size, frame_ids=list(SOURCES), seed=args.seed)
        batch = collate([val[i] for i in range(len(val))])
        focal = float(batch["K"][0, 0, 0]) / FEATURE_REDUCTION
        for sharpness in (10.0, 30.0):
            correlation, gain = untrained_flow(batch, sharpness)
            print(f"sharpness {sharpness:g}: mean flow vs yaw correlation {correlation:+.2f}, gain {gain:.1f} feature"
                  f" px per rad (the focal length gives {focal:.1f})")  # fmt: skip
        return
    train = SyntheticDataset("train", args.train_samples, *size, frame_ids=list(SOURCES), seed=args.seed)
    val = SyntheticDataset("val", 32, *size, frame_ids=list(SOURCES), seed=args.seed)
    val_batch = collate([val[i] for i in range(len(val))])
    train_batch = collate([train[i] for i in range(min(len(train), len(val)))])
    net = PoseNet(
        "resnet18",
        rotation_scale=args.rotation_scale,
        translation_scale=args.translation_scale,
        architecture=args.architecture,
    )
    optimizer = torch.optim.Adam(net.parameters(), lr=args.lr)
    generator = torch.Generator().manual_seed(args.seed)
    order = torch.randperm(len(train), generator=generator).tolist()
    print(f"pose only ({args.architecture}), loss={args.loss}, {args.steps} steps, batch {args.batch}, lr {args.lr:g}, "
          f"rotation unit {args.rotation_scale:g} rad, translation unit {args.translation_scale:g} m")  # fmt: skip
    start, position, running = time.time(), 0, 0.0
    for step in range(1, args.steps + 1):
        if position + args.batch > len(order):
            order, position = torch.randperm(len(train), generator=generator).tolist(), 0
        batch = collate([train[i] for i in order[position : position + args.batch]])
        position += args.batch
        transforms, vectors = predict(net, batch)
        if args.loss == "photometric":
            loss = photometric_loss(batch, transforms)
        else:
            loss = supervised_loss(net, batch, vectors)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        running += float(loss.detach()) / args.eval_every
        if step % args.eval_every == 0 or step == 1:
            stats = evaluate(net, val_batch)
            train_stats = evaluate(net, train_batch)
            shown = running if step > 1 else float(loss.detach())
            print(
                f"step {step:4d} ({time.time() - start:5.0f} s) train loss {shown:.4f} | "
                + describe("val", stats)
                + f"; first training samples: yaw slope {train_stats['yaw_slope']:+.2f},"
                f" correlation {train_stats['yaw_correlation']:+.2f}",
                flush=True,
            )
            running = 0.0


if __name__ == "__main__":
    main()
