"""``make reproduce-synthetic``: the sharper-boundaries claim measured end to end on the built-in synthetic data.

Trains the baseline and the mixture (same encoder, decoder, resolution, steps and seed) in each requested mode,
then the variance ablation and, per ``--warm-modes`` mode, both models once more warm-started from that mode's
trained baseline (reported as their own rows and tables, never in place of the from-scratch ones). Evaluates every
run on the synthetic test split with the full metric suite, regenerates the paper's tables with
``mixdepth-tables``, draws Figure 3 / Figure 4 style pictures of the same test images for both models, and writes
``results.md`` with the command, the machine, the wall time, the tables and the checks: the mixture / baseline
targets, whether each baseline learned (AbsRel at most 0.6x that of a constant prediction) and whether each run
trained stably (validation AbsRel never above 1.15x its best after that best).

Mode-M runs search the yaw photometrically (``system.yaw_search=true``): without it neither model leaves the
constant-prediction level in the budget (``docs/results/synthetic.md``, section 3).

    python -m mixdepth.cli.reproduce --output logs/reproduce/<time> [--modes M S] [--warm-modes M] [--quick] [--reuse]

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
from omegaconf import OmegaConf, open_dict

from mixdepth.checkpoint import load_system
from mixdepth.cli.reproduce_plan import (
    DEFAULT_WARM_MODES,
    LEARNED_FRACTION,
    STABILITY_LIMIT,
    Comparison,
    PlannedRun,
    check_reusable,
    comparisons,
    plan_runs,
    target_checks,
    training_checks,
)
from mixdepth.cli.train import train
from mixdepth.config import compose_config
from mixdepth.evaluation import (
    MIXTURE_DIAGNOSTIC_KEYS,
    constant_prediction_summary,
    evaluate_with_data_config,
    write_results,
)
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


def _test_loader(data: dict) -> torch.utils.data.DataLoader:
    """The test split of a run's (resolved) data config, batched as its training evaluated it."""
    return torch.utils.data.DataLoader(instantiate(data["datamodule"]["test"]), batch_size=data["batch_size"])


def _constant_levels(plan: list[PlannedRun], run_dirs: dict[str, Path]) -> dict[str, float]:
    """AbsRel of a constant prediction on each mode's test split (median-scaled per image: the level of a model
    that has learned nothing about the scene's layout, whatever its mode)."""
    levels, by_split = {}, {}
    for run in plan:
        if run.mode in levels or run.name not in run_dirs:
            continue
        data = OmegaConf.to_container(OmegaConf.load(run_dirs[run.name] / "config.yaml"), resolve=True)["data"]
        # Modes that share a test split (the same synthetic seed) share its level: evaluated once.
        split = json.dumps([data["datamodule"]["test"], data["eval_min_depth"], data["eval_max_depth"]], default=str)
        if split not in by_split:
            summary = constant_prediction_summary(_test_loader(data), data["eval_min_depth"], data["eval_max_depth"])
            by_split[split] = summary["AbsRel"]
        levels[run.mode] = by_split[split]
    return levels


def _figures(run_dirs: dict[str, Path], pairs: list[Comparison], out: Path, num_images: int) -> list[Path]:
    written = []
    for pair in pairs:
        names = (pair.baseline, pair.mixture)
        if not all(n in run_dirs for n in names):
            continue
        tag = pair.label.replace(" ", "_")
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
        written.append(save_png(out / "figures" / f"compare_{tag}.png", comparison))
        same_size = gt is not None and tuple(gt.shape[-2:]) == tuple(images.shape[-2:])
        for i in range(images.shape[0]):
            # The row of the mixture's own Figure 4 profiles (save_eval_figures' default row 0.5).
            profiles = compare_row_profiles(
                {"baseline": depths[0][i], "mixture": depths[1][i]},
                int(0.5 * (images.shape[-2] - 1)),
                gt[i] if same_size else None,
            )
            written += save_plot(profiles, out / "figures" / f"compare_{tag}_{i:03d}_profile.png")
    return written


