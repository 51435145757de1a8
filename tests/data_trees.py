"""Tiny dataset trees in the real on-disk formats, written by the tests (independently of the loaders' code).

Images are smooth analytic textures ``f(x, y)`` (a few sinusoids per channel), so a stereo partner consistent with a
constant depth ``Z`` is exactly ``right(x, y) = f(x + d, y)`` with disparity ``d = fx * baseline / Z`` pixels, and
it survives resizing.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from mixdepth.core.photometric import photometric_error
from mixdepth.core.propagation import warp

KITTI_DATE = "2011_09_26"
KITTI_DRIVE = "2011_09_26_drive_0001_sync"
KITTI_FOLDER = f"{KITTI_DATE}/{KITTI_DRIVE}"


def texture(height: int, width: int, shift: float = 0.0, seed: int = 0) -> np.ndarray:
    """(H, W, 3) uint8 smooth texture sampled at ``x + shift`` (periods 9-40 px, so resizing keeps it)."""
    rng = np.random.default_rng(seed)
    y, x = np.mgrid[0:height, 0:width].astype(np.float64)
    x = x + shift
    image = np.zeros((height, width, 3))
    for channel in range(3):
        for _ in range(4):
            period_x, period_y = rng.uniform(9, 40), rng.uniform(9, 40)
            phase = rng.uniform(0, 2 * np.pi)
            image[..., channel] += np.sin(2 * np.pi * (x / period_x + y / period_y) + phase)
    image = 127.5 + 30.0 * image
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def write_rgb(path: Path, image: np.ndarray) -> None:
    """Write an RGB uint8 image (PNG or JPEG by suffix)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), image[:, :, ::-1]), path


def write_depth_png(path: Path, depth_m: np.ndarray, scale: float) -> None:
    """Write a uint16 depth PNG with value = depth * scale."""
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.round(depth_m * scale).astype(np.uint16)), path


# ----------------------------------------------------------------------------------------------------------- KITTI
@dataclass
class KittiTree:
    root: Path
    height: int
    width: int
    fx: float
    cx: float
    cy: float
    baseline: float  # x2 - x3, exact by construction
    depth: float
    disparity: float  # fx * baseline / depth, pixels of the stored images
    frames: list[int]
    gt_frames: list[int]


def _e(values) -> str:
    return " ".join(f"{v:.6e}" for v in np.ravel(values))


def kitti_calib_text(fx, fy, cx, cy, width, height, offsets) -> str:
    """A calib_cam_to_cam.txt as KITTI writes it; ``offsets[c]`` = (tx, ty, tz) of camera c (K^-1 P[:, 3])."""
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for camera in range(4):
        P = np.hstack([K, (K @ np.asarray(offsets[camera]))[:, None]])
        lines += [
            f"S_{camera:02d}: {_e([1.392e3, 5.12e2])}",
            f"K_{camera:02d}: {_e(K)}",
            f"D_{camera:02d}: {_e([-0.37, 0.20, 0.0022, 0.0014, -0.072])}",
            f"R_{camera:02d}: {_e(np.eye(3))}",
            f"T_{camera:02d}: {_e(offsets[camera])}",
            f"S_rect_{camera:02d}: {_e([width, height])}",
            f"R_rect_{camera:02d}: {_e(np.eye(3))}",
            f"P_rect_{camera:02d}: {_e(P)}",
        ]
    return "\n".join(lines) + "\n"


