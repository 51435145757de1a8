"""Figures of the research log in docs/results/synthetic.md, from the runs under logs/research/.

    python experiments/research_figures.py OUT_DIR

Writes (PNG and PDF): the validation AbsRel of the 1200-step runs, and what the mixture's components and alpha do
while a run diverges (each component alone, the per-pixel oracle, the selected depth, alpha's agreement with the
oracle).
"""

from __future__ import annotations

import sys
from pathlib import Path

from mixdepth.report.curves import curves_figure, read_scalars, run_curves
from mixdepth.report.plots import save_plot

RESEARCH = Path("logs/research")
LONG_RUNS = {
    "baseline": "long_baseline_S",
    "mixture (data range)": "long_mixture_S",
    "+ variance_only": "long_varonly_mixture_S",
    "+ alpha_weight=1": "long_alpha1_mixture_S",
}


def component_curves(run: Path) -> dict:
    scalars = read_scalars(run)
    percent = {
        "selected": ("val/AbsRel", 1.0),
        "comp. 1 alone": ("val/AbsRel_component1", 100.0),
        "comp. 2 alone": ("val/AbsRel_component2", 100.0),
        "oracle": ("val/AbsRel_oracle", 100.0),
        "alpha = oracle (%)": ("val/OracleAgreement", 100.0),
    }
    return {
        label: (scalars[tag][0], scalars[tag][1] * factor) for label, (tag, factor) in percent.items() if tag in scalars
    }


def main(out: str) -> None:
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    runs = {label: RESEARCH / name for label, name in LONG_RUNS.items() if (RESEARCH / name / "tensorboard").is_dir()}
    figure = curves_figure(
        run_curves(runs, ["val/AbsRel"]), title="S, 1200 steps", y_label="validation AbsRel (%)", width=1100
    )
    save_plot(figure, out_dir / "research_long_val_AbsRel.png")
    for label, run in runs.items():
        if label == "baseline":
            continue
        curves = component_curves(run)
        if not curves:
            continue
        figure = curves_figure(curves, title=f"{run.name}", y_label="AbsRel or agreement (%)", width=1100)
        save_plot(figure, out_dir / f"research_components_{run.name}.png")


if __name__ == "__main__":
    main(sys.argv[1])
