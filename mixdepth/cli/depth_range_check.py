"""``mixdepth-data check``'s depth-range report: the range the models will use, and whether the data agrees.

Two independent estimates of the scene's depth, where the data allows them:

- the median of the ground-truth depth of the first samples of the validation or test split;
- a coarse stereo match of the first training samples: a plane sweep over constant depths (log-spaced, far beyond
  both ends of the configured range), each pixel taking the depth whose warp of the right image matches best, and
  the median over textured pixels.

A median outside the configured range means the output parametrisation cannot reach the scene: the report then
names the keys to set.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from mixdepth.config import resolve_depth_range
from mixdepth.core.output_range import output_range
from mixdepth.core.photometric import photometric_error
from mixdepth.core.propagation import warp

__all__ = ["stereo_sweep_depth", "depth_range_report"]

SWEEP_STEPS = 48
SAMPLES = 4


@torch.no_grad()
def stereo_sweep_depth(sample: dict[str, Any], low: float, high: float, steps: int = SWEEP_STEPS) -> float:
    """Median depth of a rectified pair by a plane sweep over ``steps`` depths log-spaced in ``[low, high]``.

    Args:
        sample: a training sample with ``frames["0"]``, ``frames["s"]`` ``(3, H, W)``, ``K`` ``(3, 3)`` and
            ``T_stereo`` ``(4, 4)``.
    """
    target, right = sample["frames"]["0"][None], sample["frames"]["s"][None]
    K, T = sample["K"][None], sample["T_stereo"][None]
    depths = torch.logspace(math.log10(low), math.log10(high), steps)
    errors = []
    for depth in depths:
        disp = torch.full_like(target[:, :1], 1.0 / float(depth))
        warped, valid = warp(right, disp, K, T)
        errors.append(torch.where(valid, photometric_error(warped, target), torch.full_like(disp, math.inf)))
    stacked = torch.cat(errors, dim=1)  # (1, steps, H, W)
    best = stacked.argmin(dim=1)[0]
    # Untextured pixels match every depth equally well: keep those whose best match stands out.
    spread = stacked.nan_to_num(posinf=0).amax(dim=1)[0] - stacked.amin(dim=1)[0]
    textured = spread > spread.median()
    return float(depths[best[textured]].median()) if textured.any() else float("nan")


def _first_samples(cfg: DictConfig, split: str, count: int, built: Mapping[str, Any]) -> list[dict]:
    dataset = built.get(split)
    if dataset is None:
        node = cfg.data.datamodule.get(split)
        if node is None:
            return []
        try:
            dataset = instantiate(node)
        except Exception:  # the file checks report why a split cannot be built
            return []
    return [dataset[i] for i in range(min(count, len(dataset)))]


def depth_range_report(
    cfg: DictConfig, samples: int = SAMPLES, built: Mapping[str, Any] | None = None
) -> tuple[list[str], bool]:
    """Lines describing the configured depth range and the data's own estimates; ``ok`` is False on a mismatch.

    ``built``: datasets already instantiated by split name (``mixdepth-data check`` passes those it checked);
    other splits are built here.
    """
    built = built or {}
    low, high = resolve_depth_range(cfg)
    model = cfg.get("model", {})
    resolved = output_range([low, high], float(model.get("range_margin", 2.0)))
    lines = [
        f"depth range: expected scene depths [{low:g}, {high:g}] m (data.depth_range); the models' output spans "
        f"[{resolved.min_depth:g}, {resolved.max_depth:g}] m and starts at {resolved.init_depth:.3g} m"
    ]
    estimates = []
    gt = [s for split in ("val", "test") for s in _first_samples(cfg, split, samples, built) if "depth_gt" in s]
    if gt:
        values = torch.cat([s["depth_gt"][torch.isfinite(s["depth_gt"]) & (s["depth_gt"] > 0)] for s in gt])
        if values.numel():
            estimates.append(("ground-truth median", float(values.median())))
    stereo = [s for s in _first_samples(cfg, "train", samples, built) if "s" in s["frames"] and "T_stereo" in s]
    if stereo:
        sweep = [stereo_sweep_depth(s, low / 20.0, high * 20.0) for s in stereo]
        estimates.append(("coarse stereo match median", float(torch.tensor(sweep).nanmedian())))
    ok = True
    for name, value in estimates:
        inside = low <= value <= high
        ok &= inside
        verdict = "inside" if inside else "OUTSIDE the expected range"
        lines.append(f"  {name}: {value:.3g} m, {verdict}")
    if not ok:
        lines.append(
            "  WARNING: set data.depth_range=[min,max] (or depth_range: [min, max] in calib.yaml for folder data) "
            "to the scene's depths, or the models start where the photometric loss cannot reach the scene"
        )
    if not estimates:
        lines.append("  (no ground truth or stereo pair to check it against)")
    return lines, ok
