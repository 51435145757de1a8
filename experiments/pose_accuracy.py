"""How close a trained run's poses come to the truth, per axis: the pose network alone, after its yaw search, and after
``system.pose_refinement``.

The temporal neighbours' evidence for a mixture's choice is a fraction of a pixel of parallax (docs/results/
synthetic.md, section 32), so the mean rotation error the training logs is not enough: this prints, over the run's
own validation split (never its test split) and both neighbours, the mean absolute rotation error about each camera
axis (x: pitch, y: yaw, z: roll; the rotation vector of ``R_pred R_gt^T``), the mean absolute error of each
component of the unit translation direction, and the mean predicted / true translation length. Each stage uses the
run's finest-scale depth, as the loss does. No training, no change to any run or metric.

    python experiments/pose_accuracy.py logs/research/RUN [...] [--samples 32] [--pose-refinement 5]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from boundary_breakdown import ScoredRun
from boundary_sides import run_split
from kornia.geometry.conversions import rotation_matrix_to_axis_angle
from torch.utils.data import default_collate

AXES = ("pitch", "yaw", "roll")


def pose_axis_errors(predicted: torch.Tensor, truth: torch.Tensor) -> dict[str, float]:
    """One pose's errors: ``{pitch, yaw, roll}`` (degrees, the rotation vector of ``R_pred R_gt^T``), ``dir_x,
    dir_y, dir_z`` (the unit translation directions' difference) and ``length`` (predicted / true length).

    Args:
        predicted, truth: ``(4, 4)`` transforms.
    """
    truth = truth.to(predicted.dtype)
    relative = predicted[:3, :3] @ truth[:3, :3].T
    angles = torch.rad2deg(rotation_matrix_to_axis_angle(relative[None]))[0]
    t_pred, t_true = predicted[:3, 3], truth[:3, 3]
    direction = t_pred / t_pred.norm() - t_true / t_true.norm()
    out = {axis: float(angle.abs()) for axis, angle in zip(AXES, angles, strict=True)}
    out |= {f"dir_{axis}": float(value.abs()) for axis, value in zip("xyz", direction, strict=True)}
    return out | {"length": float(t_pred.norm() / t_true.norm())}


@torch.no_grad()
def pose_accuracy(run: Path, samples: int, pose_refinement: int) -> dict[str, dict[str, float]]:
    """Mean :func:`pose_axis_errors` per stage (``pose net``, ``+ yaw search`` where the run used it, ``+ refinement
    N`` where ``pose_refinement`` is above 0) over the run's validation split and both neighbours."""
    scored = ScoredRun(run)
    system = scored.system
    if system.pose_net is None:
        raise ValueError(f"{run}: no pose network (sources {list(system.source_ids)}); train in mode M or MS")
    stages = {"pose net": (False, 0)}
    if system.yaw_search:
        stages["+ yaw search"] = (True, 0)
    if pose_refinement:
        stages[f"+ refinement {pose_refinement}"] = (system.yaw_search, pose_refinement)
    dataset = run_split(scored, samples, "val", tuple(system.source_ids))
    totals: dict[str, list[dict[str, float]]] = {stage: [] for stage in stages}
    for index in range(len(dataset)):
        batch = default_collate([dataset[index]])
        outputs = system.depth_net(batch["inputs"]["0"])
        for stage, (search, steps) in stages.items():
            system.yaw_search, system.pose_refinement = search, steps
            transforms, _ = system.loss_transforms(batch, outputs)
            for fid in ("-1", "1"):
                totals[stage].append(pose_axis_errors(transforms[fid][0], batch["poses_gt"][fid][0]))
    means = {}
    for stage, rows in totals.items():
        means[stage] = {key: sum(row[key] for row in rows) / len(rows) for key in rows[0]}
    return means


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--samples", type=int, default=32, help="validation samples")
    parser.add_argument("--pose-refinement", type=int, default=0, help="also this many refinement steps (0: not)")
    args = parser.parse_args()
    for run in args.runs:
        for stage, values in pose_accuracy(run, args.samples, args.pose_refinement).items():
            print(run.name, stage, {key: round(value, 4) for key, value in values.items()}, flush=True)


if __name__ == "__main__":
    main()
