"""The evaluation protocol: resize to ground truth, select the component, scale, measure, aggregate.

Per image: the network predicts at its input size; mixture parameters are upsampled to the ground-truth resolution
*before* the component is selected; depths are clamped to the dataset's range; monocular models are median-scaled
per image, stereo-trained ones are taken as metric. Image and point-cloud metrics use the valid ground-truth pixels;
edge accuracy/completeness and FlyingPoints need dense ground truth and are computed only when ``dense_gt``; so
are, for mixture models, the diagnostics ComponentSplit and OracleFlyingPoints
(:mod:`mixdepth.evaluation.metrics.mixture_edges`), with both components scaled like the selected depth.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch

from mixdepth.core.geometry import scale_intrinsics
from mixdepth.evaluation.metrics import (
    edge_accuracy_completeness,
    edge_entropy_map,
    flying_points_counts,
    image_metrics,
    median_scale_factor,
    pointcloud_metrics,
)
from mixdepth.evaluation.metrics.mixture_edges import component_edge_counts

__all__ = [
    "METRIC_KEYS",
    "MIXTURE_DIAGNOSTIC_KEYS",
    "scale_intrinsics",
    "protocol_depth",
    "mixture_stability",
    "evaluate",
    "evaluate_with_data_config",
    "constant_prediction_summary",
    "write_results",
]

METRIC_KEYS = (
    "MAE",
    "RMSE",
    "AbsRel",
    "LogSI",
    "Chamfer",
    "F-Score",
    "IoU",
    "EdgeEntropy",
    "EdgeAcc",
    "EdgeComp",
    "FlyingPoints",
    # Monodepth2's set besides AbsRel and RMSE (mixdepth.evaluation.metrics.image_metrics_batch)
    "SqRel",
    "RMSElog",
    "Delta1",
    "Delta2",
    "Delta3",
)
# Mixture models with dense ground truth only (percentages of the GT discontinuity pixels, pooled over the set).
MIXTURE_DIAGNOSTIC_KEYS = ("ComponentSplit", "OracleFlyingPoints")


def protocol_depth(
    pred: torch.Tensor,
    gt: torch.Tensor,
    min_depth: float,
    max_depth: float,
    median_scaling: bool,
    components: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor] | tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Prediction as the protocol scores it: clamped to the range, median-scaled per image when monocular.

    Args:
        pred, gt: depth ``(H, W)`` or ``(B, 1, H, W)`` at the same resolution.
        components: optional ``(2, H, W)`` depths of the mixture components of a single image, given the scale and
            clamping of ``pred``.

    Returns:
        the scored prediction (same shape), the bool mask of ground truth inside ``(min_depth, max_depth)`` and,
        when ``components`` is given, the scored components.
    """
    valid = torch.isfinite(gt) & (gt > min_depth) & (gt < max_depth)
    pred = pred.clamp(min_depth, max_depth)
    scale = median_scale_factor(pred, gt, valid).to(pred.dtype) if median_scaling else None

    def scored(depth: torch.Tensor) -> torch.Tensor:
        if scale is None:
            return depth
        return (depth * scale.reshape((-1,) + (1,) * (depth.ndim - 1))).clamp(min_depth, max_depth)

    if components is None:
        return scored(pred), valid
    if scale is not None and scale.numel() != 1:
        raise ValueError(f"components are scored for a single image, got a batch of {scale.numel()}")
    return scored(pred), valid, scored(components.clamp(min_depth, max_depth))


