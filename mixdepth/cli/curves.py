"""``python -m mixdepth.cli.curves OUT.png RUN_DIR [RUN_DIR ...] --tag TAG``: training curves of several runs in one
plot, written as PNG and vector PDF (see :mod:`mixdepth.report.curves`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from mixdepth.report.curves import curves_figure, run_curves
from mixdepth.report.plots import save_plot


def main(argv: list[str] | None = None) -> int:
    """Parse ``argv``, draw the curves and write them; returns the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("output", help="output path; its .png and .pdf are written")
    parser.add_argument("runs", nargs="+", help="run directories (their tensorboard/ event files are read)")
    parser.add_argument("--tag", action="append", required=True, help="scalar tag; several: first one present")
    parser.add_argument("--smooth", type=int, default=1, help="moving-average window in logged points")
    args = parser.parse_args(argv)
    curves = run_curves({Path(r).name: r for r in args.runs}, args.tag, args.smooth)
    if not curves:
        print(f"none of the runs logged {args.tag}", file=sys.stderr)
        return 1
    for path in save_plot(curves_figure(curves, title=" / ".join(args.tag), y_label=args.tag[0]), args.output):
        print(path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
