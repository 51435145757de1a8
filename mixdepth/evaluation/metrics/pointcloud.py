"""Point-cloud metrics (Chamfer distance, F-Score, IoU) between back-projected predicted and ground-truth depth.

Both clouds are back-projected from the same pixels (the ground-truth-valid ones), so they hold the same number of
points; nearest neighbours are searched in both directions with ``scipy.spatial.cKDTree``.

Time is bounded whatever the prediction. An exact nearest-neighbour query from a point far from the other cloud
visits many tree nodes (a constant 30 m prediction against a dense 192x640 ground truth took 2.6 s on one core, a
near-perfect one 0.5 s), so:

* F-Score and IoU only need to know whether a neighbour lies within the threshold: the queries carry
  ``distance_upper_bound=threshold`` and stop there. Exact.
* Chamfer needs the distances themselves: it is the exact mean over every point when a cloud has at most
  ``chamfer_samples`` points (8192 by default), and otherwise the mean over a seeded uniform subsample of that many
  query points per direction, each against the *full* other cloud (an unbiased estimate; on the synthetic test
  images it is within 0.3 % of the exact value). ``chamfer_samples=None`` asks for the exact value at any size.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from mixdepth.evaluation.metrics.image import (
    ArrayLike,
    _as_depth_image,
    _as_mask,
    _as_tensor,
    _check_positive_at,
    _check_same_shape,
    _default_valid,
)

__all__ = ["CHAMFER_SAMPLES", "backproject_to_points", "pointcloud_metrics"]

CHAMFER_SAMPLES = 8192
# Fixed: the subsample must be the same for every run and every model that is compared.
_CHAMFER_SEED = 0


def _as_intrinsics(K: ArrayLike) -> np.ndarray:
    K_t = _as_tensor(K, "K")
    if K_t.ndim == 3 and K_t.shape[0] == 1:
        K_t = K_t[0]
    if K_t.shape != (3, 3):
        raise ValueError(f"K must be a (3, 3) intrinsic matrix (or (1, 3, 3)), got {tuple(K_t.shape)}")
    K_np = K_t.detach().cpu().double().numpy()
    if not np.isfinite(K_np).all() or abs(np.linalg.det(K_np)) < 1e-12:
        raise ValueError(f"K must be finite and invertible, got {K_np.tolist()}")
    return K_np


def backproject_to_points(depth: ArrayLike, K: ArrayLike, mask: ArrayLike) -> np.ndarray:
    """Back-project the masked pixels of a depth map to 3-D camera-frame points.

    Pixel centres are at integer coordinates (the top-left centre is (0, 0)): the point of pixel (u, v) with depth
    z is ``z * K^-1 [u, v, 1]^T``, so z is the distance along the optical axis, not along the ray.

    Args:
        depth: depth ``(H, W)`` (or ``(1, H, W)``, ``(1, 1, H, W)``), metres.
        K: intrinsics ``(3, 3)`` at the depth's resolution.
        mask: boolean ``(H, W)``; pixels to back-project.

    Returns:
        float64 array ``(N, 3)`` with N = number of True pixels, in row-major pixel order.
    """
    depth_t = _as_depth_image(depth, "depth")
    mask_t = _as_mask(mask, "mask", depth_t.shape)
    K_inv = np.linalg.inv(_as_intrinsics(K))
    depth_np = depth_t.detach().cpu().double().numpy()
    rows, cols = np.nonzero(mask_t.detach().cpu().numpy())
    pixels = np.stack([cols, rows, np.ones_like(cols)], axis=0).astype(np.float64)
    rays = K_inv @ pixels
    return (rays * depth_np[rows, cols]).T


def pointcloud_metrics(
    pred: ArrayLike,
    gt: ArrayLike,
    K: ArrayLike,
    mask: ArrayLike | None = None,
    threshold: float = 0.1,
    chamfer_samples: int | None = CHAMFER_SAMPLES,
) -> dict[str, float]:
    """Chamfer distance, F-Score and IoU between the point clouds of a predicted and a ground-truth depth map.

    With d(x, Y) the distance from x to its nearest neighbour in Y, P the pred points and G the GT points:
    Chamfer = mean_{x in P} d(x, G) + mean_{y in G} d(y, P) (metres);
    precision p = share of P with d(x, G) < threshold, recall r = share of G with d(y, P) < threshold;
    F-Score = 100 * 2pr / (p + r); IoU = 100 * pr / (p + r - pr); both 0 when p = r = 0.

    Args:
        pred: predicted depth ``(H, W)`` (or ``(1, H, W)``, ``(1, 1, H, W)``), metres, positive at ``mask``.
        gt: ground-truth depth of the same size, metres.
        K: intrinsics ``(3, 3)`` at the depth resolution, pixel centres at integer coordinates.
        mask: boolean ``(H, W)`` of the pixels to compare, typically the GT-valid ones; default ``gt > 0`` and
            finite. Both clouds come from the same pixels.
        threshold: distance for F-Score and IoU, metres (0.1 in the protocol).
        chamfer_samples: query points per direction for the Chamfer mean when the clouds are larger (a seeded
            uniform subsample, see the module docstring); ``None``: always exact.

    Returns:
        dict with float values for ``Chamfer`` (m), ``F-Score`` (%) and ``IoU`` (%).
    """
    pred_t = _as_depth_image(pred, "pred")
    gt_t = _as_depth_image(gt, "gt")
    _check_same_shape(pred_t, gt_t, "pred", "gt")
    mask_t = _default_valid(gt_t) if mask is None else _as_mask(mask, "mask", gt_t.shape).to(gt_t.device)
    if not isinstance(threshold, int | float) or not threshold > 0:
        raise ValueError(f"threshold must be a positive number of metres, got {threshold!r}")
    if chamfer_samples is not None and (
        isinstance(chamfer_samples, bool) or not isinstance(chamfer_samples, int) or chamfer_samples < 1
    ):
        raise ValueError(f"chamfer_samples must be a positive int or None, got {chamfer_samples!r}")
    if not bool(mask_t.any()):
        raise ValueError("mask selects no pixel")
    _check_positive_at(gt_t, mask_t, "gt")
    _check_positive_at(pred_t, mask_t, "pred")

    pred_points = backproject_to_points(pred_t, K, mask_t)
    gt_points = backproject_to_points(gt_t, K, mask_t)
    gt_tree, pred_tree = cKDTree(gt_points), cKDTree(pred_points)
    # workers=1: the protocol budget is one core per image, and evaluation may run images in parallel.
    # A missing neighbour within the bound comes back as an infinite distance.
    pred_near, _ = gt_tree.query(pred_points, k=1, distance_upper_bound=threshold, workers=1)
    gt_near, _ = pred_tree.query(gt_points, k=1, distance_upper_bound=threshold, workers=1)
    queries = _chamfer_queries(len(pred_points), chamfer_samples)
    pred_to_gt, _ = gt_tree.query(pred_points[queries], k=1, workers=1)
    gt_to_pred, _ = pred_tree.query(gt_points[queries], k=1, workers=1)

    precision = float(np.mean(pred_near < threshold))
    recall = float(np.mean(gt_near < threshold))
    both = precision * recall
    if precision + recall > 0:
        f_score = 100.0 * 2.0 * both / (precision + recall)
        iou = 100.0 * both / (precision + recall - both)
    else:
        f_score = iou = 0.0
    return {
        "Chamfer": float(pred_to_gt.mean() + gt_to_pred.mean()),
        "F-Score": f_score,
        "IoU": iou,
    }


def _chamfer_queries(count: int, samples: int | None) -> np.ndarray | slice:
    """Indices of the Chamfer query points: all of them, or a seeded uniform subsample of ``samples``."""
    if samples is None or count <= samples:
        return slice(None)
    return np.sort(np.random.default_rng(_CHAMFER_SEED).choice(count, size=samples, replace=False))
