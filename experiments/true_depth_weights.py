"""At the true depth, which hypothesis does the mixture's own loss prefer on the background side of an outline?

Section 14 of docs/results/synthetic.md found the self-supervised mixture, fitting two training images, giving the
background side of an outline the foreground even where the stereo partner sees the background, while the mixture
told the truth gives it the background. This script asks whether the loss itself prefers the foreground there,
without any training: it feeds the method's training loss (``model=mixture``, the config's mode with its stereo
partner) one full-resolution output per image whose component 2 is the true disparity and whose component 1 is the
foreground carried one pixel over every outline (the 3x3 minimum of the true depth: equal to the truth except on
the background side of a step), both with a negligible variance, so that the selection weight ``w2`` is the share
of the two hypotheses' photometric errors that favours the truth. It reports, for the background-side
discontinuity pixels seen by the partner and hidden from it (``overfit_fit.partner_visibility``), the mean ``w2``
and the share of pixels where ``w2 > 0.5``. Writes nothing.

    python experiments/true_depth_weights.py experiment=synthetic_repro model=mixture mode=S [--images 16]
"""

from __future__ import annotations

import argparse

import torch
import torch.nn.functional as F
from boundary_breakdown import captured_selection_weights, step_sides
from hydra.utils import instantiate
from overfit_fit import BACKGROUND_ROWS, batch_visibility, fit_batch

from mixdepth.config import compose_config
from mixdepth.methods.mixture import MixtureMethod

# A raw log-variance far below the variance model's floor: the smooth clamp holds it at ``min_log_var``.
NEGLIGIBLE_LOG_VAR = -40.0


def raw_for(method: MixtureMethod, disparity: torch.Tensor) -> torch.Tensor:
    """The raw ``(B, 5, H, W)`` output that ``method.decode`` turns into the component disparities ``disparity``
    (``(B, 2, H, W)``, inside the output range), the smallest variances and ``alpha = 0.5``."""
    if disparity.ndim != 4 or disparity.shape[1] != 2:
        raise ValueError(f"disparity must be (B, 2, H, W), got {tuple(disparity.shape)}")
    low, high = 1.0 / method.max_depth, 1.0 / method.min_depth
    fraction = (disparity.double() - low) / (high - low)
    if not bool(((fraction > 0) & (fraction < 1)).all()):
        raise ValueError(f"disparity must lie inside the output range ({low:.4g}, {high:.4g})")
    offsets = torch.tensor(method.component_offsets, dtype=torch.float64).view(1, 2, 1, 1)
    logits = (torch.logit(fraction) - offsets).to(disparity.dtype)
    log_var = torch.full_like(logits, NEGLIGIBLE_LOG_VAR)
    return torch.cat([logits, log_var, torch.zeros_like(logits[:, :1])], dim=1)


@torch.no_grad()
def truth_weights(method: MixtureMethod, batch: dict) -> torch.Tensor:
    """``w2`` ``(B, H, W)`` of the loss for component 2 = the truth against component 1 = the foreground carried one
    pixel over the outlines (module docstring)."""
    gt = batch["depth_gt"]
    carried = -F.max_pool2d(-F.pad(gt, (1, 1, 1, 1), mode="replicate"), 3, stride=1)
    raw = raw_for(method, torch.cat([1.0 / carried, 1.0 / gt], dim=1))
    if "s" not in batch["frames"] or "T_stereo" not in batch:
        raise KeyError("true_depth_weights.py needs the stereo partner ('s' and 'T_stereo'); use mode=S or MS")
    with captured_selection_weights() as captured:
        # The stereo partner alone: the one source whose transform is known without a pose network.
        method([raw], batch["frames"]["0"], {"s": batch["frames"]["s"]}, {"s": batch["T_stereo"]}, batch["K"])
    return captured[0][:, 1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the training config (model=mixture)")
    parser.add_argument("--images", type=int, default=16, help="training images of the dataset's default seed")
    args = parser.parse_intermixed_args()
    if args.images < 1:
        parser.error("--images must be positive")
    cfg = compose_config("train", args.overrides)
    system = instantiate(cfg.system)
    if not isinstance(system.method, MixtureMethod):
        parser.error(f"needs model=mixture, got {type(system.method).__name__}")
    batch = fit_batch(cfg, args.images, "self")
    w2 = truth_weights(system.method, batch)
    print("| background side | pixels | mean w2 (the truth) | w2 > 0.5, % |")
    print("|---|---|---|---|")
    visibility = batch_visibility(batch["depth_gt"], batch["K"], batch["T_stereo"])
    totals = {row: [] for row in BACKGROUND_ROWS.values()}
    for w2_i, gt_i, visibility_i in zip(w2, batch["depth_gt"][:, 0], visibility, strict=True):
        background = step_sides(gt_i)[1]
        for code, row in BACKGROUND_ROWS.items():
            totals[row].append(w2_i[background & (visibility_i == code)])
    for row, values in totals.items():
        w = torch.cat(values)
        if len(w):
            print(f"| {row} | {len(w)} | {float(w.mean()):.3f} | {100.0 * float((w > 0.5).double().mean()):.1f} |")


if __name__ == "__main__":
    main()
