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

``--state FILE`` (an ``overfit_fit.py --save-state`` file of a mixture) asks why a *fitted* mixture's selection
does not give the background side a component that holds the background there: it feeds the loss, for the
``STATE_PAIRS`` below, a foreground hypothesis (the carried foreground, or the fitted nearer component) against a
background one (the truth, the fitted farther component, or one pasted into the other at the background-side
pixels only), and prints the share of the seen background-side pixels where the background hypothesis wins, over
all of them and where the fitted farther component holds the background (``t > 0.9``), with the training loss's
SSIM + L1 error, with its per-pixel L1 term alone and with the SSIM + L1 of the best 3x3 window containing the pixel
(``model.selection_error=shiftable``). Pasting separates the pixel's own depth from its SSIM
window's neighbours.

    python experiments/true_depth_weights.py experiment=synthetic_repro model=mixture mode=S [--images 16]
    python experiments/true_depth_weights.py --state logs/research/overfit_self2/mixture_2_state.pt
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
import torch.nn.functional as F
from boundary_breakdown import captured_selection_weights, step_sides
from hydra.utils import instantiate
from overfit_fit import BACKGROUND_ROWS, SEEN, batch_visibility, fit_batch, gap_fraction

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


def carried_foreground(gt: torch.Tensor) -> torch.Tensor:
    """The foreground carried one pixel over every outline: the 3x3 minimum of ``gt`` ``(B, 1, H, W)``."""
    return -F.max_pool2d(-F.pad(gt, (1, 1, 1, 1), mode="replicate"), 3, stride=1)


@torch.no_grad()
def pair_weights(method: MixtureMethod, batch: dict, first: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """``w2`` ``(B, H, W)`` of the loss for component 1 = the depth ``first`` and component 2 = ``second`` (both
    ``(B, 1, H, W)``, clamped into the output range), both variances at their floor: which of the two hypotheses has
    the lower photometric error at each pixel."""
    if "s" not in batch["frames"] or "T_stereo" not in batch:
        raise KeyError("true_depth_weights.py needs the stereo partner ('s' and 'T_stereo'); use mode=S or MS")
    low, high = 1.0 / method.max_depth, 1.0 / method.min_depth
    margin = 1e-6 * (high - low)
    disparity = (1.0 / torch.cat([first, second], dim=1)).clamp(low + margin, high - margin)
    with captured_selection_weights() as captured:
        # The stereo partner alone: the one source whose transform is known without a pose network.
        method([raw_for(method, disparity)], batch["frames"]["0"], {"s": batch["frames"]["s"]},
               {"s": batch["T_stereo"]}, batch["K"])  # fmt: skip
    return captured[0][:, 1]


def truth_weights(method: MixtureMethod, batch: dict) -> torch.Tensor:
    """``w2`` ``(B, H, W)`` of the loss for component 2 = the truth against component 1 = the foreground carried one
    pixel over the outlines (module docstring)."""
    gt = batch["depth_gt"]
    return pair_weights(method, batch, carried_foreground(gt), gt)


STATE_PAIRS = (
    "carried foreground / truth",
    "fitted nearer / truth",
    "carried foreground / fitted farther",
    "fitted nearer / fitted farther",
    "carried foreground / truth, fitted farther at the background side",
    "carried foreground / fitted farther, truth at the background side",
)


def state_pairs(
    gt: torch.Tensor, components: torch.Tensor, background: torch.Tensor
) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """The ``STATE_PAIRS`` hypotheses ``(foreground, background)``, each ``(B, 1, H, W)`` depth, from ``gt`` ``(B, 1,
    H, W)``, the fitted ``components`` ``(B, 2, H, W)`` (per pixel the nearer and the farther of the two) and the
    background-side pixels ``background`` ``(B, H, W)`` bool."""
    nearer, farther = components.min(1, keepdim=True).values, components.max(1, keepdim=True).values
    carried, side = carried_foreground(gt), background[:, None]
    backgrounds = (gt, gt, farther, farther, torch.where(side, farther, gt), torch.where(side, gt, farther))
    foregrounds = (carried, nearer, carried, nearer, carried, carried)
    return dict(zip(STATE_PAIRS, zip(foregrounds, backgrounds, strict=True), strict=True))


def print_state_pairs(path: Path) -> None:
    """The ``--state`` report (module docstring)."""
    if not path.is_file():
        raise FileNotFoundError(f"--state {path}: no such file (write one with overfit_fit.py --save-state)")
    state = torch.load(path, map_location="cpu", weights_only=False)
    if "components" not in state:
        raise ValueError(f"--state {path} holds no mixture components (fitted with model=baseline?)")
    cfg = compose_config("train", list(state["overrides"]))
    # The method alone (no networks); each comparison is its own method built with the option changed.
    method = instantiate(cfg.model)
    gt, components = state["depth_gt"], state["components"]
    batch = fit_batch(cfg, len(gt), "self")
    if not torch.equal(batch["depth_gt"], gt):
        raise ValueError(f"--state {path}: its images are not the dataset's first {len(gt)} training scenes")
    sides = [step_sides(g[0]) for g in gt]
    background = torch.stack([side[1] for side in sides])
    fg, bg = (torch.stack([side[k] for side in sides]) for k in (2, 3))
    held = gap_fraction(components.max(1).values, fg, bg) > 0.9
    seen = background & (state["visibility"] == SEEN)
    # The per-pixel L1 term alone (no window neighbours in the comparison), and the loss's SSIM + L1 from the best
    # 3x3 window containing the pixel (model.selection_error=shiftable).
    l1_only = instantiate(cfg.model, ssim_weight=0.0)
    shiftable = instantiate(cfg.model, selection_error="shiftable")
    print(f"seen background-side pixels: {int(seen.sum())}, the fitted farther component at the background at "
          f"{int((seen & held).sum())}; % where the background hypothesis wins")  # fmt: skip
    print("| foreground / background hypothesis | SSIM + L1: all | where held | L1 alone: all | where held "
          "| shiftable window: all | where held |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for name, (first, second) in state_pairs(gt, components, background).items():
        cells = []
        for error in (method, l1_only, shiftable):
            wins = pair_weights(error, batch, first, second) > 0.5
            cells += [100.0 * float(wins[where].double().mean()) for where in (seen, seen & held)]
        print(f"| {name} | " + " | ".join(f"{cell:.1f}" for cell in cells) + " |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the training config (model=mixture)")
    parser.add_argument("--images", type=int, default=16, help="training images of the dataset's default seed")
    parser.add_argument("--state", type=Path, default=None, help="an overfit_fit.py --save-state file of a mixture")
    args = parser.parse_intermixed_args()
    if args.images < 1:
        parser.error("--images must be positive")
    if args.state is not None:
        if args.overrides:
            parser.error("--state takes its config from the state file; give no overrides")
        print_state_pairs(args.state)
        return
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
