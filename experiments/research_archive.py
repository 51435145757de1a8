"""Keep a research run's facts in the repository: one JSON record per run, ``docs/results/synthetic/runs/NAME.json``.

    python experiments/research_archive.py logs/research/RUN [logs/research/RUN ...] [--into DIR] [--replace]

``logs/`` is not committed (checkpoints and event files are large), so a run directory is lost with the machine
that trained it and the research log's numbers could no longer be checked. The record holds what the log quotes:
the overrides, the wall time, every test metric (``metrics.json``), every validation curve of the TensorBoard log
and the run's ``provenance.json`` (code version, packages, machine), a few kB per run.
``experiments/research_table.py`` reads records and run directories alike. An existing record is never replaced
unless ``--replace`` is given.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from research_table import load_run  # noqa: E402

ARCHIVE = Path(__file__).resolve().parents[1] / "docs" / "results" / "synthetic" / "runs"


def archive(run: Path, into: Path, replace: bool = False) -> Path:
    """Write ``into/<run name>.json`` from the run directory ``run``; return its path.

    Raises:
        FileExistsError: the record exists and ``replace`` is false.
        FileNotFoundError: ``run`` has no ``metrics.json`` (not finished).
    """
    target = into / f"{run.name}.json"
    if target.exists() and not replace:
        raise FileExistsError(f"{target} already exists (run {run}); pass --replace to overwrite it")
    record = load_run(run)
    into.mkdir(parents=True, exist_ok=True)
    target.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    return target


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="+", type=Path, help="research run directories (logs/research/NAME)")
    parser.add_argument("--into", type=Path, default=ARCHIVE, help=f"archive folder (default {ARCHIVE})")
    parser.add_argument("--replace", action="store_true", help="overwrite existing records")
    args = parser.parse_args(argv)
    for run in args.runs:
        print(archive(run, args.into, args.replace))


if __name__ == "__main__":
    main()
