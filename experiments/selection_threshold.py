"""Does alpha's confidence carry information? Inference with component 2 only where ``alpha >= tau``.

The paper selects component 2 where ``alpha >= 0.5`` (eq. 14). The research log (docs/results/synthetic.md,
section 2) found that the selection, not the components, fails: component 1 alone and the per-pixel oracle are far
better than the selected depth. This script re-evaluates trained mixture checkpoints with a stricter threshold
``tau``, chosen on the **validation** split only, and then reports the test split once at ``tau = 0.5`` and at the
chosen ``tau``. No training, no change to any run.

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

THRESHOLDS = (0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 0.99, 1.01)  # 1.01: component 1 everywhere


def with_threshold(system, tau: float):
    """The same model, selecting component 2 only where ``alpha >= tau`` (``model.alpha_threshold``)."""
    system.method.alpha_threshold = float(tau)
    return system


def evaluate_split(run: Path, checkpoint: str, split: str, tau: float, pointcloud: bool) -> dict[str, float]:
    system, train_cfg = load_system(run / "checkpoints" / f"{checkpoint}.ckpt", expected_method="MixtureMethod")
    data = OmegaConf.create(train_cfg["data"])
    dataset = instantiate(data.datamodule[split])
    loader = torch.utils.data.DataLoader(dataset, batch_size=int(data.batch_size), num_workers=0)
    summary, _ = evaluate_with_data_config(
        with_threshold(system, tau),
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
    parser.add_argument("--output", type=Path, default=None, help="JSON file for the results")
    args = parser.parse_args()
    results = {}
    for run in args.runs:
        val = {tau: evaluate_split(run, args.checkpoint, "val", tau, pointcloud=False)["AbsRel"] for tau in THRESHOLDS}
        chosen = min(val, key=val.get)
        test = {
            tau: evaluate_split(run, args.checkpoint, "test", tau, pointcloud=True) for tau in sorted({0.5, chosen})
        }
        keys = ("AbsRel", "EdgeEntropy", "EdgeComp", "FlyingPoints")
        results[run.name] = {
            "checkpoint": args.checkpoint,
            "val_AbsRel_by_tau": val,
            "chosen_tau": chosen,
            "test": {str(tau): {k: test[tau][k] for k in keys if k in test[tau]} for tau in test},
        }
        print(json.dumps({run.name: results[run.name]}, indent=1))
    if args.output:
        args.output.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
