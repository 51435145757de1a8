"""One Markdown row per research run (experiments/research_runs.sh): test metrics, mixture diagnostics, stability.

    python experiments/research_table.py logs/research/RUN [logs/research/RUN ...]
    python experiments/research_table.py docs/results/synthetic/runs/RUN.json ...   # the committed archive
    python experiments/research_table.py --fifths train/loss/alpha RUN ...   # first and last fifth of a curve

A run is either its run directory or its archive record (``experiments/research_archive.py``), which keeps the
same facts after the run directory is gone. Stability is the validation AbsRel curve: ``best`` (lowest) and
``worst after best / best`` (the stable-mixture issue asks for at most 1.15).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from mixdepth.cli.reproduce_plan import stability
from mixdepth.report.curves import read_scalars

COLUMNS = ("AbsRel", "RMSE", "EdgeEntropy", "EdgeComp", "FlyingPoints", "ComponentSplit", "OracleFlyingPoints")


def _is_loss_curve(tag: str) -> bool:
    return tag == "train/loss" or tag.startswith("train/loss/")


def run_curves(run: Path) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """A run directory's ``val/`` curves (one value per validation) and its training loss curves (``train/loss``
    and its terms, one value per logged step), from one read of its TensorBoard log."""
    scalars = read_scalars(run / "tensorboard")
    values = {tag: [float(v) for v in scalars[tag][1]] for tag in sorted(scalars)}
    validation = {tag: curve for tag, curve in values.items() if tag.startswith("val/")}
    return validation, {tag: curve for tag, curve in values.items() if _is_loss_curve(tag)}


def first_and_last_fifth(values: list[float]) -> tuple[float, float]:
    """Means of the first and the last fifth of a curve (at least one value each), e.g. how far ``L_alpha`` moved.

    Raises:
        ValueError: an empty curve.
    """
    if not values:
        raise ValueError("an empty curve has no fifths")
    fifth = max(1, len(values) // 5)
    return sum(values[:fifth]) / fifth, sum(values[-fifth:]) / fifth


def _text(path: Path) -> str | None:
    return path.read_text().strip() if path.is_file() else None


def load_run(path: Path) -> dict[str, Any]:
    """A research run as one record: name, overrides, wall seconds, test metrics, validation curves, provenance.

    Raises:
        FileNotFoundError: ``path`` is neither an archive record nor a run directory with ``metrics.json``.
    """
    if path.suffix == ".json" and path.is_file():
        return json.loads(path.read_text())
    if not (path / "metrics.json").is_file():
        raise FileNotFoundError(f"{path}: no metrics.json (not a finished research run) and not an archive record")
    wall = _text(path / "wall_seconds.txt")
    provenance = _text(path / "provenance.json")
    validation, training = run_curves(path)
    return {
        "name": path.name,
        "overrides": _text(path / "overrides.txt") or "",
        "wall_seconds": int(wall) if wall and wall.isdigit() else None,
        "metrics": json.loads((path / "metrics.json").read_text()),
        "validation": validation,
        "training": training,
        "provenance": json.loads(provenance) if provenance else None,
    }


def row(record: dict[str, Any]) -> str:
    metrics = record["metrics"]
    curve = record["validation"].get("val/AbsRel", [])
    after = stability(curve) if curve else float("nan")
    wall = record.get("wall_seconds")
    cells = [f"{metrics[k]:.3f}" if isinstance(metrics.get(k), float) else "-" for k in COLUMNS]
    curve_text = ", ".join(f"{v:.1f}" for v in curve)
    return (
        f"| {record['name']} | `{record['overrides']}` | " + " | ".join(cells)
        + f" | {curve_text} | {after:.2f} | {wall if wall is not None else '?'} |"
    )  # fmt: skip


def main(argv: list[str]) -> None:
    fifths = None
    if argv[:1] == ["--fifths"]:  # e.g. --fifths train/loss/alpha: first and last fifth of a training curve
        fifths, argv = argv[1], argv[2:]
    records = [
        load_run(Path(name)) for name in argv if name.endswith(".json") or (Path(name) / "metrics.json").is_file()
    ]
    if fifths is not None:
        print(f"| run | {fifths}, first fifth | last fifth |\n|---|---|---|")
        for record in records:
            curve = record.get("training", {}).get(fifths, [])
            first, last = first_and_last_fifth(curve) if curve else (float("nan"), float("nan"))
            print(f"| {record['name']} | {first:.3f} | {last:.3f} |")
        return
    print("| run | overrides | " + " | ".join(COLUMNS) + " | val AbsRel per epoch | worst after best / best | s |")
    print("|" + "---|" * (len(COLUMNS) + 5))
    for record in records:
        print(row(record))


if __name__ == "__main__":
    main(sys.argv[1:])
