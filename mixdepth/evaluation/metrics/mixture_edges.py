"""Why a mixture does or does not remove flying points: what its two components do at ground-truth depth
discontinuities (the pixels of :func:`~mixdepth.evaluation.metrics.flying_points.depth_discontinuities`).

Two counts separate the possible failures of the method:

- *ComponentSplit*: the components straddle the edge, one nearer the foreground and one nearer the background
  (``min(d_1, d_2) < (fg + bg) / 2 < max(d_1, d_2)``). Low means the components did not specialise at edges.
- *OracleFlyingPoints*: FlyingPoints of the component nearer the ground truth at each pixel, i.e. with a perfect
  selection. Near the selected FlyingPoints means the components themselves fly; far below means alpha picks the
  wrong component.

Neither exists in the paper; they are diagnostics for the reproduction (``docs/results/synthetic.md``).
"""

from __future__ import annotations

import torch

from mixdepth.evaluation.metrics.flying_points import depth_discontinuities
from mixdepth.evaluation.metrics.image import ArrayLike, _as_depth_image, _as_mask, _check_positive_at, _default_valid

__all__ = ["component_edge_counts"]


@torch.no_grad()
def component_edge_counts(
    component_depth: torch.Tensor,
    gt: ArrayLike,
    valid: ArrayLike | None = None,
    rel_margin: float = 0.1,
    min_rel_gap: float = 0.2,
) -> dict[str, int]:
    """Counts behind ComponentSplit and OracleFlyingPoints, for pooling over a data set.

    Args:
        component_depth: ``(2, H, W)`` depth of each mixture component, metres, scaled as the prediction is.
        gt: ground-truth depth ``(H, W)``, metres.
        valid: boolean mask ``(H, W)``; default ``gt > 0`` and finite.
        rel_margin, min_rel_gap: as in :func:`~mixdepth.evaluation.metrics.flying_points.flying_points_counts`.

    Returns:
        ``{"discontinuities", "split", "oracle_flying"}`` pixel counts.
    """
    gt_t = _as_depth_image(gt, "gt")
    if component_depth.ndim != 3 or component_depth.shape[0] != 2 or component_depth.shape[1:] != gt_t.shape:
        raise ValueError(
            f"component_depth must be (2, H, W) with (H, W) = {tuple(gt_t.shape)}, got {tuple(component_depth.shape)}"
        )
    valid_t = _default_valid(gt_t) if valid is None else _as_mask(valid, "valid", gt_t.shape).to(gt_t.device)
    mask, fg, bg = depth_discontinuities(gt_t, valid_t, rel_margin=rel_margin, min_rel_gap=min_rel_gap)
    depth = component_depth.to(mask.device).double()
    for k in range(2):
        _check_positive_at(depth[k], mask, f"component_depth[{k}]")

    middle = 0.5 * (fg + bg)
    split = mask & (depth.min(0).values < middle) & (depth.max(0).values > middle)
    reference = gt_t.to(mask.device).double()
    nearer_first = (depth[0] - reference).abs() <= (depth[1] - reference).abs()
    oracle = torch.where(nearer_first, depth[0], depth[1])
    margin = rel_margin * (bg - fg)
    oracle_flying = mask & (oracle > fg + margin) & (oracle < bg - margin)
    return {"discontinuities": int(mask.sum()), "split": int(split.sum()), "oracle_flying": int(oracle_flying.sum())}
