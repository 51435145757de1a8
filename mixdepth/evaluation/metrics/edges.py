"""Edge metrics: the edge entropy (sharpness) measure of the paper (Section 3.4), and edge accuracy / completeness.

Edges are found by ``kornia.filters.canny`` with kornia's defaults (low 0.1, high 0.2, 5x5 Gaussian, sigma 1) on
the **per-image min-max normalised log depth**, ``(log d - min log d) / (max log d - min log d)``, for both the
entropy and accuracy / completeness. kornia's thresholds apply to the unnormalised Sobel magnitude, about
8x the per-pixel slope, so they assume an image spanning roughly [0, 1]; raw log depth (KITTI spans ~4.4 in log)
would give a different, scene-dependent edge set. A constant depth map normalises to all zeros and has no edges.

Behaviour at image borders (kornia 0.9): the blur pads by reflection, the Sobel filter by replication, and
non-maximum suppression treats the outside as flat, so an edge touching the border is detected like any other and
a flat border produces nothing. Of the two pixels of equal magnitude across a vertical (horizontal) step, the
left (upper) one is kept.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F
from kornia.filters import canny
from scipy import ndimage

from mixdepth.evaluation.metrics.image import (
    ArrayLike,
    _as_depth_batch,
    _as_depth_image,
    _as_mask,
    _check_positive_at,
    _check_same_shape,
    _default_valid,
)

__all__ = [
    "depth_edges",
    "local_patch_entropy",
    "edge_entropy_map",
    "edge_entropy",
    "edge_accuracy_completeness",
]


def _fill_invalid_with_nearest(values: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """Give each invalid pixel of ``(H, W)`` values the value of its nearest valid pixel, so that the border of an
    invalid region does not look like an edge."""
    _, (rows, cols) = ndimage.distance_transform_edt(~valid.cpu().numpy(), return_indices=True)
    filled = values.cpu().numpy()[rows, cols]
    return torch.from_numpy(filled).to(values.device)


@torch.no_grad()
def depth_edges(depth: ArrayLike, valid: ArrayLike | None = None) -> torch.Tensor:
    """Canny edges (kornia defaults) of the per-image min-max normalised log depth.

    Args:
        depth: depth ``(B, 1, H, W)`` (also ``(B, H, W)`` or ``(H, W)``), positive wherever ``valid``.
        valid: optional boolean mask of the same shape. Invalid pixels take the log depth of their nearest valid
            pixel before filtering (computed on the CPU with scipy), the min-max range comes from valid pixels
            only, and edges are kept at valid pixels only. Default: every pixel is valid.

    Returns:
        boolean edge map ``(B, 1, H, W)``.
    """
    depth = _as_depth_batch(depth, "depth")
    if valid is None:
        valid = torch.ones_like(depth, dtype=torch.bool)
    else:
        valid = _as_mask(valid, "valid", depth.shape).to(depth.device)
    _check_positive_at(depth, valid, "depth")

    log_depth = torch.where(valid, depth, 1.0).float().log()
    for index in range(depth.shape[0]):
        image_valid = valid[index, 0]
        if bool(image_valid.any()) and not bool(image_valid.all()):
            log_depth[index, 0] = _fill_invalid_with_nearest(log_depth[index, 0], image_valid)
    lowest = torch.where(valid, log_depth, math.inf).amin(dim=(1, 2, 3), keepdim=True)
    highest = torch.where(valid, log_depth, -math.inf).amax(dim=(1, 2, 3), keepdim=True)
    span = highest - lowest
    # a constant (or fully invalid) image has no edges; dividing by 1 keeps it at zero instead of NaN
    span = torch.where(torch.isfinite(span) & (span > 0), span, 1.0)
    lowest = torch.where(torch.isfinite(lowest), lowest, 0.0)
    normalised = (log_depth - lowest) / span
    _, edges = canny(normalised)
    return (edges > 0.5) & valid


@torch.no_grad()
def local_patch_entropy(depth: ArrayLike) -> torch.Tensor:
    """Mean Bernoulli entropy (bits) of the min-max normalised 3x3 depth patch around every pixel.

    For each pixel, the 3x3 patch of depth (replicate padding at the border) is mapped to
    ``p = (d - min) / (max - min)`` (all zeros for a flat patch), and ``S = mean_j H(p_j)`` with
    ``H(p) = -p log2 p - (1 - p) log2 (1 - p)`` and ``0 log 0 = 0``. S lies in [0, 1]; a sharp step gives 0.

    Args:
        depth: depth ``(B, 1, H, W)`` (also ``(B, H, W)`` or ``(H, W)``); any real values (no log is taken).

    Returns:
        entropy map ``(B, 1, H, W)``, float32 (float64 for float64 input).
    """
    depth = _as_depth_batch(depth, "depth")
    work = depth if depth.dtype == torch.float64 else depth.float()
    height, width = work.shape[-2:]
    padded = F.pad(work, (1, 1, 1, 1), mode="replicate")
    patch_max = F.max_pool2d(padded, kernel_size=3, stride=1)
    patch_min = -F.max_pool2d(-padded, kernel_size=3, stride=1)
    total = torch.zeros_like(work)
    # nine shifted views instead of unfold: keeps memory at a few full-size maps for large batches
    for dy in range(3):
        for dx in range(3):
            total += _entropy_bits(padded[..., dy : dy + height, dx : dx + width], patch_min, patch_max)
    return total / 9.0


def _entropy_bits(value: torch.Tensor, lowest: torch.Tensor, highest: torch.Tensor) -> torch.Tensor:
    """Bernoulli entropy (bits) of ``value`` min-max normalised to its patch's ``[lowest, highest]`` (0 for a flat
    patch, ``0 log 0 = 0``)."""
    span = highest - lowest
    flat = span <= 0
    p = torch.where(flat, 0.0, (value - lowest) / torch.where(flat, 1.0, span)).clamp(0.0, 1.0)
    return -(torch.xlogy(p, p) + torch.xlogy(1.0 - p, 1.0 - p)) / math.log(2.0)


@torch.no_grad()
def edge_entropy_map(depth: ArrayLike) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-edge-pixel sharpness scores S_i of the edge entropy measure (for figures and data-set aggregation).

    Args:
        depth: predicted depth ``(B, 1, H, W)`` (also ``(B, H, W)`` or ``(H, W)``), positive everywhere.

    Returns:
        ``(entropy, edges)``: the local patch entropy at edge pixels and 0 elsewhere, ``(B, 1, H, W)``, and the
        boolean edge map ``(B, 1, H, W)``. The measure over any set of images is
        ``entropy.sum() / edges.sum()`` accumulated over them.
    """
    depth = _as_depth_batch(depth, "depth")
    edges = depth_edges(depth)
    return _patch_entropy_at(depth, edges), edges


