"""One Markdown row per research run (experiments/research_runs.sh): test metrics, mixture diagnostics, stability.

    python experiments/research_table.py logs/research/RUN [logs/research/RUN ...]
    python experiments/research_table.py docs/results/synthetic/runs/RUN.json ...   # the committed archive

A run is either its run directory or its archive record (``experiments/research_archive.py``), which keeps the
same facts after the run directory is gone. Stability is the validation AbsRel curve: ``best`` (lowest) and
``worst after best / best`` (the stable-mixture issue asks for at most 1.15).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

COLUMNS = ("AbsRel", "RMSE", "EdgeEntropy", "EdgeComp", "FlyingPoints", "ComponentSplit", "OracleFlyingPoints")


def validation_curves(run: Path) -> dict[str, list[float]]:
    """Every ``val/`` scalar of a run directory's TensorBoard log, one value per validation."""
    events = EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    tags = [tag for tag in events.Tags()["scalars"] if tag.startswith("val/")]
    return {tag: [event.value for event in events.Scalars(tag)] for tag in sorted(tags)}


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
    return {
        "name": path.name,
        "overrides": _text(path / "overrides.txt") or "",
        "wall_seconds": int(wall) if wall and wall.isdigit() else None,
        "metrics": json.loads((path / "metrics.json").read_text()),
        "validation": validation_curves(path),
        "provenance": json.loads(provenance) if provenance else None,
    }


def stability(curve: list[float]) -> tuple[float, float]:
    """(best, worst after best / best) of a validation curve; NaNs for an empty one."""
    if not curve:
        return float("nan"), float("nan")
    best = min(curve)
    return best, max(curve[curve.index(best) :]) / best


def row(record: dict[str, Any]) -> str:
    metrics = record["metrics"]
    curve = record["validation"].get("val/AbsRel", [])
    _, after = stability(curve)
    wall = record.get("wall_seconds")
    cells = [f"{metrics[k]:.3f}" if isinstance(metrics.get(k), float) else "-" for k in COLUMNS]
    curve_text = ", ".join(f"{v:.1f}" for v in curve)
    return (
        f"| {record['name']} | `{record['overrides']}` | " + " | ".join(cells)
        + f" | {curve_text} | {after:.2f} | {wall if wall is not None else '?'} |"
    )  # fmt: skip


def main(argv: list[str]) -> None:
    print("| run | overrides | " + " | ".join(COLUMNS) + " | val AbsRel per epoch | worst after best / best | s |")
    print("|" + "---|" * (len(COLUMNS) + 5))
    for name in argv:
        path = Path(name)
        if path.suffix == ".json" or (path / "metrics.json").is_file():
            print(row(load_run(path)))


if __name__ == "__main__":
    main(sys.argv[1:])