@torch.no_grad()
def mixture_stability(
    pred: Mapping[str, torch.Tensor],
    gt: torch.Tensor,
    min_depth: float,
    max_depth: float,
    median_scaling: bool,
    dense_gt: bool,
) -> dict[str, torch.Tensor]:
    """Stability diagnostics of a mixture, per image ``(B,)``: AbsRel of each component alone and of the per-pixel
    oracle (the component nearer the ground truth), the share of pixels where alpha selects the oracle's component
    (``OracleAgreement``), and with ``dense_gt`` ComponentSplit; the validation curves of ``DepthSystem``.

    A diverging mixture shows here first: one component drifting (its AbsRel alone grows), or alpha falling behind
    the components (agreement drops while the oracle stays good).

    Args:
        pred: ``depth`` ``(B, 1, H, W)``, ``mu`` ``(B, 2, H, W)`` disparities and ``second`` ``(B, 1, H, W)`` bool
            (component 2 selected), at the ground truth's resolution.
        gt: ``(B, 1, H, W)`` ground-truth depth.
        min_depth, max_depth, median_scaling: as in :func:`protocol_depth`.
        dense_gt: also ComponentSplit (needs dense ground truth).
    """
    rows: dict[str, list[torch.Tensor]] = {}
    for i in range(gt.shape[0]):
        _, valid, components = protocol_depth(
            pred["depth"][i, 0], gt[i, 0], min_depth, max_depth, median_scaling, components=1.0 / pred["mu"][i]
        )
        truth = gt[i, 0][valid]
        errors = (components[:, valid] - truth).abs() / truth
        first_nearer = errors[0] <= errors[1]
        chosen_first = ~pred["second"][i, 0][valid]
        values = {
            "AbsRel_component1": errors[0].mean(),
            "AbsRel_component2": errors[1].mean(),
            "AbsRel_oracle": torch.minimum(errors[0], errors[1]).mean(),
            "OracleAgreement": (first_nearer == chosen_first).float().mean(),
        }
        if dense_gt:
            counts = component_edge_counts(components, gt[i, 0], valid)
            values["ComponentSplit"] = torch.tensor(counts["split"] / max(counts["discontinuities"], 1))
        for key, value in values.items():
            rows.setdefault(key, []).append(value.float())
    return {key: torch.stack(values) for key, values in rows.items()}


@torch.no_grad()
def evaluate(
    system: Any,
    batches: Iterable[dict[str, Any]],
    min_depth: float = 1e-3,
    max_depth: float = 80.0,
    median_scaling: bool = True,
    dense_gt: bool = False,
    pointcloud: bool = True,
    device: torch.device | str = "cpu",
    progress: bool = True,
    total: int | None = None,
) -> tuple[dict[str, float], list[dict[str, float]]]:
    """Evaluate ``system`` (a :class:`~mixdepth.system.DepthSystem`) on batches carrying ``depth_gt``.

    Returns:
        the mean over images of every metric (``EdgeEntropy`` pooled over all edge pixels of the set, as in the
        paper) and the per-image rows.
    """
    system.eval().to(device)
    rows: list[dict[str, float]] = []
    entropy_sum, edge_count = 0.0, 0
    flying, discontinuities = 0, 0
    component_counts = {"discontinuities": 0, "split": 0, "oracle_flying": 0}
    seen, duplicates, evaluated = 0, 0, set()
    for batch in batches:
        if "depth_gt" not in batch:
            raise KeyError("evaluation batches need 'depth_gt'; this split has no ground truth")
        gt_all = batch["depth_gt"].to(device)
        image = batch["inputs"]["0"].to(device)
        prediction = system.predict_depth(image, size=tuple(gt_all.shape[-2:]))
        pred_all = prediction["depth"]
        mixture = dense_gt and "mu" in prediction
        K_all = scale_intrinsics(batch["K"].to(device).double(), tuple(image.shape[-2:]), tuple(gt_all.shape[-2:]))
        for i in range(gt_all.shape[0]):
            if int(batch["index"][i]) in evaluated:
                # A dataset with skip_unreadable=true served another image in place of an unreadable one: count
                # it once, so the unreadable image is left out instead of a readable one counting twice.
                duplicates += 1
                continue
            evaluated.add(int(batch["index"][i]))
            gt = gt_all[i, 0]
            valid = torch.isfinite(gt) & (gt > min_depth) & (gt < max_depth)
            if not bool(valid.any()):
                raise ValueError(f"image {seen} (dataset index {int(batch['index'][i])}) has no valid ground truth")
            if mixture:
                components = 1.0 / prediction["mu"][i].clamp(min=1e-12)
                pred, valid, components = protocol_depth(
                    pred_all[i, 0], gt, min_depth, max_depth, median_scaling, components
                )
                for key, count in component_edge_counts(components, gt, valid).items():
                    component_counts[key] += count
            else:
                pred, valid = protocol_depth(pred_all[i, 0], gt, min_depth, max_depth, median_scaling)
            row = {"index": int(batch["index"][i])}
            row.update(image_metrics(pred, gt, valid))
            if pointcloud:
                row.update(pointcloud_metrics(pred, gt, K_all[i].float(), valid))
            entropy, edges = edge_entropy_map(pred[None, None])
            n_edges = int(edges.sum())
            row["EdgeEntropy"] = float(entropy.sum() / n_edges) if n_edges else 0.0
            entropy_sum, edge_count = entropy_sum + float(entropy.sum()), edge_count + n_edges
            if dense_gt:
                row.update(edge_accuracy_completeness(pred, gt, valid))
                n_fly, n_disc = flying_points_counts(pred, gt, valid)
                row["FlyingPoints"] = 100.0 * n_fly / n_disc if n_disc else 0.0
                flying, discontinuities = flying + n_fly, discontinuities + n_disc
            rows.append(row)
            seen += 1
        if progress:
            suffix = f"/{total}" if total else ""
            print(f"\revaluated {seen}{suffix} images", end="", flush=True)
    if progress:
        print()
    if not rows:
        raise ValueError("the evaluation split is empty")
    summary = {key: sum(r[key] for r in rows) / len(rows) for key in METRIC_KEYS if key in rows[0]}
    summary["EdgeEntropy"] = entropy_sum / edge_count if edge_count else 0.0
    if dense_gt:
        summary["FlyingPoints"] = 100.0 * flying / discontinuities if discontinuities else 0.0
    if component_counts["discontinuities"]:
        pooled = component_counts["discontinuities"]
        summary["ComponentSplit"] = 100.0 * component_counts["split"] / pooled
        summary["OracleFlyingPoints"] = 100.0 * component_counts["oracle_flying"] / pooled
    summary["num_images"] = len(rows)
    if duplicates:
        summary["num_skipped"] = duplicates
        print(f"evaluation: {duplicates} unreadable image(s) skipped; metrics cover the {len(rows)} readable ones")
    return summary, rows