def write_kitti_tree(
    root: Path,
    height: int = 64,
    width: int = 208,
    frames: range = range(8),
    gt_frames: tuple[int, ...] = (1, 2, 3, 5),
    depth: float = 5.0,
    suffix: str = ".png",
) -> KittiTree:
    """A KITTI raw tree with one drive, stereo frames consistent with a constant depth, improved ground truth
    (under ``data_depth_annotated/train``) and split files under ``splits/``."""
    fx, fy, cx, cy = 120.0, 120.0, 101.3, 31.7
    # Realistic rectified offsets: camera 2 ~6 cm left of camera 0, camera 3 ~47 cm right of it.
    offsets = {0: (0, 0, 0), 1: (-0.537, 0.0, 0.0), 2: (0.0599, -0.0004, 0.0027), 3: (-0.4727, 0.0019, 0.0027)}
    baseline = offsets[2][0] - offsets[3][0]
    disparity = fx * baseline / depth
    date_dir = root / KITTI_DATE
    date_dir.mkdir(parents=True, exist_ok=True)
    (date_dir / "calib_cam_to_cam.txt").write_text(kitti_calib_text(fx, fy, cx, cy, width, height, offsets))
    for frame in frames:
        drive_dir = date_dir / KITTI_DRIVE
        write_rgb(drive_dir / "image_02" / "data" / f"{frame:010d}{suffix}", texture(height, width, 0.0, seed=frame))
        right = texture(height, width, disparity, seed=frame)
        write_rgb(drive_dir / "image_03" / "data" / f"{frame:010d}{suffix}", right)
    gt_dir = root / "data_depth_annotated" / "train" / KITTI_DRIVE / "proj_depth" / "groundtruth"
    rng = np.random.default_rng(0)
    for frame in gt_frames:
        for camera in (2, 3):
            sparse = np.where(rng.random((height, width)) < 0.3, depth + rng.uniform(0, 20, (height, width)), 0.0)
            write_depth_png(gt_dir / f"image_{camera:02d}" / f"{frame:010d}.png", sparse, 256.0)
    inner = [f for f in frames if f - 1 in frames and f + 1 in frames]
    splits = root / "splits"
    write_split(splits / "eigen_zhou" / "train_files.txt", [(f, side) for f in inner for side in "lr"])
    write_split(splits / "eigen_zhou" / "val_files.txt", [(f, "l") for f in inner])
    write_split(splits / "eigen" / "test_files.txt", [(f, "l") for f in frames])
    return KittiTree(root, height, width, fx, cx, cy, baseline, depth, disparity, list(frames), list(gt_frames))