def _patch_entropy_at(depth: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """:func:`local_patch_entropy` evaluated only where ``mask`` is set (0 elsewhere): edges are a few per cent of
    the pixels, so this is several times faster than the full map and gives the same values."""
    work = depth if depth.dtype == torch.float64 else depth.float()
    height, width = work.shape[-2:]
    padded = F.pad(work, (1, 1, 1, 1), mode="replicate")
    batch_index, channel_index, rows, cols = torch.nonzero(mask, as_tuple=True)
    patch = torch.stack(
        [padded[batch_index, channel_index, rows + dy, cols + dx] for dy in range(3) for dx in range(3)], dim=1
    )  # (N, 9)
    lowest, highest = patch.min(dim=1, keepdim=True).values, patch.max(dim=1, keepdim=True).values
    entropy = _entropy_bits(patch, lowest, highest).sum(dim=1) / 9.0
    out = torch.zeros_like(work)
    out[batch_index, channel_index, rows, cols] = entropy
    return out


@torch.no_grad()
def edge_entropy(depth: ArrayLike) -> float:
    """Edge entropy (sharpness) measure of the paper, Section 3.4: lower means sharper depth discontinuities.

    Canny (kornia defaults) on the per-image min-max normalised log depth gives the edge set E; the measure is the
    mean over all edge pixels of the batch (not the mean of per-image means) of :func:`local_patch_entropy`.

    Args:
        depth: predicted depth ``(B, 1, H, W)`` or ``(H, W)`` (also ``(B, H, W)``), positive everywhere.

    Returns:
        the measure in [0, 1]; 0.0 when no edge is found (e.g. a constant depth map).
    """
    entropy, edges = edge_entropy_map(depth)
    count = int(edges.sum())
    if count == 0:
        return 0.0
    return float(entropy.double().sum() / count)


@torch.no_grad()
def edge_accuracy_completeness(
    pred: ArrayLike,
    gt: ArrayLike,
    valid: ArrayLike | None = None,
    max_distance: float = 10.0,
) -> dict[str, float]:
    """Depth-boundary accuracy and completeness in pixels (VKITTIv2 protocol), lower is better.

    Edges of prediction and ground truth: :func:`depth_edges` (Canny on min-max normalised log depth), kept at
    valid pixels only. With D_gt the Euclidean distance transform to the GT edges and D_pred that to the predicted
    edges: EdgeAcc = mean of D_gt at predicted edges where D_gt < max_distance; EdgeComp = mean of D_pred at GT
    edges (not truncated). Either is ``max_distance`` when there is nothing to average (no GT edges, no predicted
    edges, or no predicted edge near a GT edge).

    Args:
        pred: predicted depth ``(H, W)`` (or ``(1, H, W)``, ``(1, 1, H, W)``), positive at valid pixels.
        gt: ground-truth depth of the same size.
        valid: boolean mask of the same size; default ``gt > 0`` and finite.
        max_distance: truncation distance for accuracy and value when nothing is found, pixels.

    Returns:
        dict with float values for ``EdgeAcc`` and ``EdgeComp`` (pixels).
    """
    pred_t = _as_depth_image(pred, "pred")
    gt_t = _as_depth_image(gt, "gt")
    _check_same_shape(pred_t, gt_t, "pred", "gt")
    valid_t = _default_valid(gt_t) if valid is None else _as_mask(valid, "valid", gt_t.shape).to(gt_t.device)
    if not max_distance > 0:
        raise ValueError(f"max_distance must be positive, got {max_distance!r}")
    _check_positive_at(gt_t, valid_t, "gt")
    _check_positive_at(pred_t, valid_t, "pred")

    gt_edges = depth_edges(gt_t, valid_t)[0, 0].cpu().numpy()
    pred_edges = depth_edges(pred_t, valid_t)[0, 0].cpu().numpy()
    if not gt_edges.any() or not pred_edges.any():
        return {"EdgeAcc": float(max_distance), "EdgeComp": float(max_distance)}

    # distance_transform_edt measures the distance to the nearest zero, so edges must be the zeros
    distance_to_gt = ndimage.distance_transform_edt(~gt_edges)
    distance_to_pred = ndimage.distance_transform_edt(~pred_edges)
    near = distance_to_gt[pred_edges]
    near = near[near < max_distance]
    accuracy = float(near.mean()) if near.size else float(max_distance)
    completeness = float(np.mean(distance_to_pred[gt_edges]))
    return {"EdgeAcc": accuracy, "EdgeComp": completeness}
