"""KITTI Eigen Benchmark (KEB): the improved ground truth and the command that builds the 652-image test list.

The improved ground truth is KITTI's depth-completion ``data_depth_annotated`` archive: ``<split>/<drive>/proj_depth/
groundtruth/image_0{2,3}/<10-digit frame>.png``, uint16, depth = value / 256, 0 = invalid, at the raw image's
resolution. ``<split>`` is ``train`` or ``val`` in the archive; drives placed directly under the root work too.
The KEB test set is the Eigen test list (697 lines, Monodepth2's ``splits/eigen/test_files.txt``) restricted to the
frames that have this ground truth, which leaves 652:

    python -m mixdepth.data.kitti_benchmark --eigen-test splits/eigen/test_files.txt \
        --gt-root KITTI/data_depth_annotated --output KITTI/splits/eigen_benchmark/test_files.txt

(also ``mixdepth-data keb-list ...`` with the same options). The dataset itself is
:class:`mixdepth.data.kitti.KittiDataset` with ``ground_truth="required"`` (``data=kitti_benchmark``).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from mixdepth.data.kitti_files import GT_SUBDIRS, kitti_gt_candidates, kitti_gt_path, read_split_file

KEB_SIZE = 652

__all__ = ["GT_SUBDIRS", "KEB_SIZE", "build_benchmark_list", "kitti_gt_candidates", "kitti_gt_path", "main"]


def build_benchmark_list(eigen_test_file: str | Path, gt_root: str | Path, output: str | Path) -> tuple[int, int]:
    """Write the lines of ``eigen_test_file`` whose improved ground truth exists under ``gt_root`` to ``output``.

    Returns:
        (kept, total) line counts; a warning is printed when ``kept`` is not the standard 652.
    """
    gt_root = Path(gt_root)
    if not gt_root.is_dir():
        raise FileNotFoundError(f"ground-truth root not found: {gt_root} (the extracted data_depth_annotated)")
    entries = read_split_file(eigen_test_file)
    kept = [e for e in entries if kitti_gt_path(gt_root, e.drive, e.camera, e.frame) is not None]
    if not kept:
        raise FileNotFoundError(
            f"none of the {len(entries)} frames of {eigen_test_file} has ground truth under {gt_root} "
            f"(expected e.g. {kitti_gt_candidates(gt_root, entries[0].drive, entries[0].camera, entries[0].frame)[1]})"
        )
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    output.write_text("".join(f"{e.line}\n" for e in kept))
    return len(kept), len(entries)


def main(argv: list[str] | None = None) -> int:
    """Command line: build the KEB test list (see the module docstring)."""
    parser = argparse.ArgumentParser(description="Build the KITTI Eigen Benchmark test list (652 images).")
    parser.add_argument("--eigen-test", required=True, help="Eigen test list (splits/eigen/test_files.txt)")
    parser.add_argument("--gt-root", required=True, help="extracted data_depth_annotated folder")
    parser.add_argument("--output", required=True, help="where to write the list, e.g. SPLITS/eigen_benchmark/...")
    args = parser.parse_args(argv)
    kept, total = build_benchmark_list(args.eigen_test, args.gt_root, args.output)
    print(f"wrote {args.output}: {kept} of {total} Eigen test frames have improved ground truth")
    if kept != KEB_SIZE:
        print(f"warning: the KITTI Eigen Benchmark has {KEB_SIZE} images; is the ground truth complete?")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
