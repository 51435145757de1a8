"""Alpha through a colour-guided filter before eq. 14, and the baseline's disparity through the same filter.

Research log section 28 (docs/results/synthetic.md). Alpha's 0.5 crossing sits a pixel or so off the object
outlines (sections 25-27) while the components hold sharp hypotheses on both sides: a coarse matte. A guided
filter under the input image (He et al. 2010; ``model.alpha_guide_radius`` / ``alpha_guide_eps``) is what matting
uses to snap such a matte to the image's edges. The same filter on the baseline's disparity
(``model.disp_guide_radius`` / ``disp_guide_eps``) is the control: what the filter does without a choice between
hypotheses.

For every run (mixture or baseline, read from its checkpoint) the grid of ``(radius, eps)`` is evaluated on the
**validation** split, the setting with the lowest validation AbsRel is chosen, and the test split is read once
with the filter off and once with the chosen setting. No training, no change to any run.

    python experiments/guided_selection.py logs/research/RUN [...] [--checkpoint best|last] [--output X.json]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from selection_threshold import evaluate_configured

from mixdepth.checkpoint import read_checkpoint

RADII = (1, 2, 4, 8, 16)
EPSILONS = (1e-4, 1e-3, 1e-2)
KEYS = ("AbsRel", "RMSE", "EdgeEntropy", "EdgeComp", "FlyingPoints", "ComponentSplit")
OFF = (0, EPSILONS[1])


def guide_options(method: str, radius: int, eps: float) -> dict[str, float]:
    """The inference options of the filter at ``(radius, eps)`` for a checkpoint's ``method`` class name: alpha's
    for a mixture, the disparity's for the baseline (radius 0: off)."""
    prefix = "alpha_guide" if method == "MixtureMethod" else "disp_guide"
    return {f"{prefix}_radius": int(radius), f"{prefix}_eps": float(eps)}


def label(setting: tuple[int, float]) -> str:
    """``"r=4 eps=0.001"``, or ``"off"`` for radius 0."""
    radius, eps = setting
    return "off" if radius == 0 else f"r={radius} eps={eps:g}"


def sweep(run: Path, checkpoint: str) -> dict:
    """The validation grid, the chosen setting and the test split at off and chosen, for one run."""

    method = read_checkpoint(run / "checkpoints" / f"{checkpoint}.ckpt")["mixdepth"]["method"]

    def evaluate(split: str, setting: tuple[int, float]) -> dict[str, float]:
        summary = evaluate_configured(run, checkpoint, split, guide_options(method, *setting), True)
        return {key: summary[key] for key in KEYS if key in summary}

    settings = [OFF, *((radius, eps) for radius in RADII for eps in EPSILONS)]
    val = {setting: evaluate("val", setting) for setting in settings}
    chosen = min(val, key=lambda setting: val[setting]["AbsRel"])
    test = {setting: evaluate("test", setting) for setting in dict.fromkeys([OFF, chosen])}
    return {
        "checkpoint": checkpoint,
        "val": {label(setting): summary for setting, summary in val.items()},
        "chosen": label(chosen),
        "test": {label(setting): summary for setting, summary in test.items()},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoint", default="best", choices=["best", "last"])
    parser.add_argument("--output", type=Path, default=None, help="JSON file for the results (must not exist)")
    args = parser.parse_args()
    if args.output is not None and args.output.exists():
        raise SystemExit(f"{args.output} exists; choose another --output (results are never overwritten)")
    results = {}
    for run in args.runs:
        results[run.name] = sweep(run, args.checkpoint)
        print(json.dumps({run.name: {k: results[run.name][k] for k in ("chosen", "test")}}, indent=1), flush=True)
        if args.output:
            args.output.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
