"""``mixdepth-data``: check a dataset tree before training, and build the KITTI Eigen Benchmark list.

    mixdepth-data check data=kitti data.root=/data/kitti mode=MS [--split train --split test] [--no-decode]
    mixdepth-data synth-folder --output DIR [--world-scale 0.2]   (mixdepth.data.synthetic_folder)
    mixdepth-data keb-list --eigen-test splits/eigen/test_files.txt --gt-root GT --output SPLITS/eigen_benchmark/...

``check`` composes the training config from the same Hydra overrides as ``mixdepth-train`` (so the mode decides
which frames each training sample needs), builds every split that the data config defines, lists the files all its
samples read, and checks that each exists and is readable (images: container and checksums via PIL). It prints,
per split, what the split needs, then counts and the first offending paths; the exit code is 1 when a selected
split cannot be built or any file is missing or unreadable, 0 otherwise. It then reports the depth range the models
will use and, where ground truth or a stereo pair exists, whether the data agrees (a warning, not an error; see
:mod:`mixdepth.cli.depth_range_check`). Nothing is trained.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig

from mixdepth.cli.depth_range_check import depth_range_report
from mixdepth.config import compose_config
from mixdepth.data.checks import PreflightError, check_sample, load_first
from mixdepth.data.images import check_readable

__all__ = ["SplitReport", "check_data", "check_dataset", "main"]

SPLITS = ("train", "val", "test")


@dataclass
class SplitReport:
    """What one split needs and what is wrong with it."""

    split: str
    dataset: str = ""
    samples: int = 0
    frame_ids: list[str] = field(default_factory=list)
    files: int = 0
    missing: list[str] = field(default_factory=list)
    unreadable: list[tuple[str, str]] = field(default_factory=list)
    bad_samples: int = 0
    # What the training pre-flight finds in the first sample (mixdepth.data.checks).
    sample_problems: list[str] = field(default_factory=list)
    error: str | None = None
    # The dataset that was checked, for later checks of the same run (the depth-range report); not reported.
    built: Any = field(default=None, repr=False, compare=False)

    @property
    def ok(self) -> bool:
        return self.error is None and not self.missing and not self.unreadable and not self.sample_problems


def check_dataset(dataset: Any, split: str = "", decode: bool = True) -> SplitReport:
    """Check every file of every sample of ``dataset`` (an on-disk dataset with ``sample_files``)."""
    report = SplitReport(split=split, dataset=repr(dataset), samples=len(dataset))
    report.frame_ids = list(getattr(dataset, "frame_ids", []))
    status: dict[Path, str | None] = {}
    for index in range(len(dataset)):
        bad = False
        for path in dataset.sample_files(index):
            if path not in status:
                status[path] = check_readable(path) if decode else (None if path.is_file() else "missing")
                if status[path] == "missing":
                    report.missing.append(str(path))
                elif status[path] is not None:
                    report.unreadable.append((str(path), status[path]))
            bad = bad or status[path] is not None
        report.bad_samples += bad
    report.files = len(status)
    return report


def check_data(cfg: DictConfig, splits: list[str] | None = None, decode: bool = True) -> list[SplitReport]:
    """Build and check the selected splits (default: every split the data config defines)."""
    reports = []
    nodes = cfg.data.datamodule
    for split in splits or [s for s in SPLITS if nodes.get(s) is not None]:
        node = nodes.get(split)
        if node is None:
            reports.append(
                SplitReport(split=split, error=f"data config {cfg.data.get('name', '')!r} has no {split} split")
            )
            continue
        try:
            dataset = instantiate(node)
        except Exception as error:  # Hydra wraps the dataset's own error; report the original message
            cause = error.__cause__ or error
            reports.append(SplitReport(split=split, error=f"{type(cause).__name__}: {cause}"))
            continue
        report = check_dataset(dataset, split, decode)
        if report.ok and decode:  # the training pre-flight's checks of the first sample
            try:
                sample = load_first(dataset, split)
                size = (cfg.data.height, cfg.data.width)
                report.sample_problems = check_sample(sample, size, needs_depth=split != "train")
            except PreflightError as error:
                report.sample_problems = [str(error)]
        report.built = dataset
        reports.append(report)
    return reports


def format_report(report: SplitReport, max_listed: int = 5) -> str:
    """Human-readable summary of one split."""
    if report.error is not None:
        return f"[{report.split}] cannot build the dataset: {report.error}"
    lines = [
        f"[{report.split}] {report.samples} samples, frames {report.frame_ids}, {report.files} files",
        f"  {report.dataset}",
        f"  missing: {len(report.missing)}, unreadable: {len(report.unreadable)}, "
        f"samples affected: {report.bad_samples}",
    ]
    lines += [f"  missing    {path}" for path in report.missing[:max_listed]]
    lines += [f"  unreadable {path}: {reason}" for path, reason in report.unreadable[:max_listed]]
    lines += [f"  first sample: {problem}" for problem in report.sample_problems]
    hidden = max(0, len(report.missing) - max_listed) + max(0, len(report.unreadable) - max_listed)
    if hidden:
        lines.append(f"  ... and {hidden} more")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Console entry point ``mixdepth-data {check,keb-list} ...``; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "keb-list":
        from mixdepth.data.kitti_benchmark import main as keb_main

        return keb_main(argv[1:])
    if argv and argv[0] == "synth-folder":
        from mixdepth.data.synthetic_folder import main as synth_main

        return synth_main(argv[1:])
    if argv and argv[0] == "check":
        argv = argv[1:]
    parser = argparse.ArgumentParser(
        prog="mixdepth-data check", description="Check a dataset tree for what the selected splits and mode need."
    )
    parser.add_argument("--split", action="append", choices=SPLITS, help="split to check (repeatable; default all)")
    parser.add_argument("--no-decode", action="store_true", help="only check that files exist")
    parser.add_argument("--max-listed", type=int, default=5, help="offending paths listed per kind")
    parser.add_argument("overrides", nargs="*", help="Hydra overrides, e.g. data=kitti data.root=PATH mode=MS")
    args = parser.parse_args(argv)
    cfg = compose_config("train", args.overrides)
    print(f"mode {cfg.mode.name}: sources {list(cfg.mode.source_ids)} (training samples need these besides '0')")
    reports = check_data(cfg, args.split, decode=not args.no_decode)
    for report in reports:
        print(format_report(report, args.max_listed))
    ok = all(r.ok for r in reports)
    if ok:
        lines, _ = depth_range_report(cfg, built={r.split: r.built for r in reports if r.built is not None})
        print("\n".join(lines))
    print("OK: every file the selected splits need is present and readable" if ok else "PROBLEMS FOUND")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
