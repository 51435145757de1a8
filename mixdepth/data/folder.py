"""Your own videos and stereo pairs (``data=folder data.root=PATH``).

Layout::

    ROOT/
      calib.yaml            # fx, fy, cx, cy in pixels of the stored images; baseline (metres) for stereo
      <sequence>/           # one or more sequences
        calib.yaml          # optional, overrides ROOT/calib.yaml for this sequence
        left/               # frames, time order = sorted file names (.png or .jpg)
        right/              # optional: rectified stereo partner, same file names as left/
        depth/              # optional ground truth, same stem: .npy (float metres) or 16-bit .png (value / 256)

The target is the left image; with ``sides=["left", "right"]`` the right images are targets too (their stereo
partner the left image, their temporal neighbours in ``right/``), as Monodepth2 trains on both KITTI cameras: in
mode S a left target's leftmost columns have no match in the right image and get no photometric signal, and the
right targets supply it (the two cameras see the strip on opposite sides). ``sides="auto"`` uses both where every
sequence has a complete ``right/``. Both cameras share ``calib.yaml``'s intrinsics (a rectified pair); ground truth in
``depth/`` belongs to the left images, so right targets carry none. Mode M ("-1", "1") needs at least three frames
per sequence (the first and last frame only serve as neighbours), S ("s") needs ``right/`` with every left file name
and a ``baseline``, MS both. ``T_stereo`` translates by ``-baseline`` along x for a left target (the right camera
sits to the right) and ``+baseline`` for a right one. An optional ``crop``
``[top, bottom, left, right]`` in stored pixels (e.g. to drop a car bonnet) is applied to images and depth, and
shifts the principal point by ``(-left, -top)`` before the resize.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mixdepth.data.calibration import FolderCalibration, read_folder_calibration
from mixdepth.data.images import (
    IMAGE_SUFFIXES,
    DatasetError,
    OnDiskDataset,
    check_crop,
    check_same_size,
    crop_intrinsics,
    make_sample,
    read_depth_npy,
    read_depth_png,
    read_image,
    stereo_transform,
)

__all__ = ["FolderDataset", "FOLDER_GROUND_TRUTH_MODES", "FOLDER_SIDES", "find_depth"]

FOLDER_GROUND_TRUTH_MODES = ("none", "filter", "auto")
FOLDER_SIDES = ("left", "right")
_OTHER_SIDE = {"left": "right", "right": "left"}
DEPTH_SUFFIXES = (".npy", ".png")
PNG_DEPTH_SCALE = 256.0


@dataclass(frozen=True)
class _Target:
    sequence: str
    position: int  # index into the sequence's sorted left frames
    side: str = "left"  # the camera whose image is the target


def find_depth(sequence_dir: Path, stem: str) -> Path | None:
    """The ground-truth file ``depth/<stem>.npy`` or ``depth/<stem>.png`` of a frame, or None."""
    for suffix in DEPTH_SUFFIXES:
        path = sequence_dir / "depth" / f"{stem}{suffix}"
        if path.is_file():
            return path
    return None


def _missing_right_frames(sequence_dir: Path, frames: list[str]) -> list[str] | None:
    """The ``left/`` file names that ``right/`` lacks, sorted; None when there is no ``right/`` at all."""
    right = sequence_dir / "right"
    return sorted(set(frames) - set(_list_frames(right))) if right.is_dir() else None


def _list_frames(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


class FolderDataset(OnDiskDataset):
    """Frames of one or more sequences under ``root`` (see the module docstring for the layout).

    Args:
        root: dataset root.
        height, width: network input size.
        frame_ids: sources besides the target "0", among "-1", "1", "s".
        augment: flip and colour jitter (see :class:`~mixdepth.data.images.OnDiskDataset`).
        sequences: sequence folder names to use; None = every sub-folder that has ``left/``.
        ground_truth: "none" (no ``depth_gt``), "filter" (only targets with a depth file; an error if there is
            none) or "auto" ("filter" if any depth file exists, otherwise "none").
        stride: keep every ``stride``-th target.
        crop: ``[top, bottom, left, right]`` in stored pixels, or None.
        skip_unreadable: replace unreadable samples by the next readable one and count them (``skipped``).
        sides: target cameras, a list among "left", "right", or "auto" (both where every sequence has ``right/``
            with all the ``left/`` file names, else left only). Right targets never carry ground truth.

    Sample: "frames"/"inputs" (3, H, W), "K" (3, 3) at (H, W), "T_stereo" (4, 4) when "s" is requested,
    "depth_gt" (1, Hg, Wg) metres at the depth file's resolution (0 = invalid), "index".
    """

    def __init__(
        self,
        root: str | Path,
        height: int,
        width: int,
        frame_ids: Sequence[str],
        augment: bool = False,
        sequences: Sequence[str] | None = None,
        ground_truth: str = "none",
        stride: int = 1,
        crop: Sequence[int] | None = None,
        skip_unreadable: bool = False,
        sides: Sequence[str] | str = ("left",),
    ):
        super().__init__()
        if ground_truth not in FOLDER_GROUND_TRUTH_MODES:
            raise ValueError(f"ground_truth must be one of {FOLDER_GROUND_TRUTH_MODES}, got {ground_truth!r}")
        self._set_common("folder dataset", root, height, width, frame_ids, augment, skip_unreadable, stride)
        self.crop = check_crop(crop)
        names = self._sequence_names(sequences)
        self.sides = self._resolve_sides(sides, names)
        self.frames: dict[str, list[str]] = {}
        self.calibrations: dict[str, FolderCalibration] = {}
        targets: list[_Target] = []
        for name in names:
            targets += self._scan_sequence(name)
        self.depth_paths: list[Path | None] = [None] * len(targets)
        if ground_truth != "none":
            found = [
                find_depth(self.root / t.sequence, Path(self.frames[t.sequence][t.position]).stem)
                if t.side == "left"
                else None
                for t in targets
            ]
            if ground_truth == "filter" and not any(found):
                raise DatasetError(
                    f"no ground truth under {self.root}: evaluation needs <sequence>/depth/<frame stem>.npy or .png "
                    f"for the frames of {names}"
                )
            if any(found):
                targets = [t for t, path in zip(targets, found, strict=True) if path is not None]
                self.depth_paths = [path for path in found if path is not None]
        self.ground_truth = ground_truth
        self.targets = targets[::stride]
        self.depth_paths = self.depth_paths[::stride]
        if not self.targets:
            raise DatasetError(f"folder dataset {self.root}: no samples in sequences {names}")

    def _sequence_names(self, sequences: Sequence[str] | None) -> list[str]:
        if sequences is None:
            names = sorted(p.name for p in self.root.iterdir() if (p / "left").is_dir())
            if not names:
                raise DatasetError(f"no sequence under {self.root}: expected {self.root}/<sequence>/left/*.png")
            return names
        if isinstance(sequences, str):
            raise TypeError(f"sequences must be a list of folder names, got the string {sequences!r}")
        missing = [name for name in sequences if not (self.root / name / "left").is_dir()]
        if missing:
            raise FileNotFoundError(f"sequences without a left/ folder under {self.root}: {missing}")
        return list(sequences)

    def _resolve_sides(self, sides: Sequence[str] | str, names: list[str]) -> tuple[str, ...]:
        if sides == "auto":
            both = all(
                _missing_right_frames(self.root / name, _list_frames(self.root / name / "left")) == [] for name in names
            )
            return FOLDER_SIDES if both else ("left",)
        if isinstance(sides, str) or not sides or any(side not in FOLDER_SIDES for side in sides):
            raise ValueError(f"sides must be 'auto' or a non-empty list among {list(FOLDER_SIDES)}, got {sides!r}")
        return tuple(dict.fromkeys(sides))

    def _scan_sequence(self, name: str) -> list[_Target]:
        folder = self.root / name
        frames = _list_frames(folder / "left")
        temporal = "-1" in self.frame_ids or "1" in self.frame_ids
        if temporal and len(frames) < 3:
            raise DatasetError(
                f"sequence {folder} has {len(frames)} frame(s) in left/: mode M needs at least 3 per sequence"
            )
        if not frames:
            raise DatasetError(f"sequence {folder} has no .png/.jpg frames in left/")
        calibration = self._calibration(folder)
        if "s" in self.frame_ids or "right" in self.sides:
            need = "stereo (mode S/MS)" if "s" in self.frame_ids else "right targets (sides)"
            missing = _missing_right_frames(folder, frames)
            if missing is None:
                raise FileNotFoundError(f"{need} needs {folder / 'right'}/ with the left/ file names")
            if missing:
                raise FileNotFoundError(
                    f"{folder / 'right'} lacks {len(missing)} of the left/ frames, "
                    f"first: {folder / 'right' / missing[0]}"
                )
            if "s" in self.frame_ids and calibration.baseline is None:
                raise DatasetError(f"stereo (mode S/MS) needs 'baseline: <metres>' in {calibration.path}")
        self.frames[name] = frames
        self.calibrations[name] = calibration
        positions = range(1, len(frames) - 1) if temporal else range(len(frames))
        return [_Target(name, position, side) for side in self.sides for position in positions]

    def _calibration(self, folder: Path) -> FolderCalibration:
        for path in (folder / "calib.yaml", self.root / "calib.yaml"):
            if path.is_file():
                return read_folder_calibration(path)
        raise FileNotFoundError(
            f"no calibration for {folder}: expected {self.root / 'calib.yaml'} or {folder}/calib.yaml"
        )

    def __len__(self) -> int:
        return len(self.targets)

    def _frame_path(self, target: _Target, fid: str) -> Path:
        names = self.frames[target.sequence]
        if fid == "s":
            return self.root / target.sequence / _OTHER_SIDE[target.side] / names[target.position]
        offset = int(fid) if fid in ("-1", "1") else 0
        return self.root / target.sequence / target.side / names[target.position + offset]

    def sample_files(self, index: int) -> list[Path]:
        """Every file sample ``index`` reads."""
        target = self.targets[self._check_index(index)]
        files = [self._frame_path(target, fid) for fid in self.frame_ids]
        return files + ([self.depth_paths[index]] if self.depth_paths[index] is not None else [])

    def _cropped(self, array: np.ndarray, path: Path) -> np.ndarray:
        if self.crop is None:
            return array
        top, bottom, left, right = self.crop
        if bottom > array.shape[0] or right > array.shape[1]:
            raise DatasetError(f"crop {list(self.crop)} exceeds the {array.shape[1]}x{array.shape[0]} image {path}")
        return array[top:bottom, left:right]

    def load(self, index: int) -> dict:
        target = self.targets[index]
        frames, stored_size, shapes = {}, None, {}
        for fid in self.frame_ids:
            path = self._frame_path(target, fid)
            image = read_image(path)
            shapes[fid] = (path, image.shape[:2])
            if fid == "0":
                stored_size = image.shape[:2]
            frames[fid] = self.resize(self._cropped(image, path))
        check_same_size(shapes)
        calibration = self.calibrations[target.sequence]
        K, size = calibration.K, stored_size
        if self.crop is not None:
            top, bottom, left, right = self.crop
            K, size = crop_intrinsics(torch.as_tensor(K), top, left).numpy(), (bottom - top, right - left)
        T_stereo = None
        if "s" in self.frame_ids:
            # The source camera sits to the right of a left target and to the left of a right one.
            T_stereo = stereo_transform(-calibration.baseline if target.side == "left" else calibration.baseline)
        depth = None
        path = self.depth_paths[index]
        if path is not None:
            depth = read_depth_npy(path) if path.suffix == ".npy" else read_depth_png(path, PNG_DEPTH_SCALE)
            if self.crop is not None:
                if depth.shape != tuple(stored_size):
                    raise DatasetError(f"with a crop, depth map {path} must be {stored_size}, got {depth.shape}")
                depth = self._cropped(depth, path)
            depth = np.where(np.isfinite(depth), depth, 0.0)
        return make_sample(frames, self.network_intrinsics(K, size), index, T_stereo=T_stereo, depth_gt=depth)

    def __repr__(self) -> str:
        return (
            f"FolderDataset(root={str(self.root)!r}, sequences={list(self.frames)}, samples={len(self)}, "
            f"size={self.height}x{self.width}, frame_ids={list(self.frame_ids)}, sides={list(self.sides)}, "
            f"crop={self.crop})"
        )
