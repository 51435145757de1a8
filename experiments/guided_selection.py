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

``--known-from SWEEP.json`` (section 29) instead takes each mixture's chosen setting from an earlier sweep's JSON
and evaluates both splits along the trimap knob ``model.alpha_guide_known`` (:data:`KNOWN`, from the filter
everywhere to eq. 14): a trade curve over a grid fixed beforehand, from which nothing is chosen.

    python experiments/guided_selection.py logs/research/RUN [...] [--checkpoint best|last] [--output X.json]
    python experiments/guided_selection.py logs/research/RUN [...] --known-from SWEEP.json [--output X.json]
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
# The trimap knob's grid: the confidence |2 alpha - 1| from which a pixel keeps its own alpha (None: none does).
KNOWN = (None, 0.75, 0.5, 0.25, 0.1)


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


def parse_label(text: str) -> tuple[int, float]:
    """:func:`label`'s inverse: ``"r=8 eps=0.001"`` -> ``(8, 0.001)``, ``"off"`` -> :data:`OFF`."""
    if text == "off":
        return OFF
    radius, eps = (part.split("=", 1)[1] for part in text.split())
    return int(radius), float(eps)


def known_curve(run: Path, checkpoint: str, setting: tuple[int, float]) -> dict:
    """Both splits at the filter ``setting`` along :data:`KNOWN`, and with the filter off, for one mixture."""
    method = read_checkpoint(run / "checkpoints" / f"{checkpoint}.ckpt")["mixdepth"]["method"]
    if method != "MixtureMethod":
        raise SystemExit(f"{run}: --known-from needs a mixture checkpoint, got {method}")
    if setting == OFF:
        raise SystemExit(f"{run}: its sweep chose the filter off, so the knob has nothing to act on")
    points = {label(OFF): guide_options(method, *OFF)}
    points |= {f"known={k}": guide_options(method, *setting) | {"alpha_guide_known": k} for k in KNOWN}

    def evaluate(split: str, options: dict) -> dict[str, float]:
        summary = evaluate_configured(run, checkpoint, split, options, True)
        return {key: summary[key] for key in KEYS if key in summary}

    curve = {split: {name: evaluate(split, options) for name, options in points.items()} for split in ("val", "test")}
    return {"checkpoint": checkpoint, "setting": label(setting), **curve}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoint", default="best", choices=["best", "last"])
    parser.add_argument("--output", type=Path, default=None, help="JSON file for the results (must not exist)")
    parser.add_argument("--known-from", type=Path, default=None, help="an earlier sweep's JSON: the knob's curve")
    args = parser.parse_args()
    if args.output is not None and args.output.exists():
        raise SystemExit(f"{args.output} exists; choose another --output (results are never overwritten)")
    chosen = json.loads(args.known_from.read_text()) if args.known_from else None
    for run in args.runs if chosen is not None else ():
        if run.name not in chosen:
            raise SystemExit(f"{args.known_from} has no sweep of {run.name}; run the sweep first")
    results = {}
    for run in args.runs:
        if chosen is None:
            results[run.name] = sweep(run, args.checkpoint)
        else:
            results[run.name] = known_curve(run, args.checkpoint, parse_label(chosen[run.name]["chosen"]))
        print(json.dumps({run.name: results[run.name]["test"]}, indent=1), flush=True)
        if args.output:
            args.output.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
