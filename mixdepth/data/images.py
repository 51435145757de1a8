"""Reading images and depth maps with errors that name the file, resizing with consistent intrinsics, and the base
class of the on-disk datasets (sample assembly, augmentation, skipping unreadable samples).

Resizing follows the project's intrinsics rule (:func:`mixdepth.core.geometry.scale_intrinsics`): OpenCV's resize maps
destination pixel ``x`` to source ``(x + 0.5) W0/W1 - 0.5``, which is exactly ``cx' = (cx + 0.5) W1/W0 - 0.5``.
A crop to rows ``[top, bottom)`` and columns ``[left, right)`` shifts the principal point by ``(-left, -top)``.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from mixdepth.core.geometry import scale_intrinsics
from mixdepth.data.augment import augment_training_sample

__all__ = [
    "ALL_FRAME_IDS",
    "DatasetError",
    "OnDiskDataset",
    "check_crop",
    "check_frame_ids",
    "check_readable",
    "check_size",
    "crop_intrinsics",
    "make_sample",
    "read_depth_npy",
    "read_depth_png",
    "read_image",
    "resize_image",
    "resolve_image",
    "stereo_transform",
    "to_tensor",
]

ALL_FRAME_IDS = ("0", "-1", "1", "s")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


class DatasetError(Exception):
    """A dataset file or folder that is unreadable or malformed; the message names it (and the line, if any)."""


def _require_file(path: Path, what: str) -> None:
    if not path.is_file():
        raise FileNotFoundError(f"{what} not found: {path}")


def resolve_image(stem: Path, suffixes: Sequence[str] = IMAGE_SUFFIXES) -> Path:
    """The existing file ``stem + suffix`` for the first suffix that exists (PNG before JPEG).

    Raises:
        FileNotFoundError: naming the first candidate and the suffixes tried.
    """
    for suffix in suffixes:
        candidate = stem.with_name(stem.name + suffix)
        if candidate.is_file():
            return candidate
    raise FileNotFoundError(f"frame not found: {stem}{suffixes[0]} (also tried {', '.join(suffixes[1:])})")


def check_same_size(shapes: dict[str, tuple[Path, tuple[int, ...]]]) -> None:
    """Refuse a sample whose frames differ in size: they share one intrinsic matrix.

    Args:
        shapes: per frame id, the file and its stored ``(height, width)``; ``"0"`` (the target) is the reference.

    Raises:
        DatasetError: naming the first frame whose size differs from the target's.
    """
    if "0" not in shapes:
        return
    own, size = shapes["0"]
    for path, shape in shapes.values():
        if tuple(shape) != tuple(size):
            raise DatasetError(
                f"{path} is {shape[1]}x{shape[0]} but {own} is {size[1]}x{size[0]}: the frames of a sample (stereo "
                "partner, neighbours) must have the same size, or the shared intrinsics would be wrong"
            )


def read_image(path: str | Path) -> np.ndarray:
    """Read an 8-bit colour image.

    Returns:
        (H, W, 3) uint8 RGB.

    Raises:
        FileNotFoundError: the file does not exist. DatasetError: it cannot be decoded or is not 8-bit colour.
    """
    path = Path(path)
    _require_file(path, "image")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(f"cannot decode image {path} (corrupt, truncated or not an image)")
    if image.dtype != np.uint8:
        raise DatasetError(f"image {path} has dtype {image.dtype}, expected 8-bit colour")
    if image.ndim == 2:
        image = np.repeat(image[:, :, None], 3, axis=2)
    elif image.shape[2] == 4:
        image = image[:, :, :3]
    return np.ascontiguousarray(image[:, :, ::-1])


def read_depth_png(path: str | Path, scale: float) -> np.ndarray:
    """Read a 16-bit single-channel depth PNG as ``value / scale`` (0 stays 0 = invalid).

    Args:
        path: the PNG.
        scale: units per metre: 256 for KITTI's depth maps, 100 for VKITTI's centimetres.

    Returns:
        (H, W) float32 metres.
    """
    path = Path(path)
    _require_file(path, "depth map")
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if depth is None:
        raise DatasetError(f"cannot decode depth map {path} (corrupt, truncated or not a PNG)")
    if depth.dtype != np.uint16 or depth.ndim != 2:
        raise DatasetError(
            f"depth map {path} must be a single-channel 16-bit PNG, got dtype {depth.dtype} shape {depth.shape}"
        )
    return depth.astype(np.float32) / np.float32(scale)


def read_depth_npy(path: str | Path) -> np.ndarray:
    """Read a ``.npy`` depth map in metres; non-finite and negative values become 0 (invalid).

    Returns:
        (H, W) float32 metres.
    """
    path = Path(path)
    _require_file(path, "depth map")
    try:
        depth = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise DatasetError(f"cannot read depth map {path}: {error}") from error
    depth = np.squeeze(np.asarray(depth, dtype=np.float32))
    if depth.ndim != 2:
        raise DatasetError(f"depth map {path} must be 2-D (H, W), got shape {depth.shape}")
    return np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)


def check_readable(path: str | Path) -> str | None:
    """Cheap readability check used by ``mixdepth-data check``: None when fine, otherwise the reason.

    Images are fully decoded with OpenCV; ``.npy`` files are checked by their header.
    """
    path = Path(path)
    if not path.is_file():
        return "missing"
    suffix = path.suffix.lower()
    try:
        if suffix in IMAGE_SUFFIXES:
            if cv2.imread(str(path), cv2.IMREAD_UNCHANGED) is None:
                return "unreadable (OpenCV cannot decode it)"
        elif suffix == ".npy":
            array = np.load(path, mmap_mode="r", allow_pickle=False)
            shape = tuple(n for n in array.shape if n != 1)
            if path.parent.name == "depth" and len(shape) != 2:
                return f"not a depth map: shape {array.shape}, expected (H, W)"
        elif suffix in (".h5", ".mat"):
            import h5py

            with h5py.File(path, "r"):
                pass
        elif path.stat().st_size == 0:
            return "empty file"
    except Exception as error:  # numpy and h5py raise many unrelated types for corrupt files
        return f"unreadable ({type(error).__name__}: {error})"
    return None


def check_crop(crop: Sequence[int] | None) -> tuple[int, int, int, int] | None:
    """Validate ``crop = [top, bottom, left, right]`` (rows ``[top, bottom)``, columns ``[left, right)``)."""
    if crop is None:
        return None
    values = tuple(crop)
    if len(values) != 4 or not all(isinstance(v, (int, np.integer)) and v >= 0 for v in values):
        raise ValueError(f"crop must be [top, bottom, left, right] of non-negative ints, got {crop!r}")
    top, bottom, left, right = (int(v) for v in values)
    if bottom <= top or right <= left:
        raise ValueError(f"crop must have bottom > top and right > left, got {crop!r}")
    return top, bottom, left, right


def crop_intrinsics(K: torch.Tensor, top: int, left: int) -> torch.Tensor:
    """Intrinsics ``(..., 3, 3)`` of a crop whose top-left pixel was ``(left, top)``: ``cx -= left``, ``cy -= top``."""
    if K.shape[-2:] != (3, 3):
        raise ValueError(f"K must have shape (..., 3, 3), got {tuple(K.shape)}")
    out = K.clone()
    out[..., 0, 2] = K[..., 0, 2] - left
    out[..., 1, 2] = K[..., 1, 2] - top
    return out


def resize_image(image: np.ndarray, height: int, width: int) -> np.ndarray:
    """Resize ``(H0, W0, C)`` uint8 to ``(height, width, C)``: area averaging when shrinking, bilinear otherwise."""
    if image.shape[:2] == (height, width):
        return image
    shrinking = height * width < image.shape[0] * image.shape[1]
    return cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR)


def to_tensor(image: np.ndarray) -> torch.Tensor:
    """(H, W, 3) uint8 -> (3, H, W) float32 in [0, 1]."""
    return torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1))).float().div_(255.0)


def check_frame_ids(frame_ids: Sequence[str], allowed: Sequence[str] = ALL_FRAME_IDS) -> tuple[str, ...]:
    """Validate ``frame_ids`` and return them as a tuple starting with the target "0" (no duplicates)."""
    if isinstance(frame_ids, str) or not isinstance(frame_ids, Sequence):
        raise TypeError(f"frame_ids must be a list of strings such as ['-1', '1', 's'], got {frame_ids!r}")
    unknown = [fid for fid in frame_ids if fid not in allowed]
    if unknown:
        raise ValueError(f"frame_ids must be among {list(allowed)} for this dataset, got {unknown}")
    return tuple(dict.fromkeys(["0", *frame_ids]))


def check_size(height: int, width: int) -> None:
    for name, value in (("height", height), ("width", width)):
        if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
            raise ValueError(f"{name} must be a positive int, got {value!r}")


class OnDiskDataset(Dataset):
    """Base of the file-backed datasets: sample assembly, augmentation and ``skip_unreadable``.

    Subclasses implement ``__len__``, ``load(index) -> dict`` (a sample without augmentation, see the project's
    data sample format) and ``sample_files(index) -> list[Path]`` (every file the sample reads, for
    ``mixdepth-data check``).

    With ``skip_unreadable=True`` a sample whose files are missing or unreadable is replaced by the next readable
    one (in index order, wrapping around); ``skipped`` counts replacements in this process (each DataLoader worker
    keeps its own count) and every skip emits a warning naming the file.
    """

    height: int
    width: int
    augment: bool = False
    skip_unreadable: bool = False

    def __init__(self) -> None:
        self.skipped = 0

    def _set_common(
        self,
        what: str,
        root: str | Path,
        height: int,
        width: int,
        frame_ids: Sequence[str],
        augment: bool,
        skip_unreadable: bool,
        stride: int = 1,
    ) -> None:
        """Check and store the settings that every folder-backed dataset shares; ``what`` names the dataset in the
        error for a missing root."""
        check_size(height, width)
        if not isinstance(stride, int) or isinstance(stride, bool) or stride <= 0:
            raise ValueError(f"stride must be a positive int, got {stride!r}")
        self.root = Path(root)
        if not self.root.is_dir():
            raise FileNotFoundError(f"{what} root not found: {self.root} (set data.root=PATH)")
        self.height, self.width = height, width
        self.frame_ids = check_frame_ids(frame_ids)
        self.augment, self.skip_unreadable = augment, skip_unreadable

    def load(self, index: int) -> dict:
        raise NotImplementedError

    def sample_files(self, index: int) -> list[Path]:
        raise NotImplementedError

    def _check_index(self, index: int) -> int:
        if not isinstance(index, (int, np.integer)) or isinstance(index, bool):
            raise TypeError(f"index must be an int, got {type(index).__name__}")
        if not 0 <= index < len(self):
            raise IndexError(f"index must be in [0, {len(self)}), got {index}")
        return int(index)

    def __getitem__(self, index: int) -> dict:
        index = self._check_index(index)
        if not self.skip_unreadable:
            return self.augment_sample(self.load(index))
        first_error = None
        for offset in range(len(self)):
            candidate = (index + offset) % len(self)
            try:
                return self.augment_sample(self.load(candidate))
            except (OSError, DatasetError) as error:
                self.skipped += 1
                first_error = first_error or error
                warnings.warn(
                    f"{type(self).__name__}: skipping unreadable sample {candidate} ({error}); "
                    f"{self.skipped} skipped so far",
                    stacklevel=2,
                )
        raise DatasetError(f"{type(self).__name__}: no readable sample at all; first error: {first_error}")

    def resize(self, image: np.ndarray) -> torch.Tensor:
        """(H0, W0, 3) uint8 -> (3, height, width) float32."""
        return to_tensor(resize_image(image, self.height, self.width))

    def network_intrinsics(self, K: np.ndarray | torch.Tensor, stored_size: tuple[int, int]) -> torch.Tensor:
        """Scale (3, 3) intrinsics of an image of ``stored_size = (H0, W0)`` to the network size, float32."""
        K = torch.as_tensor(np.asarray(K, dtype=np.float64))
        return scale_intrinsics(K, stored_size, (self.height, self.width)).float()

    def augment_sample(self, sample: dict) -> dict:
        """Random flip (whole sample) and colour jitter (inputs only), each with probability 0.5, when augmenting."""
        return augment_training_sample(sample) if self.augment else sample


def stereo_transform(translation_x: float) -> torch.Tensor:
    """(4, 4) float32 ``T_src_from_tgt`` of a rectified stereo partner: identity rotation, translation ``(x, 0, 0)``.

    For a left target and the right camera as source, ``x = -baseline``.
    """
    T = torch.eye(4)
    T[0, 3] = float(translation_x)
    return T


def make_sample(
    frames: dict[str, torch.Tensor],
    K: torch.Tensor,
    index: int,
    T_stereo: torch.Tensor | None = None,
    depth_gt: np.ndarray | None = None,
    poses_gt: dict[str, torch.Tensor] | None = None,
) -> dict:
    """Assemble the project's sample dict; "inputs" starts as a shallow copy of "frames"."""
    sample = {"frames": frames, "inputs": dict(frames), "K": K, "index": index}
    if T_stereo is not None:
        sample["T_stereo"] = T_stereo
    if depth_gt is not None:
        sample["depth_gt"] = torch.from_numpy(np.ascontiguousarray(depth_gt, dtype=np.float32))[None]
    if poses_gt:
        sample["poses_gt"] = poses_gt
    return sample
