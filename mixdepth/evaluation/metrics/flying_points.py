"""FlyingPoints: the share of predicted depths left floating between foreground and background at ground-truth
depth discontinuities (the spurious points of the paper's Figure 2). No reference system reports it.

Definitions, for a valid GT pixel i with fg_i = min and bg_i = max of the valid GT depths in its 3x3
neighbourhood (invalid pixels are ignored) and gap_i = bg_i - fg_i:

- i is a *discontinuity pixel* when (1) bg_i > (1 + min_rel_gap) * fg_i (default: background more than 20 %
  farther than the foreground), (2) the GT at i is itself within ``rel_margin * gap_i`` of fg_i or bg_i, and
  (3) i is not on the one-pixel image border. Condition (2) rejects slanted surfaces (road, walls at grazing
  angles), whose 3x3 range can be large but whose centre lies mid-way, while at a true step the centre belongs
  to one side; it also makes the metric 0 for ``pred = gt``. Condition (3) exists because a cut neighbourhood
  would make the end of a slanted surface look like a step.
- the prediction at i *flies* when fg_i + rel_margin * gap_i < pred_i < bg_i - rel_margin * gap_i.

FlyingPoints = 100 * (flying discontinuity pixels) / (discontinuity pixels), 0 when there is none.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from mixdepth.evaluation.metrics.image import (
    ArrayLike,
    _as_depth_image,
    _as_mask,
    _check_positive_at,
    _check_same_shape,
    _default_valid,
)

__all__ = ["depth_discontinuities", "flying_points_counts", "flying_points"]


def _check_fraction(value: float, name: str, upper: float) -> None:
    if not isinstance(value, int | float) or not 0 <= value < upper:
        raise ValueError(f"{name} must be a number in [0, {upper}), got {value!r}")


@torch.no_grad()
def depth_discontinuities(
    gt: ArrayLike,
    valid: ArrayLike | None = None,
    rel_margin: float = 0.1,
    min_rel_gap: float = 0.2,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Ground-truth depth discontinuity pixels with their foreground and background depths (module docstring).

    Args:
        gt: ground-truth depth ``(H, W)`` (or ``(1, H, W)``, ``(1, 1, H, W)``), metres.
        valid: boolean mask of the same size; default ``gt > 0`` and finite.
        rel_margin: band margin as a fraction of the gap, in [0, 0.5).
        min_rel_gap: a discontinuity needs ``bg > (1 + min_rel_gap) * fg``.

    Returns:
        ``(mask, fg, bg)``, each ``(H, W)``: the boolean discontinuity mask and the float64 3x3 minimum and maximum
        of the valid GT (inf / -inf where a neighbourhood has no valid pixel).
    """
    gt_t = _as_depth_image(gt, "gt")
    valid_t = _default_valid(gt_t) if valid is None else _as_mask(valid, "valid", gt_t.shape).to(gt_t.device)
    _check_fraction(rel_margin, "rel_margin", 0.5)
    if not isinstance(min_rel_gap, int | float) or not min_rel_gap > 0:
        raise ValueError(f"min_rel_gap must be a positive number, got {min_rel_gap!r}")
    _check_positive_at(gt_t, valid_t, "gt")

    depth = gt_t.double()[None, None]
    valid4 = valid_t[None, None]
    # -inf makes invalid (and, before the border is dropped, out-of-image) pixels neutral for both pools
    for_max = F.pad(torch.where(valid4, depth, -math.inf), (1, 1, 1, 1), value=-math.inf)
    for_min = F.pad(torch.where(valid4, -depth, -math.inf), (1, 1, 1, 1), value=-math.inf)
    bg = F.max_pool2d(for_max, kernel_size=3, stride=1)[0, 0]
    fg = -F.max_pool2d(for_min, kernel_size=3, stride=1)[0, 0]

    gap = bg - fg
    centre = gt_t.double()
    centre_on_a_side = (centre <= fg + rel_margin * gap) | (centre >= bg - rel_margin * gap)
    mask = valid_t & (bg > (1.0 + min_rel_gap) * fg) & centre_on_a_side
    interior = torch.zeros_like(mask)
    interior[1:-1, 1:-1] = True
    mask = mask & interior
    return mask, fg, bg


@torch.no_grad()
def flying_points_counts(
    pred: ArrayLike,
    gt: ArrayLike,
    valid: ArrayLike | None = None,
    rel_margin: float = 0.1,
    min_rel_gap: float = 0.2,
) -> tuple[int, int]:
    """Number of flying predictions and of GT discontinuity pixels, for pooling over a data set.

    Args:
        pred: predicted depth ``(H, W)`` (or ``(1, H, W)``, ``(1, 1, H, W)``), metres.
        gt: ground-truth depth of the same size, metres.
        valid: boolean mask of the same size; default ``gt > 0`` and finite.
        rel_margin: margin from fg and bg as a fraction of the gap.
        min_rel_gap: a discontinuity needs ``bg > (1 + min_rel_gap) * fg``.

    Returns:
        ``(flying, discontinuities)``.
    """
    pred_t = _as_depth_image(pred, "pred")
    gt_t = _as_depth_image(gt, "gt")
    _check_same_shape(pred_t, gt_t, "pred", "gt")
    valid_t = _default_valid(gt_t) if valid is None else _as_mask(valid, "valid", gt_t.shape).to(gt_t.device)
    mask, fg, bg = depth_discontinuities(gt_t, valid_t, rel_margin=rel_margin, min_rel_gap=min_rel_gap)
    _check_positive_at(pred_t.to(mask.device), mask, "pred")

    margin = rel_margin * (bg - fg)
    prediction = pred_t.to(mask.device).double()
    flying = mask & (prediction > fg + margin) & (prediction < bg - margin)
    return int(flying.sum()), int(mask.sum())


def flying_points(
    pred: ArrayLike,
    gt: ArrayLike,
    valid: ArrayLike | None = None,
    rel_margin: float = 0.1,
    min_rel_gap: float = 0.2,
) -> float:
    """Percentage of predictions at GT depth discontinuities that fly between foreground and background.

    See the module docstring for the definitions; only valid pixels count.

    Args:
        pred: predicted depth ``(H, W)`` (or ``(1, H, W)``, ``(1, 1, H, W)``), metres.
        gt: ground-truth depth of the same size, metres.
        valid: boolean mask of the same size; default ``gt > 0`` and finite.
        rel_margin: margin from fg and bg as a fraction of the gap (0.1: more than 10 % of the gap from both).
        min_rel_gap: a discontinuity needs ``bg > (1 + min_rel_gap) * fg``.

    Returns:
        percentage in [0, 100]; 0.0 when the GT has no discontinuity.
    """
    flying, total = flying_points_counts(pred, gt, valid, rel_margin=rel_margin, min_rel_gap=min_rel_gap)
    return 100.0 * flying / total if total else 0.0
