"""``make reproduce-synthetic``: the sharper-boundaries claim measured end to end on the built-in synthetic data.

Trains the baseline and the mixture (same encoder, decoder, resolution, steps and seed) in each requested mode,
then the variance ablation, evaluates every run on the synthetic test split with the full metric suite, regenerates
the paper's tables with ``mixdepth-tables``, draws Figure 3 / Figure 4 style pictures of the same test images for
both models, and writes ``results.md`` with the command, the machine, the wall time, the tables and the targets.

    python -m mixdepth.cli.reproduce --output logs/reproduce/<time> [--modes M S] [--quick] [--reuse]

``--reuse`` keeps the trained checkpoints of an earlier invocation with the same ``--output`` and only evaluates
them again (with the current evaluation code) and redraws everything; the wall times are those of the training.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import torch
from hydra.utils import instantiate

from mixdepth.checkpoint import load_system
from mixdepth.cli.train import train
from mixdepth.config import compose_config
from mixdepth.evaluation import MIXTURE_DIAGNOSTIC_KEYS, evaluate_with_data_config, write_results
from mixdepth.report.curves import curves_figure, run_curves
from mixdepth.report.figures import (
    compare_row_profiles,
    depth_at_training_size,
    save_eval_figures,
    save_png,
    side_by_side_depth,
)
from mixdepth.report.plots import save_plot
from mixdepth.report.tables import generate_tables

# Targets of the reproduction issue, per mode: mixture / baseline ratios.
TARGETS = {"EdgeEntropy": 0.65, "FlyingPoints": 0.5, "AbsRel": 1.05}
ABLATION_VARIANTS = ("const1", "const2", "const_color")
# A few dozen steps: checks that every table and figure is produced (the slow test), not a result.
QUICK = [
    "data.train_samples=16",
    "data.val_samples=4",
    "data.test_samples=4",
    "trainer.max_epochs=2",
    "data.height=64",
    "data.width=96",
    "data.num_workers=0",
    "data.batch_size=2",
    "trainer.log_every_n_steps=1",
]


def plan_runs(modes: list[str], ablation_mode: str | None) -> list[tuple[str, list[str]]]:
    """``(name, overrides)`` of every run: baseline and mixture per mode, then the ablation variants."""
    runs = []
    for mode in modes:
        runs.append((f"baseline_{mode}", ["model=baseline", f"mode={mode}"]))
        runs.append((f"mixture_{mode}", ["model=mixture", f"mode={mode}", "variance=per_pixel"]))
    if ablation_mode:
        for variant in ABLATION_VARIANTS:
            runs.append(
                (
                    f"mixture_{ablation_mode}_{variant}",
                    ["model=mixture", f"mode={ablation_mode}", f"variance={variant}"],
                )
            )
    return runs


def _mode_of(run_overrides: list[str]) -> str:
    return next(o.split("=", 1)[1] for o in run_overrides if o.startswith("mode="))


def target_checks(metrics: dict[str, dict], modes: list[str]) -> list[dict]:
    """Mixture / baseline ratio of each target metric per mode, and whether the target is met."""
    checks = []
    for mode in modes:
        base, mix = metrics.get(f"baseline_{mode}"), metrics.get(f"mixture_{mode}")
        if not base or not mix:
            continue
        for key, bound in TARGETS.items():
            if key not in base or key not in mix:
                continue
            ratio = mix[key] / base[key] if base[key] else float("inf")
            checks.append(
                {
                    "mode": mode,
                    "metric": key,
                    "baseline": base[key],
                    "mixture": mix[key],
                    "ratio": ratio,
                    "target": bound,
                    "met": ratio <= bound,
                }
            )
    return checks


def _figures(run_dirs: dict[str, Path], modes: list[str], out: Path, num_images: int) -> list[Path]:
    written = []
    for mode in modes:
        names = (f"baseline_{mode}", f"mixture_{mode}")
        if not all(n in run_dirs for n in names):
            continue
        images, depths = None, []
        for name in names:
            system, config = load_system(run_dirs[name] / "checkpoints" / "best.ckpt")
            # The same test images for both models: the (resolved) test split of the run's own config.
            dataset = instantiate(config["data"]["datamodule"]["test"])
            loader = torch.utils.data.DataLoader(dataset, batch_size=num_images)
            written += save_eval_figures(system, loader, out / "figures" / name, num_images)
            if images is None:
                first = next(iter(loader))
                images, gt = first["inputs"]["0"], first.get("depth_gt")
            depths.append(depth_at_training_size(system, config, images))
        comparison = side_by_side_depth(images, depths[0], depths[1], labels=["baseline", "mixture"])
        written.append(save_png(out / "figures" / f"compare_{mode}.png", comparison))
        same_size = gt is not None and tuple(gt.shape[-2:]) == tuple(images.shape[-2:])
        for i in range(images.shape[0]):
            # The row of the mixture's own Figure 4 profiles (save_eval_figures' default row 0.5).
            profiles = compare_row_profiles(
                {"baseline": depths[0][i], "mixture": depths[1][i]},
                int(0.5 * (images.shape[-2] - 1)),
                gt[i] if same_size else None,
            )
            written += save_plot(profiles, out / "figures" / f"compare_{mode}_{i:03d}_profile.png")
    return written


def _results_page(
    out: Path,
    command: str,
    wall: dict[str, float],
    checks: list[dict],
    tables_dir: Path,
    figures: list[Path],
    metrics: dict[str, dict],
) -> Path:
    lines = [
        "# Synthetic-scale reproduction",
        "",
        f"Command: `{command}`",
        "",
        f"Machine: {platform.platform()}, {os.cpu_count()} CPU cores, torch {torch.__version__}, "
        f"{torch.get_num_threads()} threads.",
        "",
        f"Wall time: {sum(wall.values()) / 60:.1f} min in total; per run (min): "
        + ", ".join(f"{k} {v / 60:.1f}" for k, v in wall.items()),
        "",
        "## Targets (mixture / baseline)",
        "",
        "| mode | metric | baseline | mixture | ratio | target | met |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in checks:
        lines.append(
            f"| {c['mode']} | {c['metric']} | {c['baseline']:.3f} | {c['mixture']:.3f} | {c['ratio']:.2f} "
            f"| <= {c['target']} | {'yes' if c['met'] else 'no'} |"
        )
    lines += [
        "",
        "## Edge diagnostics (mixture runs: ComponentSplit, OracleFlyingPoints; "
        "see mixdepth.evaluation.metrics.mixture_edges)",
        "",
        *_diagnostics_table(metrics),
    ]
    lines += ["", "## Tables", ""]
    for md in sorted(tables_dir.rglob("table*.md")):
        lines += [f"### {md.stem}", "", md.read_text().strip(), ""]
    lines += ["## Figures", ""]
    for fig in figures:
        if fig.suffix == ".png":
            lines.append(f"![{fig.stem}]({fig.relative_to(out)})")
    page = out / "results.md"
    page.write_text("\n".join(lines) + "\n")
    return page


# (file name, title, tags tried in order, smoothing window): the curves drawn for every run that logged a tag.
CURVES = (
    (
        "photometric",
        "photometric error of the trained depth (mixture: selected component)",
        ("train/loss/mu", "train/loss/photometric"),
        5,
    ),
    ("val_AbsRel", "validation AbsRel (%)", ("val/AbsRel",), 1),
    ("val_EdgeEntropy", "validation EdgeEntropy", ("val/EdgeEntropy",), 1),
    ("component_gap", "mixture: mean |mu1 - mu2| / mean(mu)", ("train/stats/component_gap",), 5),
    ("sigma_disp", "mixture: mean disparity sigma", ("train/stats/sigma_disp",), 5),
    ("w1", "mixture: mean selection weight w1", ("train/stats/w1",), 5),
)


def _curves(run_dirs: dict[str, Path], run_modes: dict[str, str], out: Path) -> list[Path]:
    """One picture per curve and mode: M and S runs differ by orders of magnitude in some statistics."""
    written = []
    for mode in dict.fromkeys(run_modes.values()):
        runs = {name: path for name, path in run_dirs.items() if run_modes.get(name) == mode}
        for file_name, title, tags, window in CURVES:
            curves = run_curves(runs, tags, window)
            if curves:
                figure = curves_figure(curves, title=f"{title}, mode {mode}")
                written += save_plot(figure, out / "figures" / f"curves_{file_name}_{mode}.png")
    return written


def _evaluate_checkpoint(run_dir: Path) -> dict:
    """Evaluate ``run_dir``'s best checkpoint on its own test split exactly as training does after fitting."""
    system, config = load_system(run_dir / "checkpoints" / "best.ckpt")
    data = config["data"]
    loader = torch.utils.data.DataLoader(instantiate(data["datamodule"]["test"]), batch_size=data["batch_size"])
    summary, rows = evaluate_with_data_config(system, loader, data, config["mode"]["median_scaling"])
    write_results(run_dir, summary, rows)
    return summary