def write_split(path: Path, samples: list[tuple[int, str]], folder: str = KITTI_FOLDER) -> None:
    """Monodepth2-format split lines ``<date>/<drive> <frame> <l|r>`` (frames zero-padded as in eigen/)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{folder} {frame:010d} {side}\n" for frame, side in samples))


# ---------------------------------------------------------------------------------------------------------- folder
@dataclass
class FolderTree:
    root: Path
    fx: float
    fy: float
    cx: float
    cy: float
    baseline: float
    depth: float
    disparity: float
    sequences: list[str]


def write_folder_tree(
    root: Path,
    height: int = 48,
    width: int = 128,
    sequences: dict[str, int] | None = None,
    depth: float = 4.0,
    with_depth: bool = True,
    per_sequence_calib: str | None = None,
) -> FolderTree:
    """ROOT/calib.yaml and ROOT/<seq>/{left,right,depth}/ with ``sequences`` = {name: number of frames}."""
    sequences = sequences or {"seq_a": 5, "seq_b": 4}
    fx, fy, cx, cy, baseline = 100.0, 101.0, 63.2, 23.9, 0.3
    disparity = fx * baseline / depth
    root.mkdir(parents=True, exist_ok=True)
    (root / "calib.yaml").write_text(
        f"# camera of the stored {width}x{height} images\n"
        f"fx: {fx}\nfy: {fy}\ncx: {cx}\ncy: {cy}\nbaseline: {baseline}\n"
    )
    for s_index, (name, count) in enumerate(sequences.items()):
        for i in range(count):
            seed = 100 * s_index + i
            write_rgb(root / name / "left" / f"frame_{i:04d}.png", texture(height, width, 0.0, seed))
            write_rgb(root / name / "right" / f"frame_{i:04d}.png", texture(height, width, disparity, seed))
            if with_depth:
                gt = np.full((height, width), depth, dtype=np.float32)
                gt[0, 0] = np.nan  # non-finite = invalid
                (root / name / "depth").mkdir(parents=True, exist_ok=True)
                if i % 2:
                    np.save(root / name / "depth" / f"frame_{i:04d}.npy", gt)
                else:
                    write_depth_png(root / name / "depth" / f"frame_{i:04d}.png", np.nan_to_num(gt), 256.0)
    if per_sequence_calib is not None:
        name = next(iter(sequences))
        (root / name / "calib.yaml").write_text(per_sequence_calib)
    return FolderTree(root, fx, fy, cx, cy, baseline, depth, disparity, list(sequences))


# --------------------------------------------------------------------------------------------------------- VKITTI2
VKITTI_BASELINE = 0.532725


def write_vkitti2_tree(
    root: Path,
    scenes: tuple[str, ...] = ("Scene01", "Scene20"),
    variations: tuple[str, ...] = ("clone",),
    frames: int = 4,
    height: int = 48,
    width: int = 160,
    depth: float = 6.0,
) -> dict:
    """vkitti_2.0.3_{rgb,depth,textgt} for the given scenes; the car drives 0.8 m forward per frame."""
    fx, fy, cx, cy = 93.5, 93.5, 79.5, 24.0
    for scene in scenes:
        for variation in variations:
            text = root / "vkitti_2.0.3_textgt" / scene / variation
            text.mkdir(parents=True, exist_ok=True)
            intrinsic = ["frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]"]
            extrinsic = ["frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1"]
            for frame in range(frames):
                for camera in (0, 1):
                    intrinsic.append(f"{frame} {camera} {fx:g} {fy:g} {cx:g} {cy:g}")
                    # World-to-camera: the camera sits at x = camera * baseline, z = 0.8 * frame.
                    E = np.eye(4)
                    E[0, 3] = -camera * VKITTI_BASELINE
                    E[2, 3] = -0.8 * frame
                    extrinsic.append(f"{frame} {camera} " + " ".join(f"{v:g}" for v in E.ravel()))
                    disparity = camera * fx * VKITTI_BASELINE / depth
                    rgb = texture(height, width, disparity, seed=frame)
                    frames_dir = f"{scene}/{variation}/frames"
                    name = f"Camera_{camera}/rgb_{frame:05d}.jpg"
                    write_rgb(root / "vkitti_2.0.3_rgb" / frames_dir / "rgb" / name, rgb)
                    gt = np.full((height, width), depth)
                    gt[:4] = 655.35  # sky
                    write_depth_png(
                        root / "vkitti_2.0.3_depth" / frames_dir / "depth" / f"Camera_{camera}/depth_{frame:05d}.png",
                        gt,
                        100.0,
                    )
            (text / "intrinsic.txt").write_text("\n".join(intrinsic) + "\n")
            (text / "extrinsic.txt").write_text("\n".join(extrinsic) + "\n")
    return {"fx": fx, "fy": fy, "cx": cx, "cy": cy, "height": height, "width": width, "depth": depth}


# ------------------------------------------------------------------------------------------------------------- NYU
def write_nyu_labeled(
    root: Path, count: int = 6, train: tuple[int, ...] = (1, 2, 4), test: tuple[int, ...] = (3, 5, 6)
):
    """nyu_depth_v2_labeled.mat (HDF5, axes as h5py reads MATLAB's) and splits.mat (MATLAB v5, 1-based)."""
    import h5py
    import scipy.io

    root.mkdir(parents=True, exist_ok=True)
    images = np.stack([texture(480, 640, 0.0, seed=i).transpose(2, 1, 0) for i in range(count)])  # (N, 3, 640, 480)
    depths = np.stack([np.full((640, 480), 1.0 + i, dtype=np.float64) for i in range(count)])  # (N, 640, 480)
    with h5py.File(root / "nyu_depth_v2_labeled.mat", "w") as handle:
        handle.create_dataset("images", data=images)
        handle.create_dataset("depths", data=depths)
    scipy.io.savemat(
        root / "splits.mat",
        {
            "trainNdxs": np.array(train, dtype=np.float64)[:, None],
            "testNdxs": np.array(test, dtype=np.float64)[:, None],
        },
    )
    return images, depths


def write_nyu_frames(root: Path, scenes: dict[str, int] | None = None, split: str = "train") -> None:
    """Per-frame h5 files root/<split>/<scene>/<NNNNN>.h5 with rgb (3, 480, 640) uint8 and depth (480, 640)."""
    import h5py

    for s_index, (scene, count) in enumerate((scenes or {"bedroom_0001": 3, "kitchen_0002": 3}).items()):
        folder = root / split / scene
        folder.mkdir(parents=True, exist_ok=True)
        for i in range(count):
            with h5py.File(folder / f"{i:05d}.h5", "w") as handle:
                handle.create_dataset("rgb", data=texture(480, 640, 0.0, seed=10 * s_index + i).transpose(2, 0, 1))
                handle.create_dataset("depth", data=np.full((480, 640), 2.0 + i, dtype=np.float32))


def stereo_alignment_errors(sample: dict, depth: float) -> tuple[float, float, float]:
    """Median photometric error of the stereo partner warped at the constant true ``depth`` with the sample's
    ``T_stereo``, the same with the baseline's sign flipped, and the fraction of valid warped pixels."""
    target, source = sample["frames"]["0"][None], sample["frames"]["s"][None]
    K, T = sample["K"][None], sample["T_stereo"][None]
    disp = torch.full((1, 1, *target.shape[-2:]), 1.0 / depth)
    warped, valid = warp(source, disp, K, T)
    wrong_T = T.clone()
    wrong_T[:, 0, 3] *= -1
    wrong, wrong_valid = warp(source, disp, K, wrong_T)
    error = photometric_error(warped, target)[valid].median()
    wrong_error = photometric_error(wrong, target)[wrong_valid].median()
    return float(error), float(wrong_error), float(valid.float().mean())