def evaluate_with_data_config(
    system: Any, loader: torch.utils.data.DataLoader, data: Mapping[str, Any], median_scaling: bool, **kwargs: Any
) -> tuple[dict[str, float], list[dict[str, float]]]:
    """:func:`evaluate` over ``loader`` with the depth range and dense-GT flag of the data config ``data``
    (``eval_min_depth``, ``eval_max_depth``, ``dense_gt``); ``kwargs`` go to :func:`evaluate`."""
    return evaluate(
        system,
        loader,
        min_depth=data["eval_min_depth"],
        max_depth=data["eval_max_depth"],
        median_scaling=median_scaling,
        dense_gt=data.get("dense_gt", False),
        total=len(loader.dataset),
        **kwargs,
    )


class _ConstantDepth(torch.nn.Module):
    """A model without a view of the scene: 1 m everywhere (after median scaling, any constant)."""

    def predict_depth(self, image: torch.Tensor, size: tuple[int, int]) -> dict[str, torch.Tensor]:
        return {"depth": image.new_ones(image.shape[0], 1, *size)}


def constant_prediction_summary(
    batches: Iterable[dict[str, Any]], min_depth: float = 1e-3, max_depth: float = 80.0
) -> dict[str, float]:
    """The image metrics of a constant depth, median-scaled per image: :func:`evaluate` of a model that predicts the
    same depth everywhere, without point clouds.

    The level a model reaches that has learned nothing about the layout of a scene: after median scaling every
    constant scores the same (each image's ground-truth median). Monocular and stereo runs are compared with it
    alike.

    Args:
        batches: dicts with ``inputs["0"]`` ``(B, 3, h, w)``, ``K``, ``depth_gt`` ``(B, 1, H, W)`` and ``index``
            ``(B,)``, as :func:`evaluate` takes them.

    Returns:
        every key of :func:`~mixdepth.evaluation.metrics.image_metrics`, ``EdgeEntropy`` (0: a constant has no
        edges) and ``num_images``.
    """
    summary, _ = evaluate(_ConstantDepth(), batches, min_depth, max_depth, median_scaling=True, pointcloud=False,
                          progress=False)  # fmt: skip
    return summary


def write_results(
    output_dir: str | Path, summary: dict[str, float], rows: list[dict[str, float]], config: dict | None = None
) -> dict[str, Path]:
    """Write ``metrics.json``, ``per_image.csv`` and (if given) ``eval_config.json`` under ``output_dir``."""
    output_dir = Path(output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    for key, value in summary.items():
        if isinstance(value, float) and not math.isfinite(value):
            raise FloatingPointError(f"metric {key} is not finite ({value}); refusing to write metrics.json")
    paths = {"metrics": output_dir / "metrics.json", "per_image": output_dir / "per_image.csv"}
    paths["metrics"].write_text(json.dumps(summary, indent=2))
    with paths["per_image"].open("w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    if config is not None:
        paths["config"] = output_dir / "eval_config.json"
        paths["config"].write_text(json.dumps(config, indent=2, default=str))
    return paths
