"""Evaluation metrics: image (MAE, RMSE, AbsRel, LogSI and Monodepth2's SqRel, RMSElog, Delta1-3), point cloud
(Chamfer, F-Score, IoU), edge entropy, edge accuracy / completeness, FlyingPoints and the mixture-edge diagnostics.
Plain functions on tensors (numpy arrays are accepted too)."""

from mixdepth.evaluation.metrics.edges import (
    depth_edges,
    edge_accuracy_completeness,
    edge_entropy,
    edge_entropy_map,
    local_patch_entropy,
)
from mixdepth.evaluation.metrics.flying_points import depth_discontinuities, flying_points, flying_points_counts
from mixdepth.evaluation.metrics.image import image_metrics, image_metrics_batch, median_scale, median_scale_factor
from mixdepth.evaluation.metrics.mixture_edges import component_edge_counts
from mixdepth.evaluation.metrics.pointcloud import backproject_to_points, pointcloud_metrics

__all__ = [
    "backproject_to_points",
    "component_edge_counts",
    "depth_discontinuities",
    "depth_edges",
    "edge_accuracy_completeness",
    "edge_entropy",
    "edge_entropy_map",
    "flying_points",
    "flying_points_counts",
    "image_metrics",
    "image_metrics_batch",
    "local_patch_entropy",
    "median_scale",
    "median_scale_factor",
    "pointcloud_metrics",
]
