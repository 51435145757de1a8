"""Parsers of the calibration files of KITTI raw, Virtual KITTI 2 and the folder layout.

Every error names the file and, where the problem sits on one line, the line number (1-based).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mixdepth.core.output_range import parse_depth_range
from mixdepth.data.images import DatasetError

__all__ = [
    "CalibrationError",
    "FolderCalibration",
    "RectifiedCamera",
    "kitti_rectified_camera",
    "read_folder_calibration",
    "read_kitti_calibration",
    "read_vkitti_extrinsics",
    "read_vkitti_intrinsics",
]

# Keys of calib_cam_to_cam.txt whose values are text, not numbers.
_KITTI_TEXT_KEYS = ("calib_time",)


class CalibrationError(DatasetError, ValueError):
    """A missing or malformed calibration file; the message names the file and line."""


def _open_lines(path: Path, what: str) -> list[str]:
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")
    try:
        return path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise CalibrationError(f"cannot read {what} {path}: {error}") from error


def _floats(text: str, path: Path, line_number: int) -> np.ndarray:
    try:
        return np.array([float(v) for v in text.split()], dtype=np.float64)
    except ValueError as error:
        raise CalibrationError(f"{path}:{line_number}: expected numbers, got {text.strip()!r} ({error})") from error


def read_kitti_calibration(path: str | Path) -> dict[str, tuple[np.ndarray | str, int]]:
    """Parse a KITTI ``calib_cam_to_cam.txt`` (lines ``KEY: v1 v2 ...``, the first one ``calib_time: ...``).

    Returns:
        key -> (values as a float64 vector, or the text for ``calib_time``; the 1-based line number).
    """
    path = Path(path)
    entries: dict[str, tuple[np.ndarray | str, int]] = {}
    for number, line in enumerate(_open_lines(path, "KITTI calibration"), start=1):
        if not line.strip():
            continue
        key, colon, value = line.partition(":")
        key = key.strip()
        if not colon or not key or " " in key:
            raise CalibrationError(f"{path}:{number}: expected 'KEY: values', got {line.strip()!r}")
        entries[key] = (value.strip(), number) if key in _KITTI_TEXT_KEYS else (_floats(value, path, number), number)
    return entries


@dataclass(frozen=True)
class RectifiedCamera:
    """A rectified KITTI camera.

    Attributes:
        K: (3, 3) float64 intrinsics at ``size``.
        position_x: x of the camera's offset in the rectified reference frame, ``(K^-1 P[:, 3])_x`` metres; the
            stereo translation from camera a to camera b is ``position_x[b] - position_x[a]``.
        size: (height, width) the intrinsics refer to (``S_rect_0X``), or None when the file has no ``S_rect``.
    """

    K: np.ndarray
    position_x: float
    size: tuple[int, int] | None


def kitti_rectified_camera(path: str | Path, camera: int) -> RectifiedCamera:
    """The rectified camera ``camera`` (2 = left colour, 3 = right colour) of a ``calib_cam_to_cam.txt``."""
    path = Path(path)
    entries = read_kitti_calibration(path)
    key = f"P_rect_{camera:02d}"
    if key not in entries:
        raise CalibrationError(f"{path}: no {key} line (has {sorted(entries)})")
    values, number = entries[key]
    if not isinstance(values, np.ndarray) or values.size != 12:
        raise CalibrationError(f"{path}:{number}: {key} needs 12 numbers (3x4 row-major), got {np.size(values)}")
    P = values.reshape(3, 4)
    K = P[:, :3].copy()
    if not (K[0, 0] > 0 and K[1, 1] > 0 and abs(K[2, 2] - 1.0) < 1e-6):
        raise CalibrationError(f"{path}:{number}: {key} is not a valid projection matrix: {values.tolist()}")
    offset = np.linalg.solve(K, P[:, 3])
    size = None
    size_key = f"S_rect_{camera:02d}"
    if size_key in entries:
        size_values, size_number = entries[size_key]
        if not isinstance(size_values, np.ndarray) or size_values.size != 2 or np.any(size_values <= 0):
            raise CalibrationError(f"{path}:{size_number}: {size_key} needs 2 positive numbers (width height)")
        size = (int(round(size_values[1])), int(round(size_values[0])))
    return RectifiedCamera(K=K, position_x=float(offset[0]), size=size)


def _vkitti_rows(path: Path, header_start: str, columns: int, what: str) -> dict[tuple[int, int], np.ndarray]:
    lines = _open_lines(path, what)
    if not lines or not lines[0].startswith(header_start):
        found = lines[0].strip() if lines else "an empty file"
        raise CalibrationError(f"{path}:1: expected the header '{header_start} ...', got {found!r}")
    rows: dict[tuple[int, int], np.ndarray] = {}
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        values = _floats(line, path, number)
        if values.size != columns:
            raise CalibrationError(f"{path}:{number}: expected {columns} numbers, got {values.size}")
        rows[(int(values[0]), int(values[1]))] = values[2:]
    if not rows:
        raise CalibrationError(f"{path}: no rows after the header")
    return rows


def read_vkitti_intrinsics(path: str | Path) -> dict[tuple[int, int], np.ndarray]:
    """Parse VKITTI 2 ``intrinsic.txt`` (header ``frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]``).

    Returns:
        (frame, camera) -> (3, 3) float64 intrinsics at the stored resolution.
    """
    rows = _vkitti_rows(Path(path), "frame cameraID", 6, "VKITTI intrinsics")
    out = {}
    for key, (fx, fy, cx, cy) in rows.items():
        out[key] = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    return out


def read_vkitti_extrinsics(path: str | Path) -> dict[tuple[int, int], np.ndarray]:
    """Parse VKITTI 2 ``extrinsic.txt`` (header ``frame cameraID r1,1 ... t3 0 0 0 1``, 4x4 row-major per row).

    Returns:
        (frame, camera) -> (4, 4) float64 world-to-camera transform ``camera_from_world``.
    """
    path = Path(path)
    rows = _vkitti_rows(path, "frame cameraID", 18, "VKITTI extrinsics")
    out = {}
    for key, values in rows.items():
        matrix = values.reshape(4, 4)
        if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
            raise CalibrationError(f"{path}: frame {key[0]} camera {key[1]}: last row must be 0 0 0 1")
        out[key] = matrix
    return out


@dataclass(frozen=True)
class FolderCalibration:
    """Pinhole intrinsics of the stored images, the stereo baseline (metres, right camera to the right) and the
    scene's expected depth range ``(min, max)`` in metres, if the file declares one."""

    K: np.ndarray
    baseline: float | None
    path: Path
    depth_range: tuple[float, float] | None = None


