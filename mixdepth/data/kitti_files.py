"""Where KITTI's files are: split lists (``<date>/<drive> <frame> <l|r>`` lines) and the improved ground truth
of the KITTI Eigen Benchmark; shared by the dataset (:mod:`mixdepth.data.kitti`) and the command that builds the
benchmark list (:mod:`mixdepth.data.kitti_benchmark`)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mixdepth.data.images import DatasetError

__all__ = ["GT_SUBDIRS", "GT_DEPTH_SCALE", "SplitEntry", "read_split_file", "kitti_gt_candidates", "kitti_gt_path"]

GT_SUBDIRS = ("", "train", "val")
GT_DEPTH_SCALE = 256.0


def kitti_gt_candidates(gt_root: str | Path, drive: str, camera: int, frame: int) -> list[Path]:
    """Where the improved ground truth of ``drive`` (``<date>_drive_<NNNN>_sync``) may lie, in search order."""
    relative = Path(drive) / "proj_depth" / "groundtruth" / f"image_{camera:02d}" / f"{frame:010d}.png"
    return [Path(gt_root) / sub / relative if sub else Path(gt_root) / relative for sub in GT_SUBDIRS]


def kitti_gt_path(gt_root: str | Path, drive: str, camera: int, frame: int) -> Path | None:
    """The existing ground-truth PNG of one frame, or None."""
    return next((p for p in kitti_gt_candidates(gt_root, drive, camera, frame) if p.is_file()), None)


_CAMERA_OF_SIDE = {"l": 2, "r": 3}


@dataclass(frozen=True)
class SplitEntry:
    """One split line: ``folder`` is ``<date>/<drive>``, ``camera`` 2 (left) or 3 (right)."""

    folder: str
    frame: int
    camera: int
    line: str

    @property
    def date(self) -> str:
        return self.folder.split("/")[0]

    @property
    def drive(self) -> str:
        return self.folder.split("/")[1]


def read_split_file(path: str | Path) -> list[SplitEntry]:
    """Parse a split file of ``<date>/<drive> <frame> <l|r>`` lines (blank lines ignored).

    Raises:
        FileNotFoundError: no such file. DatasetError: a malformed line (file:line in the message) or no lines.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(
            f"split file not found: {path} (KITTI split lists are not bundled: see docs/datasets.md, data.split_dir)"
        )
    entries = []
    for number, raw in enumerate(path.read_text().splitlines(), start=1):
        fields = raw.split()
        if not fields:
            continue
        where = f"{path}:{number}"
        if len(fields) != 3:
            raise DatasetError(f"{where}: expected '<date>/<drive> <frame> <l|r>', got {raw.strip()!r}")
        folder, frame, side = fields
        if folder.count("/") != 1 or not all(folder.split("/")):
            raise DatasetError(f"{where}: the first field must be '<date>/<drive>', got {folder!r}")
        if not frame.isdigit():
            raise DatasetError(f"{where}: the frame must be a non-negative integer, got {frame!r}")
        if side not in _CAMERA_OF_SIDE:
            raise DatasetError(f"{where}: the side must be 'l' or 'r', got {side!r}")
        entries.append(SplitEntry(folder=folder, frame=int(frame), camera=_CAMERA_OF_SIDE[side], line=raw.strip()))
    if not entries:
        raise DatasetError(f"split file {path} is empty (no samples)")
    return entries
