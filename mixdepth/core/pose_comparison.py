"""Predicted poses against the ground truth: the oracle-pose mixes of ``DepthSystem(oracle_pose=...)`` and the pose
network's errors logged in training (synthetic data, whose samples carry ``poses_gt``)."""

from __future__ import annotations

import torch

__all__ = ["pose_errors", "with_true_part"]


def with_true_part(predicted: torch.Tensor, truth: torch.Tensor, part: str) -> torch.Tensor:
    """``predicted`` ``(B, 4, 4)`` with one part taken from ``truth``: see ``DepthSystem(oracle_pose=...)``.

    ``"rotation"``: the true rotation block, the predicted translation; ``"translation"``: the reverse; ``"speed"``:
    the predicted transform with its translation scaled to the true translation's length (gradient still flows
    into the predicted direction and rotation).
    """
    truth = truth.to(predicted.dtype)
    out = predicted.clone()
    if part == "rotation":
        out[:, :3, :3] = truth[:, :3, :3]
    elif part == "translation":
        out[:, :3, 3] = truth[:, :3, 3]
    elif part == "speed":
        t = predicted[:, :3, 3]
        length = t.norm(dim=-1, keepdim=True).clamp(min=1e-9)
        out[:, :3, 3] = t / length * truth[:, :3, 3].norm(dim=-1, keepdim=True)
    else:
        raise ValueError(f"part must be 'rotation', 'translation' or 'speed', got {part!r}")
    return out


@torch.no_grad()
def pose_errors(predicted: dict[str, torch.Tensor], truth: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """How far the pose network is from the ground truth, over the temporal sources both name.

    Returns:
        ``stats/pose_rotation_error_deg`` (angle of ``R_pred^T R_gt``), ``stats/pose_translation_angle_deg`` (angle
        between the translation directions: scale-free, what monocular training can learn) and
        ``stats/pose_translation_ratio`` (predicted / true translation length: the monocular depth scale).
    """
    rotation, direction, ratio = [], [], []
    for source, T in predicted.items():
        if source == "s" or source not in truth:
            continue
        gt = truth[source].to(T.dtype)
        relative = T[:, :3, :3].transpose(1, 2) @ gt[:, :3, :3]
        cos = ((relative.diagonal(dim1=1, dim2=2).sum(-1) - 1) / 2).clamp(-1, 1)
        rotation.append(torch.rad2deg(torch.acos(cos)))
        t_pred, t_gt = T[:, :3, 3], gt[:, :3, 3]
        cos_t = torch.nn.functional.cosine_similarity(t_pred, t_gt, dim=-1).clamp(-1, 1)
        direction.append(torch.rad2deg(torch.acos(cos_t)))
        ratio.append(t_pred.norm(dim=-1) / t_gt.norm(dim=-1).clamp(min=1e-9))
    if not rotation:
        return {}
    return {
        "stats/pose_rotation_error_deg": torch.cat(rotation).mean(),
        "stats/pose_translation_angle_deg": torch.cat(direction).mean(),
        "stats/pose_translation_ratio": torch.cat(ratio).mean(),
    }
