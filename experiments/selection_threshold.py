"""Does alpha's confidence carry information? Inference with component 2 only where ``alpha >= tau``.

The paper selects component 2 where ``alpha >= 0.5`` (eq. 14). The research log (docs/results/synthetic.md,
section 2) found that the selection, not the components, fails: component 1 alone and the per-pixel oracle are far
better than the selected depth. This script re-evaluates trained mixture checkpoints with a stricter threshold
``tau``, chosen on the **validation** split only, and then reports the test split once at ``tau = 0.5`` and at the
chosen ``tau``. No training, no change to any run.

``--rule nearer`` sweeps ``model.nearer_threshold`` instead: the nearer component only where alpha gives it at least
``tau`` (section 26: alpha takes the foreground hypothesis too often at object outlines, section 25).

    python experiments/selection_threshold.py logs/research/long_varonly_mixture_S [...] [--checkpoint best|last]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from mixdepth.checkpoint import load_system
from mixdepth.evaluation.protocol import evaluate_with_data_config

THRESHOLDS = {
    "alpha": (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.01),  # 1.01: component 1 everywhere
    # 0.01: the nearer component everywhere, 1.01: the farther one everywhere
    "nearer": (0.01, 0.3, 0.4, 0.45, 0.5, 0.55, 0.6, 0.7, 0.9, 1.01),
}


def threshold_options(tau: float, rule: str = "alpha") -> dict[str, float | None]:
    """The inference options that select component 2 only where ``alpha >= tau`` (``model.alpha_threshold``), or
    with ``rule="nearer"`` the nearer component only where its probability is at least ``tau``
    (``model.nearer_threshold``)."""
    if rule == "alpha":
        return {"alpha_threshold": float(tau), "nearer_threshold": None}
    return {"alpha_threshold": 0.5, "nearer_threshold": float(tau)}


def evaluate_split(
    run: Path, checkpoint: str, split: str, tau: float, pointcloud: bool, rule: str = "alpha"
) -> dict[str, float]:
    """The run's metrics on ``split`` with the selection rule ``rule`` at ``tau``."""
    return evaluate_configured(run, checkpoint, split, threshold_options(tau, rule), pointcloud, "MixtureMethod")


def evaluate_configured(
    run: Path, checkpoint: str, split: str, inference: dict, pointcloud: bool, expected_method: str | None = None
) -> dict[str, float]:
    """The run's metrics on ``split`` with the method's ``inference`` options (checked as ``mixdepth-eval
    inference=...`` checks them); ``expected_method`` checks the checkpoint's method class."""
    path = run / "checkpoints" / f"{checkpoint}.ckpt"
    system, train_cfg = load_system(path, expected_method=expected_method, inference=inference)
    data = OmegaConf.create(train_cfg["data"])
    dataset = instantiate(data.datamodule[split])
    loader = torch.utils.data.DataLoader(dataset, batch_size=int(data.batch_size), num_workers=0)
    summary, _ = evaluate_with_data_config(
        system,
        loader,
        data,
        bool(train_cfg["mode"]["median_scaling"]),
        pointcloud=pointcloud,
        progress=False,
    )
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoint", default="best", choices=["best", "last"])
    parser.add_argument("--rule", default="alpha", choices=sorted(THRESHOLDS), help="which threshold to sweep")
    parser.add_argument("--output", type=Path, default=None, help="JSON file for the results")
    args = parser.parse_args()
    results = {}
    for run in args.runs:
        keys = ("AbsRel", "EdgeEntropy", "EdgeComp", "FlyingPoints")
        val_all = {
            tau: evaluate_split(run, args.checkpoint, "val", tau, pointcloud=True, rule=args.rule)
            for tau in THRESHOLDS[args.rule]
        }
        val = {tau: summary["AbsRel"] for tau, summary in val_all.items()}
        chosen = min(val, key=val.get)
        test = {
            tau: evaluate_split(run, args.checkpoint, "test", tau, pointcloud=True, rule=args.rule)
            for tau in sorted({0.5, chosen})
        }
        results[run.name] = {
            "checkpoint": args.checkpoint,
            "rule": args.rule,
            "val_AbsRel_by_tau": val,
            "val_by_tau": {str(tau): {k: summary[k] for k in keys if k in summary} for tau, summary in val_all.items()},
            "chosen_tau": chosen,
            "test": {str(tau): {k: test[tau][k] for k in keys if k in test[tau]} for tau in test},
        }
        print(json.dumps({run.name: results[run.name]}, indent=1))
    if args.output:
        args.output.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
