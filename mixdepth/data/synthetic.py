"""Built-in synthetic dataset: procedurally rendered street-like scenes with exact ground truth.

Each sample is a pure function of ``(seed, split, index)``: a numpy Generator seeded with
``[seed, SPLIT_OFFSETS[split] + index]`` (train 0, val 10^6, test 2*10^6, so the splits use disjoint seed ranges)
draws the scene and the camera motion (:mod:`mixdepth.data.synthetic_scene`), and a vectorised ray caster renders it
(:mod:`mixdepth.data.synthetic_render`). Nothing is downloaded.

A sample holds the target frame "0", the previous/next frames "-1"/"1" (camera driving forward 0.5-1.0 m per frame
with a 0.5-2 degree yaw per frame, plus tiny pitch/roll/height noise) and the right stereo frame "s" (0.54 m along
the camera x axis), KITTI-like intrinsics scaled to the resolution, the target's ground-truth z-depth (pixel-centre
ray, never a blend; always valid, about 3-75 m) and ground-truth ``T_src_from_tgt`` for every source. Images are
anti-aliased by ``supersample x supersample`` rays per pixel and quantised to 8 bits like a real camera.

Rendering cost (one core shared with other jobs, numpy, supersample=2, per frame): about 30 ms at 96x320 and 130 ms
at 192x640 (supersample=3: 70 ms and 350 ms; supersample=1: 8 ms and 27 ms). Rendered samples are cached in memory
(``cache=True``, about 0.5 MB per sample at 96x320 with four frames), so only the first epoch pays; with
``num_workers > 0`` each worker keeps its own cache, so use ``persistent_workers=True``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from mixdepth.data.augment import augment_training_sample
from mixdepth.data.synthetic_layout import STREET, SceneLayout, scene_layout
from mixdepth.data.synthetic_render import render_view
from mixdepth.data.synthetic_scene import (
    MAX_SAMPLES_PER_SPLIT,
    SPLIT_OFFSETS,
    YAW_RATE_DEG,
    SyntheticScene,
    generate_scene,
    kitti_intrinsics,
    scene_rng,
)

FRAME_IDS = ("0", "-1", "1", "s")
MAX_DEPTH = 80.0


def _check_frame_ids(frame_ids: Sequence[str]) -> tuple[str, ...]:
    if isinstance(frame_ids, str) or not isinstance(frame_ids, Sequence):
        raise TypeError(f"frame_ids must be a list of strings such as ['-1', '1', 's'], got {frame_ids!r}")
    unknown = [fid for fid in frame_ids if fid not in FRAME_IDS]
    if unknown:
        raise ValueError(f"frame_ids must be among {list(FRAME_IDS)}, got unknown {unknown}")
    ordered = ["0"] + [fid for fid in frame_ids if fid != "0"]
    return tuple(dict.fromkeys(ordered))


class SyntheticDataset(Dataset):
    """Deterministic synthetic street scenes with exact depth and pose ground truth.

    Args:
        split: "train", "val" or "test" (disjoint seed ranges).
        num_samples: number of samples, 1 to 10^6.
        height, width: image size, multiples of 32.
        frame_ids: frames to provide besides the target "0", among "-1", "1", "s".
        seed: dataset seed; the same arguments give bitwise identical samples.
        augment: random horizontal flip (whole sample) and colour jitter (network inputs only), each with
            probability 0.5, drawn from torch's global generator (so DataLoader worker seeding applies).
        supersample: sub-pixel rays per pixel along each axis (anti-aliasing); 1 disables it.
        cache: keep rendered samples in memory.
        stereo_baseline: distance of the right camera in metres (``None``: the KITTI-like 0.54 m).
        yaw_rate_deg: range of the camera's heading change per frame, degrees (random sign).
        layout: the geometry's ranges (:data:`~mixdepth.data.synthetic_layout.STREET` by default), or a mapping of
            :class:`~mixdepth.data.synthetic_layout.SceneLayout` fields that differ from the street's (``data.layout``
            in the config, e.g. ``{object_z: [10, 40]}``); ``None`` is the street.

    A sample is a dict (see the project's data sample format):
        "frames": {fid: (3, H, W) float32 in [0, 1]} for "0" and ``frame_ids``,
        "inputs": same keys; colour-jittered when augmenting, otherwise the same tensors as "frames",
        "K": (3, 3) float32, "depth_gt": (1, H, W) float32 metres (always valid),
        "T_stereo": (4, 4) float32 when "s" is requested, "poses_gt": {"-1"/"1": (4, 4)} when requested,
        "index": int. All transforms are ``T_src_from_tgt``: X_src = T @ X_tgt.
    """

    def __init__(
        self,
        split: str,
        num_samples: int,
        height: int,
        width: int,
        frame_ids: Sequence[str],
        seed: int = 0,
        augment: bool = False,
        supersample: int = 2,
        cache: bool = True,
        stereo_baseline: float | None = None,
        yaw_rate_deg: tuple[float, float] | list[float] = YAW_RATE_DEG,
        layout: SceneLayout | Mapping[str, Any] | None = STREET,
    ):
        if split not in SPLIT_OFFSETS:
            raise ValueError(f"split must be one of {sorted(SPLIT_OFFSETS)}, got {split!r}")
        if not isinstance(num_samples, int) or not 0 < num_samples <= MAX_SAMPLES_PER_SPLIT:
            raise ValueError(f"num_samples must be an int in [1, {MAX_SAMPLES_PER_SPLIT}], got {num_samples!r}")
        for name, value in (("height", height), ("width", width)):
            if not isinstance(value, int) or value <= 0 or value % 32 != 0:
                raise ValueError(f"{name} must be a positive multiple of 32, got {value!r}")
        if not isinstance(seed, int) or seed < 0:
            raise ValueError(f"seed must be a non-negative int, got {seed!r}")
        if not isinstance(supersample, int) or supersample < 1:
            raise ValueError(f"supersample must be a positive int, got {supersample!r}")
        self.split = split
        self.num_samples = num_samples
        self.height = height
        self.width = width
        self.frame_ids = _check_frame_ids(frame_ids)
        self.seed = seed
        self.augment = augment
        self.supersample = supersample
        self.cache = cache
        if stereo_baseline is not None and not stereo_baseline > 0:
            raise ValueError(f"stereo_baseline must be positive metres, got {stereo_baseline!r}")
        self.stereo_baseline = stereo_baseline
        yaw = tuple(float(v) for v in yaw_rate_deg)
        if len(yaw) != 2 or not 0 <= yaw[0] <= yaw[1]:
            raise ValueError(f"yaw_rate_deg must be [low, high] degrees with 0 <= low <= high, got {yaw_rate_deg!r}")
        self.yaw_rate_deg = yaw
        self.layout = scene_layout(layout)
        self._K = kitti_intrinsics(height, width)
        self.K = torch.from_numpy(self._K.astype(np.float32))
        self._cache: dict[int, dict] = {}

    def __len__(self) -> int:
        return self.num_samples

    def _check_index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise TypeError(f"index must be an int, got {type(index).__name__}")
        if not 0 <= index < self.num_samples:
            raise IndexError(f"index must be in [0, {self.num_samples}), got {index}")
        return int(index)

    def scene(self, index: int) -> SyntheticScene:
        """The scene (geometry, materials, camera poses) of sample ``index``."""
        index = self._check_index(index)
        scene = generate_scene(scene_rng(self.seed, self.split, index), self.yaw_rate_deg, self.layout)
        if self.stereo_baseline is not None:
            right = np.eye(4)
            right[0, 3] = self.stereo_baseline
            scene.cam_to_world["s"] = right
        return scene

    def _render(self, index: int) -> dict:
        scene = self.scene(index)
        images = {}
        depth = None
        for fid in self.frame_ids:
            view = render_view(
                scene,
                self._K,
                scene.cam_to_world[fid],
                self.height,
                self.width,
                self.supersample,
                with_depth=fid == "0",
            )
            # 8-bit quantisation like a real camera; it also makes the cache four times smaller.
            images[fid] = np.round(view.image * 255.0).astype(np.uint8).transpose(2, 0, 1)
            if fid == "0":
                depth = np.minimum(view.depth, MAX_DEPTH)[None]
        poses = {fid: scene.T_src_from_tgt(fid).astype(np.float32) for fid in self.frame_ids if fid != "0"}
        return {"images": images, "depth": depth, "poses": poses}

    def __getitem__(self, index: int) -> dict:
        index = self._check_index(index)
        raw = self._cache.get(index)
        if raw is None:
            raw = self._render(index)
            if self.cache:
                self._cache[index] = raw
        frames = {fid: torch.from_numpy(image).float().div_(255.0) for fid, image in raw["images"].items()}
        sample = {
            "frames": frames,
            "inputs": dict(frames),
            "K": self.K.clone(),
            "depth_gt": torch.from_numpy(raw["depth"].copy()),
            "index": index,
        }
        if "s" in raw["poses"]:
            sample["T_stereo"] = torch.from_numpy(raw["poses"]["s"].copy())
        temporal = {fid: torch.from_numpy(T.copy()) for fid, T in raw["poses"].items() if fid != "s"}
        if temporal:
            sample["poses_gt"] = temporal
        return augment_training_sample(sample) if self.augment else sample

    def __repr__(self) -> str:
        return (
            f"SyntheticDataset(split={self.split!r}, num_samples={self.num_samples}, size={self.height}x{self.width}, "
            f"frame_ids={list(self.frame_ids)}, seed={self.seed}, augment={self.augment}, "
            f"supersample={self.supersample})"
        )
