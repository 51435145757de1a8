"""Data-loading benchmark: KITTI-sized frames (1242x375 PNG) loaded, resized to 640x192 and augmented, in batches.

    python -m mixdepth.cli.bench_data --workers 2 --batch-size 8 --batches 10

Writes a generated KITTI raw tree (one drive, calibration with its header, split file) into a temporary folder,
serves it through :class:`mixdepth.data.kitti.KittiDataset` (mode MS: target, both neighbours and the stereo
partner, so four decoded frames per sample) and a DataLoader, and times all batches (conservatively including the
workers' start-up). The issue's target, compared by ``make bench``: one batch takes less time than one CPU
training step of the smallest encoder.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from torch.utils.data import DataLoader

from mixdepth.data.kitti import KittiDataset

__all__ = ["bench_data_loading", "write_benchmark_tree"]

_DATE, _DRIVE = "2011_09_26", "2011_09_26_drive_0001_sync"


def _calibration_text(height: int, width: int) -> str:
    fx, cx, cy = 721.5377 * width / 1242, 609.5593 * width / 1242, 172.854 * height / 375

    def row(values) -> str:
        return " ".join(f"{v:.6e}" for v in values)

    lines = ["calib_time: 09-Jan-2012 13:57:47", "corner_dist: 9.950000e-02"]
    for camera, tx in ((2, 0.06), (3, -0.4727)):
        lines.append(f"S_rect_{camera:02d}: {row([width, height])}")
        lines.append(f"P_rect_{camera:02d}: {row([fx, 0, cx, fx * tx, 0, fx, cy, 0, 0, 0, 1, 0])}")
    return "\n".join(lines) + "\n"


def write_benchmark_tree(root: Path, frames: int, height: int = 375, width: int = 1242, seed: int = 0) -> Path:
    """Write a KITTI raw tree of ``frames`` stereo frames with image-like (smooth, noisy) content; returns the split
    file listing every frame that has both neighbours."""
    rng = np.random.default_rng(seed)
    (root / _DATE).mkdir(parents=True, exist_ok=True)
    (root / _DATE / "calib_cam_to_cam.txt").write_text(_calibration_text(height, width))
    for camera in (2, 3):
        folder = root / _DATE / _DRIVE / f"image_{camera:02d}" / "data"
        folder.mkdir(parents=True, exist_ok=True)
        for frame in range(frames):
            coarse = rng.integers(0, 256, (height // 8, width // 8, 3), dtype=np.uint8)
            image = cv2.resize(coarse, (width, height), interpolation=cv2.INTER_CUBIC)
            image = np.clip(image + rng.normal(0, 4, image.shape), 0, 255).astype(np.uint8)
            cv2.imwrite(str(folder / f"{frame:010d}.png"), image)
    split = root / "train_files.txt"
    split.write_text("".join(f"{_DATE}/{_DRIVE} {f} {'lr'[f % 2]}\n" for f in range(1, frames - 1)))
    return split


def bench_data_loading(
    num_workers: int = 2,
    batch_size: int = 8,
    batches: int = 10,
    height: int = 192,
    width: int = 640,
    frame_ids: tuple[str, ...] = ("-1", "1", "s"),
) -> dict[str, float]:
    """Time loading + resizing + augmenting KITTI-sized batches.

    Returns:
        ``images_per_s`` (target images per second), ``frames_per_s`` (decoded frames per second),
        ``seconds_per_batch`` (total time over the number of batches, worker start-up included),
        ``first_batch_s`` and the settings.
    """
    if batches < 1 or num_workers < 0 or batch_size < 1:
        raise ValueError(
            f"need batches >= 1, batch_size >= 1, num_workers >= 0; got {batches}, {batch_size}, {num_workers}"
        )
    with tempfile.TemporaryDirectory(prefix="mixdepth_bench_data_") as tmp:
        split = write_benchmark_tree(Path(tmp), batch_size * batches + 2)
        dataset = KittiDataset(tmp, split, height, width, list(frame_ids), augment=True)
        loader = DataLoader(dataset, batch_size=batch_size, shuffle=True, drop_last=True, num_workers=num_workers)
        start = time.perf_counter()
        arrivals = []
        for _batch in loader:
            arrivals.append(time.perf_counter() - start)
    # Workers prefetch, so gaps between single batches mean little; the total time per batch (worker start-up
    # included, hence conservative) is the throughput a training loop would see if it never waited on anything else.
    seconds = arrivals[-1] / len(arrivals)
    result = {
        "num_workers": num_workers,
        "batch_size": batch_size,
        "height": height,
        "width": width,
        "seconds_per_batch": seconds,
        "first_batch_s": arrivals[0],
        "images_per_s": batch_size / seconds,
        "frames_per_s": batch_size * len(dataset.frame_ids) / seconds,
    }
    print(
        f"data loading ({num_workers} workers, batch {batch_size}, 1242x375 PNG -> {width}x{height}, "
        f"frames {list(dataset.frame_ids)}): {seconds:.3f} s/batch, {result['images_per_s']:.1f} images/s, "
        f"{result['frames_per_s']:.1f} frames/s"
    )
    return result


def main(argv: list[str] | None = None) -> int:
    """Command line wrapper of :func:`bench_data_loading`."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--batch-size", type=int, default=8)
    parser.add_argument("--batches", type=int, default=10)
    args = parser.parse_args(argv)
    bench_data_loading(args.workers, args.batch_size, args.batches)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
