"""The plan and the checks of the synthetic reproduction (:mod:`mixdepth.cli.reproduce`): which runs it trains,
in which order and folder, which pairs it compares, the mixture / baseline targets, whether each run learned and
trained stably, and whether an earlier run may be reused. Plain functions of names, configs and numbers."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from mixdepth.report.curves import read_scalars

__all__ = [
    "TARGETS",
    "ABLATION_VARIANTS",
    "MODE_OVERRIDES",
    "LEARNED_FRACTION",
    "DEFAULT_WARM_MODES",
    "STABILITY_LIMIT",
    "PlannedRun",
    "Comparison",
    "plan_runs",
    "comparisons",
    "target_checks",
    "stability",
    "training_checks",
    "check_reusable",
]

# Targets of the reproduction issue, per mode: mixture / baseline ratios.
TARGETS = {"EdgeEntropy": 0.65, "FlyingPoints": 0.5, "AbsRel": 1.05}
ABLATION_VARIANTS = ("const1", "const2", "const_color")
# Per mode, overrides of both models' runs: mode M corrects the pose network's yaw by a photometric search.
MODE_OVERRIDES = {"M": ["system.yaw_search=true"]}
# A baseline has learned when its test AbsRel is at most this fraction of a constant prediction's (the mode-M issue).
LEARNED_FRACTION = 0.6
# Warm pairs of the default command: mode M, where the from-scratch mixture does not learn in the budget.
DEFAULT_WARM_MODES = ("M",)
# Stable: after its best epoch, the validation AbsRel stays at most this multiple of that best.
STABILITY_LIMIT = 1.15


@dataclass(frozen=True)
class PlannedRun:
    """One training of the reproduction: its name, Hydra overrides, mode, folder under the output and, for a warm
    start, the name of the run whose best checkpoint it starts from."""

    name: str
    overrides: list[str]
    mode: str
    folder: str = "runs"
    warm_from: str | None = None


@dataclass(frozen=True)
class Comparison:
    """A baseline / mixture pair compared against the targets (``label``: the mode, ``"M warm"`` for warm rows)."""

    label: str
    baseline: str
    mixture: str


def _pair(mode: str, suffix: str = "", folder: str = "runs", warm_from: str | None = None) -> list[PlannedRun]:
    extra = MODE_OVERRIDES.get(mode, [])
    return [
        PlannedRun(f"baseline_{mode}{suffix}", ["model=baseline", f"mode={mode}", *extra], mode, folder, warm_from),
        PlannedRun(
            f"mixture_{mode}{suffix}",
            ["model=mixture", f"mode={mode}", "variance=per_pixel", *extra],
            mode,
            folder,
            warm_from,
        ),
    ]


def plan_runs(modes: list[str], ablation_mode: str | None, warm_modes: list[str] = ()) -> list[PlannedRun]:
    """Every run, in training order: baseline and mixture per mode, the ablation variants, then the warm pairs.

    Raises:
        ValueError: when a warm mode is not among ``modes`` (its baseline would not be trained).
    """
    missing = [mode for mode in warm_modes if mode not in modes]
    if missing:
        raise ValueError(f"--warm-modes {missing} start from a baseline of --modes {modes}; add them there")
    runs = [run for mode in modes for run in _pair(mode)]
    if ablation_mode:
        extra = MODE_OVERRIDES.get(ablation_mode, [])
        for variant in ABLATION_VARIANTS:
            overrides = ["model=mixture", f"mode={ablation_mode}", f"variance={variant}", *extra]
            runs.append(PlannedRun(f"mixture_{ablation_mode}_{variant}", overrides, ablation_mode))
    for mode in warm_modes:
        runs += _pair(mode, "_warm", folder="runs_warm", warm_from=f"baseline_{mode}")
    return runs


def comparisons(plan: list[PlannedRun]) -> list[Comparison]:
    """The baseline / mixture pairs of ``plan``: one per mode, one per warm mode."""
    names = {run.name for run in plan}
    pairs = []
    for run in plan:
        if not run.name.startswith("baseline_"):
            continue
        mixture = "mixture_" + run.name.removeprefix("baseline_")
        if mixture in names:
            label = run.mode + (" warm" if run.warm_from else "")
            pairs.append(Comparison(label, run.name, mixture))
    return pairs


def target_checks(metrics: dict[str, dict], pairs: list[Comparison]) -> list[dict]:
    """Mixture / baseline ratio of each target metric per pair, and whether the target is met."""
    checks = []
    for pair in pairs:
        base, mix = metrics.get(pair.baseline), metrics.get(pair.mixture)
        if not base or not mix:
            continue
        for key, bound in TARGETS.items():
            if key not in base or key not in mix:
                continue
            ratio = mix[key] / base[key] if base[key] else float("inf")
            checks.append(
                {
                    "mode": pair.label,
                    "metric": key,
                    "baseline": base[key],
                    "mixture": mix[key],
                    "ratio": ratio,
                    "target": bound,
                    "met": ratio <= bound,
                }
            )
    return checks


def stability(curve: list[float]) -> float:
    """Worst validation value after the best one, over the best (1.0 when the last epoch is the best).

    Raises:
        ValueError: for an empty curve.
    """
    if not curve:
        raise ValueError("no validation values to judge the stability of")
    best_at = min(range(len(curve)), key=curve.__getitem__)
    best = curve[best_at]
    return max(curve[best_at:]) / best if best > 0 else float("inf")


def training_checks(
    metrics: dict[str, dict], run_dirs: dict[str, Path], plan: list[PlannedRun], constant: dict[str, float]
) -> list[dict]:
    """Per run: whether a baseline learned (AbsRel / the constant prediction's, at most ``LEARNED_FRACTION``) and
    whether the run was stable (:func:`stability` of its validation AbsRel, at most ``STABILITY_LIMIT``)."""
    checks = []
    for run in plan:
        if "AbsRel" not in metrics.get(run.name, {}):
            continue  # not tested after fitting (trainer override): nothing to judge
        row = {"run": run.name, "AbsRel": metrics[run.name]["AbsRel"]}
        if run.name.startswith("baseline_") and constant.get(run.mode):
            row["learned"] = row["AbsRel"] / constant[run.mode]
            row["learned_met"] = row["learned"] <= LEARNED_FRACTION
        try:
            curve = read_scalars(run_dirs[run.name]).get("val/AbsRel")
        except FileNotFoundError:  # another logger than TensorBoard: no curve to read
            curve = None
        if curve is not None and len(curve[1]):
            row["curve"] = [float(v) for v in curve[1]]
            row["stability"] = stability(row["curve"])
            row["stable"] = row["stability"] <= STABILITY_LIMIT
        checks.append(row)
    return checks


# Settings that the plan sets per run or that decide what a checkpoint measures: a reused run must agree on them.
REUSE_KEYS = (
    "model._target_",
    "variance.variant",
    "mode.name",
    "system.yaw_search",
    "init_from",
    "seed",
    "trainer.max_epochs",
    "data.train_samples",
    "data.height",
    "data.width",
)


def check_reusable(run: PlannedRun, run_dir: Path, planned: DictConfig, retrained: set[str]) -> None:
    """Refuse to reuse a checkpoint trained with other settings than the plan's, or a warm run whose starting
    checkpoint was just trained again.

    Raises:
        ValueError: naming the run, the setting and both values.
    """
    if run.warm_from in retrained:
        raise ValueError(
            f"{run.name} under {run_dir} started from an earlier {run.warm_from}, which was trained again: its "
            "checkpoint is no longer the warm start of this plan; use a new --output or remove that run directory"
        )
    saved = OmegaConf.load(run_dir / "config.yaml")
    for key in REUSE_KEYS:
        before, now = OmegaConf.select(saved, key, default=None), OmegaConf.select(planned, key, default=None)
        if key == "init_from" and before and now:
            # the same checkpoint, written relative to where that reproduction ran or absolute
            before, now = str(Path(before).resolve()), str(Path(now).resolve())
        if before != now:
            raise ValueError(
                f"{run.name} under {run_dir} was trained with {key}={before!r}, the plan asks for {now!r}; "
                "use a new --output (or the overrides of that reproduction) instead of --reuse"
            )