def _reusable_wall_times(out: Path) -> dict[str, float]:
    summary = out / "summary.json"
    return json.loads(summary.read_text()).get("wall_s", {}) if summary.exists() else {}


def _diagnostics_table(metrics: dict[str, dict]) -> list[str]:
    keys = ("AbsRel", "EdgeEntropy", "FlyingPoints", *MIXTURE_DIAGNOSTIC_KEYS)
    lines = ["| run | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    for name, values in metrics.items():
        cells = [f"{values[k]:.3f}" if k in values else "-" for k in keys]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def reproduce(
    output: str | Path,
    modes: list[str],
    ablation_mode: str | None,
    overrides: list[str],
    num_images: int = 3,
    reuse: bool = False,
) -> dict:
    """Run the whole reproduction under ``output``; returns metrics, checks and written paths.

    With ``reuse``, runs whose ``checkpoints/best.ckpt`` exists are evaluated again instead of trained.
    """
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    command = "python -m mixdepth.cli.reproduce " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    earlier_wall = _reusable_wall_times(out) if reuse else {}
    metrics, wall, run_dirs = {}, {}, {}
    plan = plan_runs(modes, ablation_mode)
    for name, run_overrides in plan:
        run_dir = out / "runs" / name
        if reuse and (run_dir / "checkpoints" / "best.ckpt").exists() and name in earlier_wall:
            print(f"\n=== {name}: reusing {run_dir / 'checkpoints' / 'best.ckpt'}", flush=True)
            metrics[name], wall[name], run_dirs[name] = _evaluate_checkpoint(run_dir), earlier_wall[name], run_dir
            continue
        cfg = compose_config("train", ["experiment=synthetic_repro", *run_overrides, *overrides], run_dir)
        print(f"\n=== {name}: {' '.join(run_overrides)}", flush=True)
        start = time.perf_counter()
        result = train(cfg)
        wall[name] = time.perf_counter() - start
        metrics[name], run_dirs[name] = result["metrics"], run_dir
        # Written after every run so that an interrupted reproduction can be resumed with reuse.
        (out / "summary.json").write_text(json.dumps({"metrics": metrics, "wall_s": {**earlier_wall, **wall}}))
    tables_dir = out / "tables"
    generate_tables(out / "runs", tables_dir)
    run_modes = {name: _mode_of(run_overrides) for name, run_overrides in plan}
    figures = _figures(run_dirs, modes, out, num_images) + _curves(run_dirs, run_modes, out)
    checks = target_checks(metrics, modes)
    (out / "summary.json").write_text(json.dumps({"metrics": metrics, "wall_s": wall, "checks": checks}, indent=2))
    page = _results_page(out, command, wall, checks, tables_dir, figures, metrics)
    print(f"\nresults: {page}")
    return {"metrics": metrics, "checks": checks, "results": page, "figures": figures, "tables": tables_dir}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default=f"logs/reproduce/{time.strftime('%Y-%m-%d_%H-%M-%S')}")
    parser.add_argument("--modes", nargs="+", default=["M", "S"], choices=["M", "S", "MS"])
    parser.add_argument("--ablation-mode", default="S", help="mode of the variance ablation ('none' to skip)")
    parser.add_argument("--quick", action="store_true", help="a few dozen steps: checks the pipeline only")
    parser.add_argument("--reuse", action="store_true", help="evaluate existing checkpoints under --output again")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for every run")
    args = parser.parse_args(argv)
    overrides = (QUICK if args.quick else []) + args.overrides
    ablation = None if args.ablation_mode == "none" else args.ablation_mode
    reproduce(args.output, args.modes, ablation, overrides, reuse=args.reuse)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
