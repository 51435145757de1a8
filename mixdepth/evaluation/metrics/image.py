"""Per-pixel depth metrics (MAE, RMSE, AbsRel, LogSI; Monodepth2's SqRel, RMSElog, Delta1-3), median scaling,
and the input checks shared by the metrics package.

Every metric is computed per image over its valid pixels; averaging over a data set is left to the caller (the
evaluation protocol takes the mean of the per-image values).
"""

from __future__ import annotations

import numpy as np
import torch

ArrayLike = torch.Tensor | np.ndarray

__all__ = ["image_metrics", "image_metrics_batch", "median_scale", "median_scale_factor"]


# ---------------------------------------------------------------------------------------------------------------
# input checks shared by the metric modules


def _as_tensor(x: ArrayLike, name: str) -> torch.Tensor:
    """Return ``x`` as a tensor; numpy arrays are wrapped without copying where possible."""
    if isinstance(x, np.ndarray):
        # from_numpy rejects non-native byte order and negative strides, which ascontiguousarray repairs
        x = torch.from_numpy(np.ascontiguousarray(x, dtype=x.dtype.newbyteorder("=")))
    if not isinstance(x, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor or numpy.ndarray, got {type(x).__name__}")
    return x


def _check_floating(x: torch.Tensor, name: str) -> None:
    if not x.is_floating_point():
        raise TypeError(f"{name} must have a floating dtype (depth in metres), got {x.dtype}")


def _as_depth_image(x: ArrayLike, name: str) -> torch.Tensor:
    """One depth map as ``(H, W)``; accepts ``(H, W)``, ``(1, H, W)`` or ``(1, 1, H, W)``."""
    x = _as_tensor(x, name)
    _check_floating(x, name)
    if x.ndim == 2:
        return x
    if x.ndim in (3, 4) and all(s == 1 for s in x.shape[:-2]):
        return x.reshape(x.shape[-2:])
    raise ValueError(f"{name} must be one depth map of shape (H, W), (1, H, W) or (1, 1, H, W), got {tuple(x.shape)}")


def _as_depth_batch(x: ArrayLike, name: str) -> torch.Tensor:
    """Depth maps as ``(B, 1, H, W)``; accepts ``(H, W)``, ``(B, H, W)`` or ``(B, 1, H, W)``."""
    x = _as_tensor(x, name)
    _check_floating(x, name)
    if x.ndim == 2:
        return x[None, None]
    if x.ndim == 3:
        return x[:, None]
    if x.ndim == 4 and x.shape[1] == 1:
        return x
    raise ValueError(f"{name} must have shape (H, W), (B, H, W) or (B, 1, H, W), got {tuple(x.shape)}")


def _as_mask(mask: ArrayLike, name: str, shape: torch.Size) -> torch.Tensor:
    """A boolean mask reshaped to ``shape``, which must hold the same number of pixels in the same layout."""
    mask = _as_tensor(mask, name)
    if mask.dtype != torch.bool:
        raise TypeError(f"{name} must be a boolean mask, got dtype {mask.dtype}")
    squeezed = [s for s in mask.shape if s != 1]
    if squeezed != [s for s in shape if s != 1]:
        raise ValueError(f"{name} has shape {tuple(mask.shape)}, which does not match the depth shape {tuple(shape)}")
    return mask.reshape(shape)


def _check_same_shape(a: torch.Tensor, b: torch.Tensor, name_a: str, name_b: str) -> None:
    if a.shape != b.shape:
        raise ValueError(f"{name_a} {tuple(a.shape)} and {name_b} {tuple(b.shape)} must have the same shape")


def _default_valid(gt: torch.Tensor) -> torch.Tensor:
    """Ground truth stores invalid pixels as 0 (KITTI, VKITTI) and sometimes as NaN or inf."""
    return torch.isfinite(gt) & (gt > 0)


def _check_positive_at(x: torch.Tensor, valid: torch.Tensor, name: str) -> None:
    values = x[valid]
    if not bool(torch.isfinite(values).all()) or not bool((values > 0).all()):
        bad = values[~(torch.isfinite(values) & (values > 0))][0].item()
        raise ValueError(f"{name} must be finite and positive at every valid pixel, found {bad}")


# ---------------------------------------------------------------------------------------------------------------
# metrics


# Monodepth2's accuracy thresholds are powers of 1.25.
ACCURACY_BASE = 1.25


def image_metrics_batch(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike | None = None) -> dict[str, torch.Tensor]:
    """Per-image image metrics of a batch of depth maps: the paper's and Monodepth2's sets.

    With ``e = 100 * (log pred - log gt)`` over the valid pixels of one image:
    MAE = mean |pred - gt| (metres), RMSE = sqrt(mean (pred - gt)^2) (metres), AbsRel = 100 * mean |pred - gt| / gt
    (percent) and LogSI = sqrt(mean e^2 - (mean e)^2). Monodepth2's remaining ones (its ``compute_errors``, in its
    units): SqRel = mean (pred - gt)^2 / gt (metres), RMSElog = sqrt(mean (log gt - log pred)^2) and the accuracies
    Delta1, Delta2, Delta3 = the fraction (0-1) of pixels with max(pred / gt, gt / pred) < 1.25, 1.25^2, 1.25^3.
    No median scaling is applied (see :func:`median_scale`).

    Args:
        pred: predicted depth ``(B, 1, H, W)`` (also ``(B, H, W)`` or ``(H, W)``), metres.
        gt: ground-truth depth of the same shape, metres.
        valid: boolean mask of the same shape; default ``gt > 0`` and finite. ``pred`` must be positive and ``gt``
            positive at every valid pixel, and every image needs at least one valid pixel.

    Returns:
        dict with keys ``MAE``, ``RMSE``, ``AbsRel``, ``LogSI``, ``SqRel``, ``RMSElog``, ``Delta1``, ``Delta2``,
        ``Delta3``, each a float64 tensor of shape ``(B,)``.
    """
    pred = _as_depth_batch(pred, "pred")
    gt = _as_depth_batch(gt, "gt")
    _check_same_shape(pred, gt, "pred", "gt")
    if pred.device != gt.device:
        raise ValueError(f"pred is on {pred.device} and gt on {gt.device}; they must share a device")
    valid = _default_valid(gt) if valid is None else _as_mask(valid, "valid", gt.shape).to(gt.device)
    _check_positive_at(gt, valid, "gt")
    _check_positive_at(pred, valid, "pred")
    counts = valid.sum(dim=(1, 2, 3))
    if bool((counts == 0).any()):
        empty = int(torch.nonzero(counts == 0)[0, 0])
        raise ValueError(f"valid has no valid pixel in image {empty} of the batch")

    # float64 sums: a full-resolution image has ~10^5 terms, and LogSI subtracts two close numbers
    pred64 = torch.where(valid, pred.double(), 1.0)
    gt64 = torch.where(valid, gt.double(), 1.0)
    weight = valid.double()
    n = counts.double()

    def masked_mean(values: torch.Tensor) -> torch.Tensor:
        return (values * weight).sum(dim=(1, 2, 3)) / n

    abs_err = (pred64 - gt64).abs()
    log_err = 100.0 * (pred64.log() - gt64.log())
    log_var = masked_mean(log_err**2) - masked_mean(log_err) ** 2
    ratio = torch.maximum(pred64 / gt64, gt64 / pred64)
    metrics = {
        "MAE": masked_mean(abs_err),
        "RMSE": masked_mean(abs_err**2).sqrt(),
        "AbsRel": 100.0 * masked_mean(abs_err / gt64),
        "LogSI": log_var.clamp_min(0.0).sqrt(),
        "SqRel": masked_mean(abs_err**2 / gt64),
        "RMSElog": masked_mean((log_err / 100.0) ** 2).sqrt(),
    }
    for power in (1, 2, 3):
        metrics[f"Delta{power}"] = masked_mean((ratio < ACCURACY_BASE**power).double())
    return metrics


def image_metrics(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike | None = None) -> dict[str, float]:
    """The image metrics of one depth map; see :func:`image_metrics_batch` for the keys and definitions.

    Args:
        pred: predicted depth ``(H, W)``, ``(1, H, W)`` or ``(1, 1, H, W)``, metres.
        gt: ground-truth depth of the same size, metres.
        valid: boolean mask of the same size; default ``gt > 0`` and finite.

    Returns:
        dict with float values for ``MAE`` (m), ``RMSE`` (m), ``AbsRel`` (%), ``LogSI``, ``SqRel`` (m),
        ``RMSElog``, ``Delta1``, ``Delta2``, ``Delta3`` (fractions).
    """
    pred = _as_depth_image(pred, "pred")
    gt = _as_depth_image(gt, "gt")
    _check_same_shape(pred, gt, "pred", "gt")
    if valid is not None:
        valid = _as_mask(valid, "valid", gt.shape)
    batch = image_metrics_batch(pred, gt, valid)
    return {key: float(value[0]) for key, value in batch.items()}


def median_scale_factor(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike | None = None) -> torch.Tensor:
    """Per-image monocular scale ``median(gt[valid]) / median(pred[valid])`` (numpy's median: the mean of the two
    middle values for an even count).

    Args:
        pred: predicted depth ``(H, W)``, ``(B, H, W)`` or ``(B, 1, H, W)``.
        gt: ground-truth depth of the same shape.
        valid: boolean mask of the same shape; default ``gt > 0`` and finite.

    Returns:
        ``(B, 1, 1, 1)`` float64 scales (``B = 1`` for a single image).
    """
    pred_b = _as_depth_batch(_as_tensor(pred, "pred"), "pred")
    gt_b = _as_depth_batch(gt, "gt")
    _check_same_shape(pred_b, gt_b, "pred", "gt")
    valid_b = _default_valid(gt_b) if valid is None else _as_mask(valid, "valid", gt_b.shape)
    valid_b = valid_b.to(gt_b.device)
    _check_positive_at(gt_b, valid_b, "gt")
    _check_positive_at(pred_b, valid_b, "pred")
    scales = []
    for index in range(pred_b.shape[0]):
        mask = valid_b[index]
        if not bool(mask.any()):
            raise ValueError(f"valid has no valid pixel in image {index} of the batch")
        gt_median = gt_b[index][mask].double().quantile(0.5)
        pred_median = pred_b[index][mask].double().quantile(0.5)
        scales.append(gt_median / pred_median)
    return torch.stack(scales).reshape(-1, 1, 1, 1)


def median_scale(pred: ArrayLike, gt: ArrayLike, valid: ArrayLike | None = None) -> torch.Tensor:
    """Per-image median scaling of monocular predictions: ``pred * median(gt[valid]) / median(pred[valid])``
    (see :func:`median_scale_factor`).

    Args:
        pred: predicted depth ``(H, W)``, ``(B, H, W)`` or ``(B, 1, H, W)``.
        gt: ground-truth depth of the same shape.
        valid: boolean mask of the same shape; default ``gt > 0`` and finite.

    Returns:
        the scaled prediction, with the shape and dtype of ``pred``.
    """
    pred_t = _as_tensor(pred, "pred")
    scale = median_scale_factor(pred_t, gt, valid).to(pred_t.device, pred_t.dtype)
    return (_as_depth_batch(pred_t, "pred") * scale).reshape(pred_t.shape)