def _results_page(
    out: Path,
    command: str,
    wall: dict[str, float],
    checks: list[dict],
    trained: list[dict],
    constant: dict[str, float],
    tables_dirs: list[Path],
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
    lines += ["", *_training_table(trained, constant)]
    lines += [
        "",
        "## Edge diagnostics (mixture runs: ComponentSplit, OracleFlyingPoints; "
        "see mixdepth.evaluation.metrics.mixture_edges)",
        "",
        *_diagnostics_table(metrics),
    ]
    lines += ["", "## Tables", ""]
    for tables_dir in tables_dirs:
        for md in sorted(tables_dir.rglob("table*.md")):
            lines += [f"### {md.relative_to(out).with_suffix('')}", "", md.read_text().strip(), ""]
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


def _curves(run_dirs: dict[str, Path], run_groups: dict[str, str], out: Path) -> list[Path]:
    """One picture per curve and group (the mode, ``M_warm`` for warm starts): M and S runs differ by orders of
    magnitude in some statistics."""
    written = []
    for mode in dict.fromkeys(run_groups.values()):
        runs = {name: path for name, path in run_dirs.items() if run_groups.get(name) == mode}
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
    summary, rows = evaluate_with_data_config(system, _test_loader(data), data, config["mode"]["median_scaling"])
    write_results(run_dir, summary, rows)
    return summary


def _reusable_wall_times(out: Path) -> dict[str, float]:
    summary = out / "summary.json"
    return json.loads(summary.read_text()).get("wall_s", {}) if summary.exists() else {}


def _training_table(trained: list[dict], constant: dict[str, float]) -> list[str]:
    levels = ", ".join(f"mode {mode} {value:.1f} %" for mode, value in constant.items())
    lines = [
        "## Training checks",
        "",
        f"Constant-prediction AbsRel (median-scaled per image) on the test split: {levels}. A baseline has learned "
        f"at most {LEARNED_FRACTION}x of it; a run is stable when its validation AbsRel stays at most "
        f"{STABILITY_LIMIT}x its best after that best.",
        "",
        "| run | test AbsRel | / constant | learned | val AbsRel per epoch | worst after best / best | stable |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in trained:
        learned, stab = row.get("learned"), row.get("stability")
        ratio = f"{learned:.2f}" if learned is not None else "-"
        met = "-" if learned is None else ("yes" if row["learned_met"] else "no")
        curve = ", ".join(f"{v:.1f}" for v in row.get("curve", []))
        stable = "-" if stab is None else ("yes" if row["stable"] else "no")
        stab_text = f"{stab:.2f}" if stab is not None else "-"
        lines.append(f"| {row['run']} | {row['AbsRel']:.2f} | {ratio} | {met} | {curve} | {stab_text} | {stable} |")
    return lines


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
    warm_modes: list[str] = (),
) -> dict:
    """Run the whole reproduction under ``output``; returns metrics, checks and written paths.

    With ``reuse``, runs whose ``checkpoints/best.ckpt`` exists are evaluated again instead of trained.
    """
    out = Path(output)
    out.mkdir(parents=True, exist_ok=True)
    command = "python -m mixdepth.cli.reproduce " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    earlier_wall = _reusable_wall_times(out) if reuse else {}
    metrics, wall, run_dirs = {}, {}, {}
    plan = plan_runs(modes, ablation_mode, warm_modes)
    retrained = set()
    for run in plan:
        run_dir = out / run.folder / run.name
        cfg = compose_config("train", ["experiment=synthetic_repro", *run.overrides, *overrides], run_dir)
        if run.warm_from:
            # Set after composing, not as an override string: the output path may hold characters that Hydra's
            # override grammar reads as syntax.
            with open_dict(cfg):
                cfg.init_from = str((run_dirs[run.warm_from] / "checkpoints" / "best.ckpt").resolve())
        if reuse and (run_dir / "checkpoints" / "best.ckpt").exists() and run.name in earlier_wall:
            check_reusable(run, run_dir, cfg, retrained)
            print(f"\n=== {run.name}: reusing {run_dir / 'checkpoints' / 'best.ckpt'}", flush=True)
            metrics[run.name], wall[run.name] = _evaluate_checkpoint(run_dir), earlier_wall[run.name]
            run_dirs[run.name] = run_dir
            continue
        print(f"\n=== {run.name}: {' '.join(run.overrides)}" + (f" init_from={cfg.init_from}" if run.warm_from else ""))
        start = time.perf_counter()
        result = train(cfg)
        wall[run.name] = time.perf_counter() - start
        metrics[run.name], run_dirs[run.name] = result["metrics"], run_dir
        retrained.add(run.name)
        # Written after every run so that an interrupted reproduction can be resumed with reuse.
        (out / "summary.json").write_text(json.dumps({"metrics": metrics, "wall_s": {**earlier_wall, **wall}}))
    # Warm rows get tables of their own: the tables average runs of the same kind, and a warm start is not a
    # repetition of the from-scratch run.
    tables_dirs = []
    for folder in dict.fromkeys(run.folder for run in plan):
        tables_dirs.append(out / folder.replace("runs", "tables", 1))
        generate_tables(out / folder, tables_dirs[-1])
    pairs = comparisons(plan)
    run_groups = {run.name: run.mode + ("_warm" if run.warm_from else "") for run in plan}
    figures = _figures(run_dirs, pairs, out, num_images) + _curves(run_dirs, run_groups, out)
    checks = target_checks(metrics, pairs)
    constant = _constant_levels(plan, run_dirs)
    trained = training_checks(metrics, run_dirs, plan, constant)
    summary = {"metrics": metrics, "wall_s": wall, "checks": checks, "constant_AbsRel": constant, "training": trained}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    page = _results_page(out, command, wall, checks, trained, constant, tables_dirs, figures, metrics)
    print(f"\nresults: {page}")
    return {
        "metrics": metrics,
        "checks": checks,
        "training": trained,
        "results": page,
        "figures": figures,
        "tables": tables_dirs[0],
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default=f"logs/reproduce/{time.strftime('%Y-%m-%d_%H-%M-%S')}")
    parser.add_argument("--modes", nargs="+", default=["M", "S"], choices=["M", "S", "MS"])
    parser.add_argument("--ablation-mode", default="S", help="mode of the variance ablation ('none' to skip)")
    parser.add_argument(
        "--warm-modes",
        nargs="+",
        default=None,
        choices=["M", "S", "MS", "none"],
        help="modes whose two models also train warm-started from that mode's baseline (default: M when M is "
        "among --modes; 'none': no warm rows); put Hydra overrides before it or after '--'",
    )
    parser.add_argument("--quick", action="store_true", help="a few dozen steps: checks the pipeline only")
    parser.add_argument("--reuse", action="store_true", help="evaluate existing checkpoints under --output again")
    parser.add_argument("overrides", nargs="*", help="extra Hydra overrides for every run")
    args = parser.parse_args(argv)
    overrides = (QUICK if args.quick else []) + args.overrides
    ablation = None if args.ablation_mode == "none" else args.ablation_mode
    warm = [mode for mode in DEFAULT_WARM_MODES if mode in args.modes] if args.warm_modes is None else args.warm_modes
    warm = [mode for mode in warm if mode != "none"]
    reproduce(args.output, args.modes, ablation, overrides, reuse=args.reuse, warm_modes=warm)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
