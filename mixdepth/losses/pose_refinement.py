"""Photometric refinement of a predicted pose: a few damped Gauss-Newton steps over all six degrees of freedom.

Why: with the yaw search a pose network on the synthetic data ends within about 0.15 deg of the true pitch and roll,
0.09 deg of the yaw, about a degree of the translation direction and 4 % of its length (docs/results/synthetic.md,
section 32). The parallax that tells two depth hypotheses 10 % apart is a fraction of a pixel, and a 0.15 deg
rotation moves the image by about half a pixel, so the temporal neighbours' selection weights at the learned poses
are a coin toss where at the true poses they are right at four pixels in five. Direct image alignment (as in
direct visual odometry) fits the pose to the photometric error at the current depth. ``DepthSystem(pose_refinement=
N)`` applies the correction as a constant, like the yaw search: the networks train at the corrected pose.
"""

from __future__ import annotations

import torch

from mixdepth.core.geometry import pose_vec_to_matrix
from mixdepth.core.propagation import warp
from mixdepth.losses.yaw_search import alignment_inputs

# Forward-difference steps of the Jacobian: radians (rotation vector) and translation units (metres). At the
# synthetic focal length a 1e-4 rad turn moves the image by a hundredth of a pixel: within one bilinear cell.
ROTATION_STEP = 1e-4
TRANSLATION_STEP = 1e-3
REFINE_REDUCTION = 1
# A correction larger than these is refused (the sample keeps its pose): the start of training's flat depth, or a
# scene the depth gets wrong, can pull the fit far from any pose the pose network would learn.
MAX_ROTATION_DEG = 1.0
MAX_TRANSLATION_RATIO = 0.2


def with_pose_correction(T: torch.Tensor, correction: torch.Tensor) -> torch.Tensor:
    """``T`` ``(B, 4, 4)`` left-multiplied by the rigid transform of ``correction`` ``(B, 6)`` (rotation vector in
    radians, then translation): ``[R_c | t_c] T``."""
    if correction.ndim != 2 or correction.shape[-1] != 6 or T.shape != (correction.shape[0], 4, 4):
        raise ValueError(
            f"correction must be (B, 6) and T (B, 4, 4), got {tuple(correction.shape)} and {tuple(T.shape)}"
        )
    delta = pose_vec_to_matrix(correction[:, :3], correction[:, 3:]).to(T.dtype)
    return delta @ T


def _residuals(
    source: torch.Tensor, target: torch.Tensor, disp: torch.Tensor, K: torch.Tensor, T: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(B, C H W)`` colour residuals of the warp and ``(B, C H W)`` validity (per pixel, repeated per channel)."""
    warped, valid = warp(source, disp, K, T)
    valid = valid.expand_as(warped)
    return ((warped - target) * valid).flatten(1), valid.flatten(1)


@torch.no_grad()
def refine_pose(
    source: torch.Tensor,
    target: torch.Tensor,
    depth: torch.Tensor,
    K: torch.Tensor,
    T_src_from_tgt: torch.Tensor,
    iterations: int = 5,
    reduction: int = REFINE_REDUCTION,
) -> torch.Tensor:
    """The correction, per sample, that fits ``T_src_from_tgt`` to the photometric error at ``depth``.

    Levenberg-Marquardt on the colour residuals of the warp (Cauchy weights, so that pixels the depth gets wrong
    count less), with forward-difference Jacobians, at ``1 / reduction`` of the resolution (images and disparity
    area-downsampled, intrinsics rescaled). A step is kept only where it lowers the sample's robust cost, and a
    sample whose total correction passes :data:`MAX_ROTATION_DEG` or :data:`MAX_TRANSLATION_RATIO` of its
    translation's length keeps its pose.

    Args:
        source, target: ``(B, 3, H, W)`` images.
        depth: ``(B, 1, H, W)`` positive target depth (detached).
        K: ``(B, 3, 3)`` intrinsics at ``(H, W)``.
        T_src_from_tgt: ``(B, 4, 4)`` the pose to refine.
        iterations: Gauss-Newton steps (at least 1).

    Returns:
        ``(B, 6)`` the correction (apply with :func:`with_pose_correction`).
    """
    if not isinstance(iterations, int) or iterations < 1:
        raise ValueError(f"iterations must be a positive integer, got {iterations!r}")
    dtype = torch.float64  # the normal equations of six unknowns over thousands of residuals
    source_small, target_small, disp_small, K_small = (
        x.to(dtype) for x in alignment_inputs(source, target, depth, K, reduction)
    )
    T0 = T_src_from_tgt.to(dtype)
    batch = T0.shape[0]
    steps = torch.tensor([ROTATION_STEP] * 3 + [TRANSLATION_STEP] * 3, dtype=dtype, device=T0.device)
    correction = torch.zeros(batch, 6, dtype=dtype, device=T0.device)
    damping = torch.full((batch,), 1e-3, dtype=dtype, device=T0.device)

    def robust_cost(residual: torch.Tensor, valid: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
        cost = torch.log1p((residual / scale) ** 2) * valid
        return cost.sum(1) / valid.sum(1).clamp(min=1.0)

    residual, valid = _residuals(source_small, target_small, disp_small, K_small, with_pose_correction(T0, correction))
    # The Cauchy scale: twice the median absolute residual of the valid pixels at the starting pose, per sample.
    scale = torch.stack([2.0 * r[v > 0].abs().median().clamp(min=1e-3) if (v > 0).any() else r.new_ones(())
                         for r, v in zip(residual, valid, strict=True)])[:, None]  # fmt: skip
    cost = robust_cost(residual, valid, scale)
    eye = torch.eye(6, dtype=dtype, device=T0.device)
    for _ in range(iterations):
        columns = []
        for k in range(6):
            shifted = correction.clone()
            shifted[:, k] += steps[k]
            moved, _ = _residuals(source_small, target_small, disp_small, K_small, with_pose_correction(T0, shifted))
            columns.append((moved - residual) / steps[k])
        jacobian = torch.stack(columns, dim=-1) * valid[..., None]  # (B, N, 6)
        weight = valid / (1.0 + (residual / scale) ** 2)  # Cauchy IRLS weights
        hessian = jacobian.transpose(1, 2) @ (weight[..., None] * jacobian)
        gradient = jacobian.transpose(1, 2) @ (weight * residual)[..., None]
        damped = hessian + damping[:, None, None] * (hessian.diagonal(dim1=1, dim2=2)[:, :, None] * eye + 1e-12 * eye)
        step = -torch.linalg.solve(damped, gradient)[..., 0]
        trial = correction + step
        trial_residual, trial_valid = _residuals(
            source_small, target_small, disp_small, K_small, with_pose_correction(T0, trial)
        )
        trial_cost = robust_cost(trial_residual, trial_valid, scale)
        better = trial_cost < cost
        correction = torch.where(better[:, None], trial, correction)
        residual = torch.where(better[:, None], trial_residual, residual)
        valid = torch.where(better[:, None], trial_valid, valid)
        cost = torch.where(better, trial_cost, cost)
        damping = torch.where(better, damping * 0.3, damping * 10.0)
    too_far = (torch.rad2deg(correction[:, :3].norm(dim=1)) > MAX_ROTATION_DEG) | (
        correction[:, 3:].norm(dim=1) > MAX_TRANSLATION_RATIO * T0[:, :3, 3].norm(dim=1)
    )
    correction = torch.where(too_far[:, None], torch.zeros_like(correction), correction)
    return correction.to(T_src_from_tgt.dtype)
