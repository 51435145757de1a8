"""One Markdown row per research run (experiments/research_runs.sh): test metrics, mixture diagnostics, stability.

    python experiments/research_table.py logs/research/RUN [logs/research/RUN ...]

Stability is the validation AbsRel curve: ``best`` (lowest) and ``worst after best / best`` (the stable-mixture
issue asks for at most 1.15).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

COLUMNS = ("AbsRel", "RMSE", "EdgeEntropy", "EdgeComp", "FlyingPoints", "ComponentSplit", "OracleFlyingPoints")


def validation_curve(run: Path, tag: str = "val/AbsRel") -> list[float]:
    events = EventAccumulator(str(run / "tensorboard"), size_guidance={"scalars": 0})
    events.Reload()
    if tag not in events.Tags()["scalars"]:
        return []
    return [event.value for event in events.Scalars(tag)]


def row(run: Path) -> str:
    metrics = json.loads((run / "metrics.json").read_text())
    curve = validation_curve(run)
    best = min(curve) if curve else float("nan")
    after = max(curve[curve.index(best) :]) / best if curve else float("nan")
    wall = (run / "wall_seconds.txt").read_text().strip() if (run / "wall_seconds.txt").is_file() else "?"
    cells = [f"{metrics[k]:.3f}" if isinstance(metrics.get(k), float) else "-" for k in COLUMNS]
    overrides = (run / "overrides.txt").read_text().strip() if (run / "overrides.txt").is_file() else ""
    curve_text = ", ".join(f"{v:.1f}" for v in curve)
    return f"| {run.name} | `{overrides}` | " + " | ".join(cells) + f" | {curve_text} | {after:.2f} | {wall} |"


def main(argv: list[str]) -> None:
    print("| run | overrides | " + " | ".join(COLUMNS) + " | val AbsRel per epoch | worst after best / best | s |")
    print("|" + "---|" * (len(COLUMNS) + 5))
    for name in argv:
        run = Path(name)
        if (run / "metrics.json").is_file():
            print(row(run))


if __name__ == "__main__":
    main(sys.argv[1:])
