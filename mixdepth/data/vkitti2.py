"""Virtual KITTI 2 in its on-disk layout (``data=vkitti2``): dense ground truth for the edge metrics.

Layout (``ROOT`` = ``data.root``, the folder holding the extracted archives)::

    ROOT/vkitti_2.0.3_rgb/<Scene>/<variation>/frames/rgb/Camera_{0,1}/rgb_%05d.jpg
    ROOT/vkitti_2.0.3_depth/<Scene>/<variation>/frames/depth/Camera_{0,1}/depth_%05d.png   (uint16 centimetres)
    ROOT/vkitti_2.0.3_textgt/<Scene>/<variation>/intrinsic.txt, extrinsic.txt

Camera_0 is the left camera, Camera_1 the right one. ``extrinsic.txt`` rows are world-to-camera transforms, so
``T_src_from_tgt = E_src E_tgt^-1`` (for the stereo pair about ``x = -0.53`` m with a left target).
Depth is ``value / 100`` metres; the sky is stored as 65535 (655.35 m), which the evaluation range excludes.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mixdepth.data.calibration import read_vkitti_extrinsics, read_vkitti_intrinsics
from mixdepth.data.images import (
    DatasetError,
    OnDiskDataset,
    check_same_size,
    make_sample,
    read_depth_png,
    read_image,
)

__all__ = ["VKITTI_SCENES", "VKitti2Dataset"]

VKITTI_SCENES = ("Scene01", "Scene02", "Scene06", "Scene18", "Scene20")
RGB_DIR, DEPTH_DIR, TEXT_DIR = "vkitti_2.0.3_rgb", "vkitti_2.0.3_depth", "vkitti_2.0.3_textgt"
DEPTH_SCALE = 100.0
_RGB_NAME = re.compile(r"rgb_(\d{5})\.jpg$")


@dataclass(frozen=True)
class _Target:
    scene: str
    variation: str
    camera: int
    frame: int


class VKitti2Dataset(OnDiskDataset):
    """Frames of the selected scenes, variations and cameras.

    Args:
        root: folder holding ``vkitti_2.0.3_rgb``, ``vkitti_2.0.3_depth`` and ``vkitti_2.0.3_textgt``.
        height, width: network input size.
        frame_ids: sources besides the target "0", among "-1", "1", "s".
        scenes: scene folder names, e.g. ["Scene01", "Scene20"].
        variations: variation folder names, e.g. ["clone", "fog"].
        cameras: target cameras (0 = left, 1 = right); the stereo partner is the other one.
        ground_truth: return ``depth_gt`` (1, Hg, Wg) metres.
        augment: flip and colour jitter (see :class:`~mixdepth.data.images.OnDiskDataset`).
        stride: keep every ``stride``-th target.
        skip_unreadable: replace unreadable samples by the next readable one and count them (``skipped``).

    Sample: "frames"/"inputs" (3, H, W), "K" (3, 3) at (H, W), "T_stereo" (4, 4) when "s" is requested,
    "poses_gt" {"-1"/"1": (4, 4)} from the extrinsics when requested, "depth_gt", "index".
    """

    def __init__(
        self,
        root: str | Path,
        height: int,
        width: int,
        frame_ids: Sequence[str],
        scenes: Sequence[str] = VKITTI_SCENES,
        variations: Sequence[str] = ("clone",),
        cameras: Sequence[int] = (0,),
        ground_truth: bool = True,
        augment: bool = False,
        stride: int = 1,
        skip_unreadable: bool = False,
    ):
        super().__init__()
        for name, values in (("scenes", scenes), ("variations", variations)):
            if isinstance(values, str) or not values:
                raise ValueError(f"{name} must be a non-empty list of folder names, got {values!r}")
        if not cameras or any(c not in (0, 1) for c in cameras):
            raise ValueError(f"cameras must be a non-empty list of 0 (left) and 1 (right), got {cameras!r}")
        self._set_common("VKITTI2", root, height, width, frame_ids, augment, skip_unreadable, stride)
        self.ground_truth = ground_truth
        self.intrinsics: dict[tuple[str, str], dict] = {}
        self.extrinsics: dict[tuple[str, str], dict] = {}
        targets: list[_Target] = []
        for scene in scenes:
            for variation in variations:
                targets += self._scan(scene, variation, list(cameras))
        self.targets = targets[::stride]
        if not self.targets:
            raise DatasetError(f"VKITTI2 under {self.root}: no usable frames in {list(scenes)} x {list(variations)}")

    def _scan(self, scene: str, variation: str, cameras: list[int]) -> list[_Target]:
        text = self.root / TEXT_DIR / scene / variation
        self.intrinsics[(scene, variation)] = read_vkitti_intrinsics(text / "intrinsic.txt")
        self.extrinsics[(scene, variation)] = read_vkitti_extrinsics(text / "extrinsic.txt")
        targets = []
        for camera in cameras:
            folder = self.root / RGB_DIR / scene / variation / "frames" / "rgb" / f"Camera_{camera}"
            if not folder.is_dir():
                raise FileNotFoundError(f"VKITTI2 frames folder not found: {folder}")
            frames = sorted(int(m.group(1)) for p in folder.iterdir() if (m := _RGB_NAME.match(p.name)))
            if not frames:
                raise DatasetError(f"no rgb_%05d.jpg frames in {folder}")
            present = set(frames)
            for frame in frames:
                needed = [frame + int(fid) for fid in self.frame_ids if fid in ("-1", "1")]
                if all(n in present for n in needed):
                    targets.append(_Target(scene, variation, camera, frame))
        return targets

    def __len__(self) -> int:
        return len(self.targets)

    def _rgb_path(self, t: _Target, camera: int, frame: int) -> Path:
        return (
            self.root / RGB_DIR / t.scene / t.variation / "frames" / "rgb" / f"Camera_{camera}" / f"rgb_{frame:05d}.jpg"
        )

    def _depth_path(self, t: _Target) -> Path:
        folder = self.root / DEPTH_DIR / t.scene / t.variation / "frames" / "depth" / f"Camera_{t.camera}"
        return folder / f"depth_{t.frame:05d}.png"

    def _source(self, t: _Target, fid: str) -> tuple[int, int]:
        if fid == "s":
            return 1 - t.camera, t.frame
        return t.camera, t.frame + (int(fid) if fid in ("-1", "1") else 0)

    def sample_files(self, index: int) -> list[Path]:
        """Every file sample ``index`` reads."""
        t = self.targets[self._check_index(index)]
        files = [self._rgb_path(t, *self._source(t, fid)) for fid in self.frame_ids]
        return files + ([self._depth_path(t)] if self.ground_truth else [])

    def _pose(self, t: _Target, camera: int, frame: int) -> np.ndarray:
        table = self.extrinsics[(t.scene, t.variation)]
        key = (frame, camera)
        if key not in table:
            text = self.root / TEXT_DIR / t.scene / t.variation / "extrinsic.txt"
            raise DatasetError(f"{text}: no row for frame {frame} camera {camera}")
        return table[key]

    def load(self, index: int) -> dict:
        t = self.targets[index]
        frames, stored_size, shapes = {}, None, {}
        for fid in self.frame_ids:
            path = self._rgb_path(t, *self._source(t, fid))
            image = read_image(path)
            shapes[fid] = (path, image.shape[:2])
            if fid == "0":
                stored_size = image.shape[:2]
            frames[fid] = self.resize(image)
        check_same_size(shapes)
        K_table = self.intrinsics[(t.scene, t.variation)]
        if (t.frame, t.camera) not in K_table:
            text = self.root / TEXT_DIR / t.scene / t.variation / "intrinsic.txt"
            raise DatasetError(f"{text}: no row for frame {t.frame} camera {t.camera}")
        K = self.network_intrinsics(K_table[(t.frame, t.camera)], stored_size)
        target_from_world_inv = np.linalg.inv(self._pose(t, t.camera, t.frame))
        relative = {
            fid: torch.from_numpy((self._pose(t, *self._source(t, fid)) @ target_from_world_inv).astype(np.float32))
            for fid in self.frame_ids
            if fid != "0"
        }
        T_stereo = relative.pop("s", None)
        depth = read_depth_png(self._depth_path(t), DEPTH_SCALE) if self.ground_truth else None
        return make_sample(frames, K, index, T_stereo=T_stereo, depth_gt=depth, poses_gt=relative)

    def __repr__(self) -> str:
        return (
            f"VKitti2Dataset(root={str(self.root)!r}, samples={len(self)}, size={self.height}x{self.width}, "
            f"frame_ids={list(self.frame_ids)}, ground_truth={self.ground_truth})"
        )
