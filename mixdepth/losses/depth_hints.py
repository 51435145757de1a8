"""Stereo depth hints (Watson et al., ICCV 2019): a proxy disparity from a photometric sweep, used only where it wins.

Why: in mode S the networks start 6-8 px from the near objects' disparity while the photometric loss's basin there
is about 3 px wide (``docs/results/synthetic.md``, section 6), so gradient descent on the photometric error cannot
reach the objects, and no selection between two components can sharpen an object that neither resolves. The same
cost has its global minimum within 1 px of the truth at 95 % of those pixels. A winner-take-all sweep of the stereo
partner over every disparity of the output range finds that minimum directly; the hint then pulls the prediction
towards it wherever the hint's photometric error is lower than the prediction's (Depth Hints' rule), and nowhere
else, so a prediction that becomes better than the hint is left to the photometric loss.

Not part of the paper: an option of this project for both methods (``model.hint_weight``, 0 = off).

Two classic stereo remedies for the sweep's errors at object outlines are options of the sweep (``HintSweep``):
a centred 3x3 SSIM window at a background pixel next to a foreground edge also sees the foreground, which matches
at the foreground's disparity, so the winner-take-all hint *fattens* the foreground by about a pixel (on the
synthetic validation split the centred hint puts 70 % of the far-side boundary pixels of objects on the object). A
*shiftable* window scores each pixel with the best of the nine 3x3 windows that contain it (Scharstein & Szeliski,
IJCV 2002, "shiftable windows"), one of which lies on the pixel's own side. Background next to an object that the
partner cannot see (a half-occlusion, as wide as the two sides' disparity gap) has no true match at all; a
*left-right check* sweeps from the partner's side too and drops the hint wherever the two disagree.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

from mixdepth.core.geometry import invert_transform
from mixdepth.core.photometric import SSIM_WEIGHT, TargetStats, photometric_error, target_window_stats
from mixdepth.core.propagation import warp
from mixdepth.losses.reprojection import INVALID_ERROR
from mixdepth.losses.selection import component_gate

__all__ = [
    "HINT_STEP_PX",
    "MAX_CANDIDATES",
    "HINT_WINDOWS",
    "HintSweep",
    "StereoHint",
    "stereo_hint",
    "left_right_consistent",
    "hint_loss_map",
    "nearest_to_hint",
    "mixture_hint_map",
    "hint_alpha_targets",
]

# Spacing of the swept disparities in pixels of the compared images; the minimum is then refined to a fraction of a
# pixel by a parabola through the three costs around it.
HINT_STEP_PX = 1.0
# More candidates than this means a depth range far wider than the data's (e.g. none given): refused, not slowed.
MAX_CANDIDATES = 512
# "centred": the training loss's own error (its SSIM window centred on the pixel); "shiftable": the best of the
# nine windows containing the pixel (module docstring).
HINT_WINDOWS = ("centred", "shiftable")


class HintSweep(NamedTuple):
    """How a method sweeps its hint: the depths ``(min, max)`` in metres, the SSIM window (one of
    :data:`HINT_WINDOWS`) and the left-right check's tolerance in pixels of shift (0 = no check)."""

    depths: tuple[float, float]
    window: str = "centred"
    lr_check_px: float = 0.0


class StereoHint(NamedTuple):
    """The hint's metric disparity and its photometric error, both ``(B, 1, H, W)``; the error is
    :data:`~mixdepth.losses.reprojection.INVALID_ERROR` where no swept disparity keeps the warp in view."""

    disp: torch.Tensor
    error: torch.Tensor