def read_folder_calibration(path: str | Path) -> FolderCalibration:
    """Parse a folder dataset's ``calib.yaml``: ``fx, fy, cx, cy`` (pixels of the stored images), optional
    ``baseline`` (metres) and optional ``depth_range: [min, max]`` (metres, the scene's expected depths, which the
    output parametrisation follows). Errors name the file and the line of the offending key."""
    import yaml

    path = Path(path)
    text = "\n".join(_open_lines(path, "calibration"))
    try:
        node = yaml.compose(text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        raise CalibrationError(f"{where}: invalid YAML ({getattr(error, 'problem', error)})") from error
    if not isinstance(node, yaml.MappingNode):
        raise CalibrationError(f"{path}: expected a mapping with keys fx, fy, cx, cy[, baseline]")
    values: dict[str, float] = {}
    depth_range = None
    for key_node, value_node in node.value:
        line = key_node.start_mark.line + 1
        if key_node.value == "depth_range":
            depth_range = _depth_range(value_node, f"{path}:{line}")
            continue
        try:
            values[key_node.value] = float(value_node.value)
        except (TypeError, ValueError) as error:
            raise CalibrationError(
                f"{path}:{line}: {key_node.value} must be a number, got {value_node.value!r}"
            ) from error
    missing = [key for key in ("fx", "fy", "cx", "cy") if key not in values]
    if missing:
        raise CalibrationError(f"{path}: missing {', '.join(missing)} (needs fx, fy, cx, cy in pixels)")
    if values["fx"] <= 0 or values["fy"] <= 0:
        raise CalibrationError(f"{path}: fx and fy must be positive, got {values['fx']}, {values['fy']}")
    baseline = values.get("baseline")
    if baseline is not None and baseline <= 0:
        raise CalibrationError(f"{path}: baseline must be positive metres (right camera to the right), got {baseline}")
    K = np.array([[values["fx"], 0.0, values["cx"]], [0.0, values["fy"], values["cy"]], [0.0, 0.0, 1.0]])
    return FolderCalibration(K=K, baseline=baseline, path=path, depth_range=depth_range)


def _depth_range(node, where: str) -> tuple[float, float]:
    import yaml

    value = [item.value for item in node.value] if isinstance(node, yaml.SequenceNode) else node.value
    try:
        return parse_depth_range(value)
    except ValueError as error:
        raise CalibrationError(f"{where}: {error}") from error
