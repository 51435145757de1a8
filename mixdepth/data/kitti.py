"""KITTI raw (Eigen-Zhou training/validation, Eigen Benchmark test) in its on-disk layout.

Layout (``ROOT`` = ``data.root``)::

    ROOT/<date>/calib_cam_to_cam.txt
    ROOT/<date>/<date>_drive_<NNNN>_sync/image_02/data/<10-digit frame>.png   (left colour; or .jpg)
    ROOT/<date>/<date>_drive_<NNNN>_sync/image_03/data/<10-digit frame>.png   (right colour)

Split files list one sample per line, ``<date>/<date>_drive_<NNNN>_sync <frame> <l|r>`` (Monodepth2's format); the
side picks the target camera. Temporal neighbours "-1"/"1" are frames ``frame -/+ 1`` of the same camera, the stereo
partner "s" the other camera at the same frame. The whole stored image is resized to the network size (no crop);
``K`` is the target camera's ``P_rect`` scaled from ``S_rect`` (or the stored size) with the project's rule.
``T_stereo`` translates by ``x_src - x_tgt`` where ``x = (K^-1 P_rect[:, 3])_x``: about -0.54 m for a left target,
+0.54 m for a right one. Ground truth (optional, see :mod:`mixdepth.data.kitti_benchmark`) is returned at its own
(full) resolution.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

from mixdepth.data.calibration import RectifiedCamera, kitti_rectified_camera
from mixdepth.data.images import (
    DatasetError,
    OnDiskDataset,
    check_same_size,
    make_sample,
    read_depth_png,
    read_image,
    resolve_image,
    stereo_transform,
)
from mixdepth.data.kitti_files import GT_DEPTH_SCALE, SplitEntry, kitti_gt_candidates, kitti_gt_path, read_split_file

__all__ = ["GROUND_TRUTH_MODES", "KittiDataset", "SplitEntry", "read_split_file"]

GROUND_TRUTH_MODES = ("none", "required", "filter")


class KittiDataset(OnDiskDataset):
    """KITTI raw samples listed in a split file.

    Args:
        root: KITTI raw root (holding the ``<date>`` folders).
        split_file: split list (``<date>/<drive> <frame> <l|r>`` lines).
        height, width: network input size.
        frame_ids: sources besides the target "0", among "-1", "1", "s".
        augment: flip (whole sample, with consistent K and stereo sign) and colour jitter (inputs only).
        ground_truth: "none" (no ``depth_gt``), "required" (every sample has it, a missing file is an error when
            loading) or "filter" (keep only lines whose ground truth exists, warning with the count dropped).
        gt_root: the improved ground truth (``data_depth_annotated``); needed unless ``ground_truth="none"``.
        skip_unreadable: replace unreadable samples by the next readable one and count them (``skipped``).
        stride: keep every ``stride``-th line (e.g. a quicker validation).

    Sample: "frames"/"inputs" (3, H, W) for "0" and ``frame_ids``, "K" (3, 3) at (H, W), "T_stereo" (4, 4) when
    "s" is requested, "depth_gt" (1, Hg, Wg) metres at the ground truth's resolution (0 = invalid), "index".
    """

    def __init__(
        self,
        root: str | Path,
        split_file: str | Path,
        height: int,
        width: int,
        frame_ids: Sequence[str],
        augment: bool = False,
        ground_truth: str = "none",
        gt_root: str | Path | None = None,
        skip_unreadable: bool = False,
        stride: int = 1,
    ):
        super().__init__()
        if ground_truth not in GROUND_TRUTH_MODES:
            raise ValueError(f"ground_truth must be one of {GROUND_TRUTH_MODES}, got {ground_truth!r}")
        self._set_common("KITTI", root, height, width, frame_ids, augment, skip_unreadable, stride)
        self.split_file = Path(split_file)
        self.ground_truth = ground_truth
        entries = read_split_file(self.split_file)[::stride]
        self.cameras = self._read_calibrations({e.date for e in entries})
        self.gt_root = None if gt_root is None else Path(gt_root)
        self.gt_paths: list[Path | None] = [None] * len(entries)
        if ground_truth != "none":
            entries = self._attach_ground_truth(entries)
        self.entries = entries

    def _read_calibrations(self, dates: set[str]) -> dict[str, dict[int, RectifiedCamera]]:
        cameras = {}
        for date in sorted(dates):
            path = self.root / date / "calib_cam_to_cam.txt"
            cameras[date] = {camera: kitti_rectified_camera(path, camera) for camera in (2, 3)}
        return cameras

    def _attach_ground_truth(self, entries: list[SplitEntry]) -> list[SplitEntry]:
        if self.gt_root is None:
            raise ValueError(f"ground_truth={self.ground_truth!r} needs gt_root (the data_depth_annotated folder)")
        if not self.gt_root.is_dir():
            raise FileNotFoundError(f"KITTI ground-truth root not found: {self.gt_root} (set data.gt_root=PATH)")
        found = [kitti_gt_path(self.gt_root, e.drive, e.camera, e.frame) for e in entries]
        if self.ground_truth == "required":
            # Keep the expected path of a missing file so loading it fails naming it (or skip_unreadable skips it).
            self.gt_paths = [
                path or kitti_gt_candidates(self.gt_root, e.drive, e.camera, e.frame)[0]
                for path, e in zip(found, entries, strict=True)
            ]
            return entries
        kept = [(e, path) for e, path in zip(entries, found, strict=True) if path is not None]
        if not kept:
            example = kitti_gt_candidates(self.gt_root, entries[0].drive, entries[0].camera, entries[0].frame)
            raise DatasetError(
                f"no frame of {self.split_file} has ground truth under {self.gt_root} (looked for e.g. {example[1]})"
            )
        if len(kept) < len(entries):
            warnings.warn(
                f"{self.split_file}: {len(entries) - len(kept)} of {len(entries)} frames have no ground truth under "
                f"{self.gt_root} and are left out",
                stacklevel=2,
            )
        self.gt_paths = [path for _, path in kept]
        return [e for e, _ in kept]

    def __len__(self) -> int:
        return len(self.entries)

    def _frame_stem(self, entry: SplitEntry, fid: str) -> Path:
        camera = 5 - entry.camera if fid == "s" else entry.camera
        frame = entry.frame + (int(fid) if fid in ("-1", "1") else 0)
        if frame < 0:
            raise DatasetError(f"{self.split_file}: {entry.line!r} needs frame {frame}, which cannot exist")
        return self.root / entry.folder / f"image_{camera:02d}" / "data" / f"{frame:010d}"

    def sample_files(self, index: int) -> list[Path]:
        """Every file sample ``index`` reads (a missing frame is listed by its .png name)."""
        entry = self.entries[self._check_index(index)]
        files = []
        for fid in self.frame_ids:
            stem = self._frame_stem(entry, fid)
            try:
                files.append(resolve_image(stem))
            except FileNotFoundError:
                files.append(stem.with_name(stem.name + ".png"))
        if self.gt_paths[index] is not None:
            files.append(self.gt_paths[index])
        return files

    def load(self, index: int) -> dict:
        entry = self.entries[index]
        frames, stored_size, shapes = {}, None, {}
        for fid in self.frame_ids:
            path = resolve_image(self._frame_stem(entry, fid))
            image = read_image(path)
            shapes[fid] = (path, image.shape[:2])
            if fid == "0":
                stored_size = image.shape[:2]
            frames[fid] = self.resize(image)
        check_same_size(shapes)
        target = self.cameras[entry.date][entry.camera]
        K = self.network_intrinsics(target.K, target.size or stored_size)
        T_stereo = None
        if "s" in self.frame_ids:
            source = self.cameras[entry.date][5 - entry.camera]
            T_stereo = stereo_transform(source.position_x - target.position_x)
        depth = None
        if self.gt_paths[index] is not None:
            depth = read_depth_png(self.gt_paths[index], GT_DEPTH_SCALE)
        return make_sample(frames, K, index, T_stereo=T_stereo, depth_gt=depth)

    def __repr__(self) -> str:
        return (
            f"KittiDataset(root={str(self.root)!r}, split_file={str(self.split_file)!r}, samples={len(self)}, "
            f"size={self.height}x{self.width}, frame_ids={list(self.frame_ids)}, ground_truth={self.ground_truth!r})"
        )
