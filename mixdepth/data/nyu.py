"""NYU-Depth v2 (``data=nyu``): the labeled ``.mat`` with the official split, and the per-frame h5 layout.

* ``nyu_depth_v2_labeled.mat`` is HDF5; h5py reads MATLAB's axes reversed: ``images`` (1449, 3, 640, 480) uint8 and
  ``depths`` (1449, 640, 480) metres. ``splits.mat`` (a MATLAB v5 file, read with scipy) holds the 1-based
  ``trainNdxs`` (795) and ``testNdxs`` (654). No video, no stereo: evaluation (and single-frame use) only.
* Per-frame h5 files, ``ROOT/<train|val>/<scene>/<name>.h5`` with ``rgb`` (3, 480, 640) uint8 and ``depth``
  (480, 640) metres; frames of one scene in sorted-name order are a video, so mode M can train on them.

Both use the Kinect colour intrinsics of the NYU toolbox at 640x480. ``eval_mask="eigen"`` keeps ground truth only
inside the usual evaluation crop (rows 45-470, columns 41-600), which also excludes the white border of the labeled
images. Needs h5py: ``pip install 'mixdepth[nyu]'``.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mixdepth.data.images import (
    DatasetError,
    OnDiskDataset,
    check_crop,
    check_frame_ids,
    check_size,
    crop_intrinsics,
    make_sample,
)

__all__ = ["NYU_INTRINSICS", "NyuFramesDataset", "NyuLabeledDataset", "require_h5py"]

# Colour camera of the NYU toolbox (camera_params.m), pixels of the 640x480 images.
NYU_INTRINSICS = np.array([[518.8579, 0.0, 325.5824], [0.0, 519.4696, 253.7362], [0.0, 0.0, 1.0]])
NYU_SIZE = (480, 640)
EIGEN_MASK = (45, 471, 41, 601)  # rows [45, 471), columns [41, 601)
EVAL_MASKS = (None, "eigen")


def require_h5py() -> Any:
    """Import h5py or explain how to install it."""
    try:
        import h5py
    except ImportError as error:
        raise ImportError(
            "NYU-Depth v2 needs h5py, which is not installed: pip install 'mixdepth[nyu]' (or pip install h5py)"
        ) from error
    return h5py


class _NyuBase(OnDiskDataset):
    def _setup(self, height: int, width: int, crop: Sequence[int] | None, eval_mask: str | None) -> None:
        check_size(height, width)
        if eval_mask not in EVAL_MASKS:
            raise ValueError(f"eval_mask must be one of {EVAL_MASKS}, got {eval_mask!r}")
        self.height, self.width = height, width
        self.crop = check_crop(crop)
        if self.crop is not None and (self.crop[1] > NYU_SIZE[0] or self.crop[3] > NYU_SIZE[1]):
            raise ValueError(f"crop {list(self.crop)} exceeds the 640x480 NYU images")
        self.eval_mask = eval_mask

    def _finish(self, rgb: np.ndarray, depth: np.ndarray | None, index: int, neighbours: dict) -> dict:
        """rgb (480, 640, 3) uint8, depth (480, 640) metres -> sample."""
        K, size = torch.as_tensor(NYU_INTRINSICS), NYU_SIZE
        images = {"0": rgb, **neighbours}
        if depth is not None:
            depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
            if self.eval_mask == "eigen":
                top, bottom, left, right = EIGEN_MASK
                masked = np.zeros_like(depth)
                masked[top:bottom, left:right] = depth[top:bottom, left:right]
                depth = masked
        if self.crop is not None:
            top, bottom, left, right = self.crop
            images = {fid: image[top:bottom, left:right] for fid, image in images.items()}
            depth = None if depth is None else depth[top:bottom, left:right]
            K, size = crop_intrinsics(K, top, left), (bottom - top, right - left)
        frames = {fid: self.resize(images[fid]) for fid in self.frame_ids}
        return make_sample(frames, self.network_intrinsics(K, size), index, depth_gt=depth)


class NyuLabeledDataset(_NyuBase):
    """The 1449 labeled images with the official train (795) / test (654) split.

    Args:
        mat_path: ``nyu_depth_v2_labeled.mat``.
        splits_path: ``splits.mat``.
        split: "train" or "test".
        height, width: network input size.
        frame_ids: must be empty (the labeled set has neither neighbours nor stereo).
        crop: ``[top, bottom, left, right]`` at 480x640 applied to image and ground truth, or None.
        eval_mask: "eigen" or None (see the module docstring).
        stride: keep every ``stride``-th image.
        skip_unreadable: replace unreadable samples by the next readable one and count them (``skipped``).

    Sample: "frames"/"inputs" {"0": (3, H, W)}, "K" (3, 3) at (H, W), "depth_gt" (1, 480, 640) (or the crop), "index".
    """

    def __init__(
        self,
        mat_path: str | Path,
        splits_path: str | Path,
        split: str,
        height: int,
        width: int,
        frame_ids: Sequence[str] = (),
        crop: Sequence[int] | None = None,
        eval_mask: str | None = "eigen",
        stride: int = 1,
        skip_unreadable: bool = False,
    ):
        super().__init__()
        if split not in ("train", "test"):
            raise ValueError(f"split must be 'train' or 'test', got {split!r}")
        if any(fid != "0" for fid in frame_ids):
            raise ValueError(
                f"the NYU labeled set has neither video neighbours nor stereo, got frame_ids {list(frame_ids)}: "
                "train on the per-frame h5 layout (NyuFramesDataset) instead"
            )
        self.frame_ids = check_frame_ids(frame_ids, allowed=("0",))
        self._setup(height, width, crop, eval_mask)
        self.mat_path, self.splits_path = Path(mat_path), Path(splits_path)
        self.skip_unreadable = skip_unreadable
        self.indices = self._read_split(split)[::stride]
        self._check_mat()
        self._file = None
        self._pid = None

    def _read_split(self, split: str) -> list[int]:
        import scipy.io

        if not self.splits_path.is_file():
            raise FileNotFoundError(f"NYU split file not found: {self.splits_path}")
        key = "trainNdxs" if split == "train" else "testNdxs"
        try:
            content = scipy.io.loadmat(str(self.splits_path))
        except Exception as error:  # scipy raises several types for non-MATLAB files
            raise DatasetError(f"cannot read NYU split file {self.splits_path}: {error}") from error
        if key not in content:
            raise DatasetError(f"{self.splits_path} has no {key!r} (has {sorted(k for k in content if k[0] != '_')})")
        indices = [int(i) - 1 for i in np.asarray(content[key]).ravel()]
        if not indices:
            raise DatasetError(f"{self.splits_path}: {key} is empty")
        return indices

    def _open(self):
        # h5py handles cannot cross fork(): each DataLoader worker opens its own.
        if self._file is None or self._pid != os.getpid():
            h5py = require_h5py()
            try:
                self._file = h5py.File(self.mat_path, "r")
            except OSError as error:
                raise DatasetError(f"cannot open {self.mat_path} as HDF5 (MATLAB v7.3): {error}") from error
            self._pid = os.getpid()
        return self._file

    def _check_mat(self) -> None:
        if not self.mat_path.is_file():
            raise FileNotFoundError(f"NYU labeled file not found: {self.mat_path}")
        handle = self._open_once()
        try:
            for key in ("images", "depths"):
                if key not in handle:
                    raise DatasetError(f"{self.mat_path} has no {key!r} dataset (has {sorted(handle)})")
            images, depths = handle["images"], handle["depths"]
            if images.ndim != 4 or images.shape[1:] != (3, 640, 480) or depths.shape[1:] != (640, 480):
                raise DatasetError(
                    f"{self.mat_path}: expected images (N, 3, 640, 480) and depths (N, 640, 480), "
                    f"got {images.shape} and {depths.shape}"
                )
            count = images.shape[0]
        finally:
            handle.close()
        bad = [i + 1 for i in self.indices if not 0 <= i < count]
        if bad:
            raise DatasetError(f"{self.splits_path}: indices {bad[:5]} exceed the {count} images of {self.mat_path}")

    def _open_once(self):
        h5py = require_h5py()
        try:
            return h5py.File(self.mat_path, "r")
        except OSError as error:
            raise DatasetError(f"cannot open {self.mat_path} as HDF5 (MATLAB v7.3): {error}") from error

    def __getstate__(self) -> dict:
        state = dict(self.__dict__)
        state["_file"], state["_pid"] = None, None
        return state

    def __len__(self) -> int:
        return len(self.indices)

    def sample_files(self, index: int) -> list[Path]:
        """Every file sample ``index`` reads."""
        self._check_index(index)
        return [self.mat_path]

    def load(self, index: int) -> dict:
        handle = self._open()
        position = self.indices[index]
        rgb = np.ascontiguousarray(handle["images"][position].transpose(2, 1, 0))
        depth = np.ascontiguousarray(handle["depths"][position].T).astype(np.float32)
        return self._finish(rgb, depth, index, {})


class NyuFramesDataset(_NyuBase):
    """Per-frame h5 files ``root/<split>/<scene>/*.h5`` (``rgb`` (3, 480, 640) uint8, ``depth`` (480, 640)).

    Args:
        root: folder holding ``train/`` and ``val/``.
        split: "train" or "val".
        height, width: network input size.
        frame_ids: sources besides "0", among "-1", "1" (neighbours in sorted-name order within a scene).
        scenes: scene folder names, None = all.
        ground_truth: return ``depth_gt``.
        augment: flip and colour jitter.
        crop, eval_mask, stride, skip_unreadable: as for :class:`NyuLabeledDataset`.
    """

    def __init__(
        self,
        root: str | Path,
        split: str,
        height: int,
        width: int,
        frame_ids: Sequence[str] = (),
        scenes: Sequence[str] | None = None,
        ground_truth: bool = True,
        augment: bool = False,
        crop: Sequence[int] | None = None,
        eval_mask: str | None = "eigen",
        stride: int = 1,
        skip_unreadable: bool = False,
    ):
        super().__init__()
        if "s" in frame_ids:
            raise ValueError("NYU-Depth v2 has no stereo partner: use mode M (frame_ids among '-1', '1')")
        self.frame_ids = check_frame_ids(frame_ids, allowed=("0", "-1", "1"))
        self._setup(height, width, crop, eval_mask)
        self.root = Path(root) / split
        if not self.root.is_dir():
            raise FileNotFoundError(f"NYU frames folder not found: {self.root}")
        self.ground_truth, self.augment, self.skip_unreadable = ground_truth, augment, skip_unreadable
        names = sorted(p.name for p in self.root.iterdir() if p.is_dir()) if scenes is None else list(scenes)
        temporal = "-1" in self.frame_ids or "1" in self.frame_ids
        self.files: list[list[Path]] = []
        self.targets: list[tuple[int, int]] = []
        for name in names:
            files = sorted((self.root / name).glob("*.h5"))
            if temporal and len(files) < 3:
                continue
            positions = range(1, len(files) - 1) if temporal else range(len(files))
            self.targets += [(len(self.files), p) for p in positions]
            self.files.append(files)
        self.targets = self.targets[::stride]
        if not self.targets:
            need = " (mode M needs at least 3 frames per scene)" if temporal else ""
            raise DatasetError(f"no usable .h5 frames under {self.root}/<scene>/{need}")
        require_h5py()

    def __len__(self) -> int:
        return len(self.targets)

    def _path(self, index: int, fid: str) -> Path:
        scene, position = self.targets[index]
        return self.files[scene][position + (int(fid) if fid in ("-1", "1") else 0)]

    def sample_files(self, index: int) -> list[Path]:
        """Every file sample ``index`` reads."""
        self._check_index(index)
        return [self._path(index, fid) for fid in self.frame_ids]

    def _read(self, path: Path, with_depth: bool) -> tuple[np.ndarray, np.ndarray | None]:
        h5py = require_h5py()
        if not path.is_file():
            raise FileNotFoundError(f"NYU frame not found: {path}")
        try:
            with h5py.File(path, "r") as handle:
                rgb = np.asarray(handle["rgb"])
                depth = np.asarray(handle["depth"], dtype=np.float32) if with_depth else None
        except (OSError, KeyError) as error:
            raise DatasetError(f"cannot read NYU frame {path} (needs 'rgb' and 'depth'): {error}") from error
        if rgb.dtype != np.uint8 or rgb.shape != (3, *NYU_SIZE) or (depth is not None and depth.shape != NYU_SIZE):
            raise DatasetError(f"{path}: expected rgb (3, 480, 640) and depth (480, 640), got {rgb.dtype} {rgb.shape}")
        return np.ascontiguousarray(rgb.transpose(1, 2, 0)), depth

    def load(self, index: int) -> dict:
        rgb, depth = self._read(self._path(index, "0"), self.ground_truth)
        neighbours = {fid: self._read(self._path(index, fid), False)[0] for fid in self.frame_ids if fid != "0"}
        return self._finish(rgb, depth, index, neighbours)
