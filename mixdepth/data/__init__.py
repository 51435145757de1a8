"""Datasets, augmentations and the Lightning data module."""

from mixdepth.data.augment import (
    ColorJitterParams,
    color_jitter,
    hflip_intrinsics,
    hflip_sample,
    mirror_transform,
    sample_color_jitter_params,
)
from mixdepth.data.datamodule import DepthDataModule
from mixdepth.data.synthetic import SyntheticDataset

__all__ = [
    "ColorJitterParams",
    "DepthDataModule",
    "SyntheticDataset",
    "color_jitter",
    "hflip_intrinsics",
    "hflip_sample",
    "mirror_transform",
    "sample_color_jitter_params",
]
