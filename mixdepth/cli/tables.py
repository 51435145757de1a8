"""``mixdepth-tables RUNS_DIR [-o tables] [--paper-reference]``: the paper's Tables 1-4 from a directory of runs,
and Table 5, Monodepth2's metric set."""

from __future__ import annotations

import argparse
import sys

from mixdepth.report.tables import MODES, generate_tables

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The command-line interface of ``mixdepth-tables``."""
    parser = argparse.ArgumentParser(
        prog="mixdepth-tables",
        description="Regenerate the paper's Tables 1-4 and Table 5 (Monodepth2's metric set), Markdown and LaTeX, "
        "from training/evaluation runs: every "
        "metrics.json next to a config.yaml or eval_config.json under RUNS_DIR, searched recursively.",
    )
    parser.add_argument("runs_dir", help="a run directory, a directory of runs, or a multirun directory")
    parser.add_argument("-o", "--output", default="tables", help="output directory (default: ./tables)")
    parser.add_argument(
        "--paper-reference", action="store_true", help="add the paper's own figures as '(paper)' reference rows"
    )
    parser.add_argument("--dataset", default=None, help="keep only runs evaluated on this dataset (e.g. kitti)")
    parser.add_argument("--encoder", default=None, help="keep only runs with this encoder (e.g. convnext_base)")
    parser.add_argument(
        "--ablation-mode",
        default="auto",
        choices=["auto", *MODES],
        help="training data of the Table 4 ablation (auto: M if present, else S, else MS)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    """Console entry point; returns the exit status (1 when the runs directory does not exist)."""
    args = build_parser().parse_args(argv)
    try:
        written = generate_tables(
            args.runs_dir,
            args.output,
            paper_reference=args.paper_reference,
            dataset=args.dataset,
            encoder=args.encoder,
            ablation_mode=args.ablation_mode,
        )
    except FileNotFoundError as error:
        print(f"mixdepth-tables: error: {error}", file=sys.stderr)
        return 1
    for group, paths in written.items():
        print(f"{group}:")
        for path in paths:
            print(f"  {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