def _parabola_offset(left: torch.Tensor, centre: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
    """Offset in ``[-0.5, 0.5]`` steps of the vertex of the parabola through three equally spaced costs (0 where the
    three do not form a minimum or a neighbour is missing)."""
    curvature = left - 2 * centre + right
    usable = (curvature > 0) & (left < INVALID_ERROR) & (right < INVALID_ERROR)
    offset = (left - right) / (2 * curvature.clamp(min=1e-12))
    return torch.where(usable, offset.clamp(-0.5, 0.5), torch.zeros_like(offset))


@torch.no_grad()
def stereo_hint(
    source: torch.Tensor,
    target: torch.Tensor,
    K: torch.Tensor,
    T_src_from_tgt: torch.Tensor,
    depth_limits: tuple[float, float],
    ssim_weight: float = SSIM_WEIGHT,
    target_stats: TargetStats | None = None,
    step_px: float = HINT_STEP_PX,
    window: str = "centred",
    lr_check_px: float = 0.0,
) -> StereoHint:
    """Per pixel, the disparity of a sweep over ``depth_limits`` whose warp of ``source`` matches ``target`` best.

    The swept metric disparities are equally spaced between ``1 / max_depth`` and ``1 / min_depth``, at most
    ``step_px`` pixels apart for every sample (a rectified pair: the shift in pixels is ``fx |t| disp``); each
    candidate's error is the training loss's per-pixel SSIM + L1 (paper eq. 7) of
    :func:`~mixdepth.core.propagation.warp`.
    The winner is refined by a parabola through its neighbours' costs and its error recomputed there. Only the best
    cost and its two neighbours are kept, so memory does not grow with the number of candidates. With
    ``window="shiftable"`` a candidate's SSIM term at a pixel is the lowest of the nine 3x3 windows containing it
    (its L1 term stays the pixel's own); that cost only chooses the disparity, and the returned error is the training
    loss of the hint map itself (every pixel warped at its own hint). With the centred window it is the sweep's cost
    of the winner (section 10's runs). With
    ``lr_check_px > 0`` the partner is swept against the target as well, and the error is set to
    :data:`~mixdepth.losses.reprojection.INVALID_ERROR` where :func:`left_right_consistent` fails.

    Args:
        source: ``(B, 3, H, W)`` stereo partner.
        target: ``(B, 3, H, W)`` target image.
        K: ``(B, 3, 3)`` intrinsics at ``(H, W)``.
        T_src_from_tgt: ``(B, 4, 4)`` the stereo transform (a translation along the baseline).
        depth_limits: ``(min_depth, max_depth)`` metres, the depths the hint may take.
        ssim_weight: SSIM weight of the error.
        target_stats: the target's window statistics when already computed.
        step_px: spacing of the sweep in pixels.
        window: one of :data:`HINT_WINDOWS`.
        lr_check_px: the left-right check's tolerance in pixels of shift (0 = no check, one sweep).

    Returns:
        :class:`StereoHint` ``(disp, error)``, both ``(B, 1, H, W)``, detached.
    """
    if source.ndim != 4 or source.shape != target.shape or source.shape[1] != 3:
        raise ValueError(
            f"source and target must both be (B, 3, H, W), got {tuple(source.shape)} and {tuple(target.shape)}"
        )
    min_depth, max_depth = (float(x) for x in depth_limits)
    if not 0 < min_depth < max_depth:
        raise ValueError(f"depth_limits must be 0 < min_depth < max_depth, got {depth_limits!r}")
    if not step_px > 0:
        raise ValueError(f"step_px must be positive, got {step_px!r}")
    if window not in HINT_WINDOWS:
        raise ValueError(f"window must be one of {HINT_WINDOWS}, got {window!r}")
    if isinstance(lr_check_px, bool) or not isinstance(lr_check_px, (int, float)) or not lr_check_px >= 0:
        raise ValueError(f"lr_check_px must be a number >= 0 (0: no left-right check), got {lr_check_px!r}")
    translation = T_src_from_tgt[:, :3, 3].float()
    baseline = translation.norm(dim=-1)
    if not (baseline > 0).all():
        raise ValueError("the stereo transform must translate the camera (a zero baseline has no disparity)")
    if not (translation[:, 1:].abs() <= 1e-3 * baseline[:, None]).all():
        raise ValueError(
            "the stereo hint needs a rectified pair (a translation along x only); T_stereo translates by "
            f"{translation.tolist()}"
        )
    # Pixels of shift per unit of metric disparity, per sample.
    span_px = float((K[:, 0, 0].float() * baseline * (1 / min_depth - 1 / max_depth)).max())
    count = max(3, int(math.ceil(span_px / step_px)) + 1)
    if count > MAX_CANDIDATES:
        raise ValueError(
            f"the stereo hint would sweep {count} disparities over {min_depth:g}-{max_depth:g} m (more than "
            f"{MAX_CANDIDATES}); give the data's depth range (data.depth_range, which model.depth_range follows)"
        )
    # The sweep's argmin and parabola need full precision: never under autocast, never in half precision.
    if target.dtype in (torch.float16, torch.bfloat16):
        source, target, target_stats = source.float(), target.float(), None
    with torch.autocast(device_type=target.device.type, enabled=False):
        hint = _sweep(source, target, K, T_src_from_tgt, min_depth, max_depth, count, ssim_weight, target_stats, window)
        if lr_check_px > 0:
            T_tgt_from_src = invert_transform(T_src_from_tgt.float())
            partner_stats = target_window_stats(source)  # once, not per candidate
            seen = _sweep(
                target, source, K, T_tgt_from_src, min_depth, max_depth, count, ssim_weight, partner_stats, window
            )
            agree = left_right_consistent(hint.disp, seen.disp, K, T_src_from_tgt, lr_check_px)
            hint = StereoHint(hint.disp, torch.where(agree, hint.error, torch.full_like(hint.error, INVALID_ERROR)))
        return hint


def left_right_consistent(
    disp: torch.Tensor, partner_disp: torch.Tensor, K: torch.Tensor, T_src_from_tgt: torch.Tensor, max_px: float
) -> torch.Tensor:
    """Where the partner's disparity, read where ``disp`` sends each target pixel, agrees with ``disp``.

    The classic stereo occlusion test: a target pixel the partner cannot see has no true match, and the partner's
    own sweep at the place it lands belongs to the surface in front.

    Args:
        disp: ``(B, 1, H, W)`` the target's metric disparity.
        partner_disp: ``(B, 1, H, W)`` the partner's metric disparity, swept from the partner's side.
        K: ``(B, 3, 3)`` intrinsics.
        T_src_from_tgt: ``(B, 4, 4)`` the rectified stereo transform from target to partner.
        max_px: tolerance in pixels of shift (``fx |t| |disp - partner_disp|``).

    Returns:
        ``(B, 1, H, W)`` bool: in the partner's view and within ``max_px``.
    """
    seen, valid = warp(partner_disp, disp, K, T_src_from_tgt)
    px_per_disp = (K[:, 0, 0] * T_src_from_tgt[:, :3, 3].norm(dim=-1)).abs().view(-1, 1, 1, 1)
    return valid & ((seen - disp).abs() * px_per_disp <= max_px)


def _sweep(
    source: torch.Tensor,
    target: torch.Tensor,
    K: torch.Tensor,
    T_src_from_tgt: torch.Tensor,
    min_depth: float,
    max_depth: float,
    count: int,
    ssim_weight: float,
    target_stats: TargetStats | None,
    window: str,
) -> StereoHint:
    """The sweep of :func:`stereo_hint` over ``count`` disparities, inputs already checked."""
    batch, _, height, width = target.shape
    low = torch.full((batch, 1, 1, 1), 1 / max_depth, dtype=target.dtype, device=target.device)
    step = (1 / min_depth - 1 / max_depth) / (count - 1)

    def candidate_error(disp: torch.Tensor, window: str = window) -> torch.Tensor:
        warped, valid = warp(source, disp, K, T_src_from_tgt)
        if window == "centred":
            error = photometric_error(warped, target, ssim_weight, target_stats)
        else:
            ssim_term = photometric_error(warped, target, 1.0, target_stats)
            # Windows centred on pixels whose warp left the view must not be the best one.
            ssim_term = torch.where(valid, ssim_term, torch.full_like(ssim_term, INVALID_ERROR))
            best_window = -F.max_pool2d(-ssim_term, 3, stride=1, padding=1)
            l1 = (warped - target).abs().mean(1, keepdim=True)
            error = ssim_weight * best_window + (1 - ssim_weight) * l1
        return torch.where(valid, error, torch.full_like(error, INVALID_ERROR))

    shape = (batch, 1, height, width)
    best = torch.full(shape, float("inf"), dtype=target.dtype, device=target.device)
    best_index = torch.zeros(shape, dtype=torch.long, device=target.device)
    left, right = torch.full_like(best, INVALID_ERROR), torch.full_like(best, INVALID_ERROR)
    previous = torch.full_like(best, INVALID_ERROR)
    for k in range(count):
        cost = candidate_error((low + k * step).expand(shape))
        # The cost after the current best is its right neighbour (set before the best can move to k).
        right = torch.where(best_index == k - 1, cost, right)
        improved = cost < best
        left = torch.where(improved, previous, left)
        right = torch.where(improved, torch.full_like(right, INVALID_ERROR), right)
        best_index = torch.where(improved, torch.full_like(best_index, k), best_index)
        best = torch.minimum(best, cost)
        previous = cost
    index = best_index.to(target.dtype) + _parabola_offset(left, best, right)
    disp = low + index * step
    error = candidate_error(disp)
    # Keep the refinement only where it did not make the match worse.
    coarse = low + best_index.to(target.dtype) * step
    keep_coarse = best < error
    hint_disp = torch.where(keep_coarse, coarse, disp)
    if window == "centred":
        return StereoHint(hint_disp, torch.where(keep_coarse, best, error))
    # The shiftable cost only chooses the disparity; the hint's error is the training loss's there, so that "where
    # the hint wins" compares like with like (the shiftable cost is lower, and the hint would win nearly everywhere).
    return StereoHint(hint_disp, candidate_error(hint_disp, "centred"))


def hint_loss_map(disp: torch.Tensor, hint: StereoHint, error: torch.Tensor) -> torch.Tensor:
    """Per pixel and channel ``|log disp - log disp_hint|`` where the hint's error is below ``error``, else 0.

    The log-disparity difference is scale-free, so the term means the same at every depth and for every unit of the
    data (Depth Hints use ``log(1 + |depth - depth_hint|)`` in their training units).

    Args:
        disp: ``(B, K, H, W)`` predicted disparities (K = 1 baseline, 2 mixture means).
        hint: :func:`stereo_hint` at ``(H, W)``.
        error: ``(B, K, H, W)`` the prediction's photometric error (after the minimum over sources).

    Returns:
        ``(B, K, H, W)``.
    """
    hint_shape = (disp.shape[0], 1, *disp.shape[-2:]) if disp.ndim == 4 else None
    if disp.ndim != 4 or error.shape != disp.shape or tuple(hint.disp.shape) != hint_shape:
        raise ValueError(
            f"disp and error must be (B, K, H, W) of one shape with a hint at (H, W), got {tuple(disp.shape)}, "
            f"{tuple(error.shape)} and a hint of {tuple(hint.disp.shape)}"
        )
    wins = (hint.error < error) & (hint.error < INVALID_ERROR)
    return torch.where(wins, (disp.clamp(min=1e-12).log() - hint.disp.log()).abs(), torch.zeros_like(disp))


def nearest_to_hint(mu: torch.Tensor, hint: StereoHint) -> torch.Tensor:
    """One-hot ``(B, 2, H, W)``: the mixture component whose mean disparity is nearer the hint's in log disparity
    (component 1 at a tie), detached.

    Args:
        mu: ``(B, 2, H, W)`` component mean disparities.
        hint: :func:`stereo_hint` at ``(H, W)``.
    """
    if mu.ndim != 4 or mu.shape[1] != 2 or hint.disp.shape[-2:] != mu.shape[-2:]:
        raise ValueError(
            f"mu must be (B, 2, H, W) with a hint at (H, W), got {tuple(mu.shape)}, {tuple(hint.disp.shape)}"
        )
    gap = (mu.detach().clamp(min=1e-12).log() - hint.disp.log()).abs()
    second = (gap[:, 1:2] < gap[:, 0:1]).to(mu.dtype)
    return torch.cat([1 - second, second], dim=1)


def mixture_hint_map(
    mu: torch.Tensor, hint: StereoHint, error: torch.Tensor, gate: torch.Tensor, rule: str = "gate"
) -> torch.Tensor:
    """``(B, 1, H, W)``: :func:`hint_loss_map` of the one component per pixel that the hint pulls.

    Args:
        mu: ``(B, 2, H, W)`` component mean disparities.
        hint: :func:`stereo_hint` at ``(H, W)``.
        error: ``(B, 2, H, W)`` each component's photometric error (after the minimum over sources).
        gate: ``(B, 2, H, W)`` the one-hot choice ``L_mu`` trains.
        rule: ``"gate"`` (pull the gated component) or ``"nearest"`` (the one whose mean is nearer the hint).
    """
    pulled = gate.detach() if rule == "gate" else nearest_to_hint(mu, hint)
    return (pulled * hint_loss_map(mu, hint, error)).sum(1, keepdim=True)


def hint_alpha_targets(
    mu: torch.Tensor,
    hint: StereoHint,
    targets: torch.Tensor,
    weights: torch.Tensor | None = None,
    decided: float | None = None,
) -> torch.Tensor:
    """``L_alpha``'s ``(B, 2, H, W)`` targets with the component nearer the hint (one-hot) wherever the sweep found a
    match in view (``hint.error`` below :data:`~mixdepth.losses.reprojection.INVALID_ERROR`), ``targets`` elsewhere.

    With ``decided`` (above 0; above 1 never met) and the selection weights ``weights`` ``(B, 2, H, W)``
    (eqs. 8-10), a pixel where ``w`` is that decided (``|w_2 - w_1| >= decided``) takes ``w``'s own choice
    (one-hot, :func:`~mixdepth.losses.selection.component_gate`) instead: the photometric comparison overrules the
    stereo sweep where it is sure, e.g. with the temporal neighbours as sources (mode MS), which see depth errors
    the stereo partner cannot.
    """
    hinted = torch.where(hint.error < INVALID_ERROR, nearest_to_hint(mu, hint), targets)
    if decided is None:
        return hinted
    if weights is None:
        raise ValueError("hint_alpha_targets: decided needs the selection weights")
    weights = weights.detach()
    sure = (weights[:, 1:2] - weights[:, 0:1]).abs() >= decided  # never a tie, so the gate's tie rule never acts
    return torch.where(sure, component_gate(weights), hinted)
