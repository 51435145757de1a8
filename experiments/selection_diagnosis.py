"""Does alpha learn the choice it is taught? The selection of a hinted mixture at the pixels where it matters.

Where a mixture's two components differ by more than 10 % of the GT depth ("decisive" pixels), the choice between
them decides the depth. With ``model.hint_alpha=true`` training teaches alpha, at every pixel the stereo sweep
matched, the component nearer the hint. On the run's own validation split (never the test split; the hint swept as
the run's training sweeps it: its depth range, SSIM weight, window and left-right check, which ``--lr-px``
overrides) this prints, away from the objects and near them (the object mask's 3x3 window), the share of decisive
pixels the hint matched, how often the component nearer the hint is the one nearer the truth (the target is right),
how often alpha's choice is (the selection is right) and how often alpha agrees with its target (alpha learnt it),
plus how often component 1 is the nearer component and how often the truth and alpha take the nearer one. The
photometric selection weights ``w`` (paper eqs. 8-10, the target of ``L_alpha`` without the hint) are read from the
run's own loss on the same images: how often ``w``'s choice (component 2 where ``w_2 >= 0.5``) is right, how often it
is decided (``|2 w_2 - 1| >= 0.6``) and right when decided, and how often it is right where the hint's target is
wrong.

No training, no change to any run or metric: a reading aid for docs/results/synthetic.md (section 20).

    python experiments/selection_diagnosis.py logs/research/RUN [...] [--samples 32] [--lr-px PX] [--split train]

``--split train`` reads the run's first training scenes instead (un-augmented): whether alpha fits its target on
images it was trained on, or fits them and does not carry the choice to unseen scenes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from boundary_breakdown import ScoredRun, _window_any, captured_selection_weights, object_mask
from boundary_sides import run_split

from mixdepth.losses.depth_hints import stereo_hint
from mixdepth.losses.reprojection import INVALID_ERROR

COUNTS = ("decisive", "matched", "target_right", "alpha_right", "alpha_learnt", "first_nearer", "truth_nearer",
          "alpha_nearer")  # fmt: skip
DECISIVE_GAP = 0.1  # components further apart than this fraction of the GT depth
WEIGHT_COUNTS = ("decisive", "w_right", "w_decided", "w_decided_right", "target_wrong", "w_right_target_wrong")
DECIDED = 0.6  # |2 w_2 - 1| at least this: w gives one component at least 80 %
# Each share's base among WEIGHT_COUNTS (the rest are shares of the decisive pixels).
WEIGHT_BASES = {"w_decided_right": "w_decided", "w_right_target_wrong": "target_wrong"}


def _choice_masks(
    components: torch.Tensor, gt: torch.Tensor, hint_depth: torch.Tensor, region: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(H, W)`` bool masks shared by the counts: the decisive pixels of ``region``, where component 2 is the one
    nearer the truth, and where it is the one nearer the hint (the hint's target; in log depth, as training)."""
    decisive = region & ((components[0] - components[1]).abs() > DECISIVE_GAP * gt)
    truth_second = (components[1] - gt).abs() < (components[0] - gt).abs()
    log_components, log_hint = components.log(), hint_depth.log()
    hint_second = (log_components[1] - log_hint).abs() < (log_components[0] - log_hint).abs()
    return decisive, truth_second, hint_second


def choice_counts(
    components: torch.Tensor, alpha: torch.Tensor, gt: torch.Tensor, hint_depth: torch.Tensor, matched: torch.Tensor,
    region: torch.Tensor,
) -> dict[str, int]:  # fmt: skip
    """Counts of :data:`COUNTS` over the decisive pixels of ``region``.

    Args:
        components: ``(2, H, W)`` component depths; ``alpha``: ``(H, W)``, the chance of component 2 (selected where
            ``alpha >= 0.5``); ``gt``: ``(H, W)`` GT depth; ``hint_depth``: ``(H, W)`` the sweep's depth;
            ``matched``: ``(H, W)`` bool, where the sweep found a match; ``region``: ``(H, W)`` bool.

    ``target_right`` and ``alpha_learnt`` count matched decisive pixels only (elsewhere there is no hint target).
    """
    decisive, truth_second, hint_second = _choice_masks(components, gt, hint_depth, region)
    alpha_second = alpha >= 0.5
    first_nearer = components[0] < components[1]
    with_hint = decisive & matched

    def nearer(second: torch.Tensor) -> torch.Tensor:
        return torch.where(second, ~first_nearer, first_nearer)

    masks = {
        "decisive": decisive,
        "matched": with_hint,
        "target_right": with_hint & (hint_second == truth_second),
        "alpha_right": decisive & (alpha_second == truth_second),
        "alpha_learnt": with_hint & (alpha_second == hint_second),
        "first_nearer": decisive & first_nearer,
        "truth_nearer": decisive & nearer(truth_second),
        "alpha_nearer": decisive & nearer(alpha_second),
    }
    return {key: int(masks[key].sum()) for key in COUNTS}


def weight_counts(
    components: torch.Tensor, w2: torch.Tensor, gt: torch.Tensor, hint_depth: torch.Tensor, matched: torch.Tensor,
    region: torch.Tensor,
) -> dict[str, int]:  # fmt: skip
    """Counts of :data:`WEIGHT_COUNTS` over the decisive pixels of ``region``: the photometric target's choice.

    Args:
        components, gt, hint_depth, matched, region: as in :func:`choice_counts`.
        w2: ``(H, W)`` the loss's selection weight of component 2 (its choice: ``w2 >= 0.5``).

    ``target_wrong`` counts the matched decisive pixels where the hint's target is not the component nearer the
    truth; ``w_right_target_wrong`` those of them where ``w`` chooses the nearer one.
    """
    decisive, truth_second, hint_second = _choice_masks(components, gt, hint_depth, region)
    w_right = decisive & ((w2 >= 0.5) == truth_second)
    decided = decisive & ((2.0 * w2 - 1.0).abs() >= DECIDED)
    target_wrong = decisive & matched & (hint_second != truth_second)
    masks = {
        "decisive": decisive,
        "w_right": w_right,
        "w_decided": decided,
        "w_decided_right": decided & w_right,
        "target_wrong": target_wrong,
        "w_right_target_wrong": target_wrong & w_right,
    }
    return {key: int(masks[key].sum()) for key in WEIGHT_COUNTS}


def weight_shares(counts: dict[str, int]) -> dict[str, float]:
    """Percentages of :func:`weight_counts`, each of its base (:data:`WEIGHT_BASES`, else the decisive pixels)."""
    return {key: 100.0 * counts[key] / max(counts[WEIGHT_BASES.get(key, "decisive")], 1) for key in WEIGHT_COUNTS[1:]}


def shares(counts: dict[str, int]) -> dict[str, float]:
    """Percentages: ``matched`` and every count that concerns all decisive pixels of the decisive ones,
    ``target_right`` and ``alpha_learnt`` of the matched ones."""
    out = {}
    for key in COUNTS[1:]:
        base = counts["matched"] if key in ("target_right", "alpha_learnt") else counts["decisive"]
        out[key] = 100.0 * counts[key] / max(base, 1)
    return out


@torch.no_grad()
def diagnose(run: Path, samples: int, lr_px: float | None = None, split: str = "val") -> dict[str, dict[str, float]]:
    scored = ScoredRun(run)
    method = scored.system.method
    sweep = method.hint_sweep  # the run's own: its model.depth_range (or output range) and window
    lr_check_px = sweep.lr_check_px if lr_px is None else lr_px
    dataset = run_split(scored, samples, split)
    regions = ("away from objects", "near objects")
    totals = {name: dict.fromkeys(COUNTS, 0) for name in regions}
    weight_totals = {name: dict.fromkeys(WEIGHT_COUNTS, 0) for name in regions}
    for index in range(len(dataset)):
        sample = dataset[index]
        gt = sample["depth_gt"][0]
        image = sample["inputs"]["0"][None]
        frames = sample["frames"]
        outputs = scored.system.depth_net(image)  # once: for the prediction and for the loss's weights
        prediction = method.predict(outputs[0], tuple(gt.shape), image)  # as system.predict_depth
        with captured_selection_weights() as captured:
            method(outputs, frames["0"][None], {"s": frames["s"][None]}, {"s": sample["T_stereo"][None]},
                   sample["K"][None])  # fmt: skip
        w2 = captured[0][0, 1]  # the finest scale's weights, at the input resolution (loss_resolution="full")
        if tuple(w2.shape) != tuple(gt.shape):
            raise ValueError(f"{run}: selection weights {tuple(w2.shape)} are not at the GT's {tuple(gt.shape)}")
        hint = stereo_hint(frames["s"][None], frames["0"][None], sample["K"][None], sample["T_stereo"][None],
                           sweep.depths, method.ssim_weight, window=sweep.window,
                           lr_check_px=lr_check_px)  # fmt: skip
        near_object = _window_any(object_mask(dataset, index))
        valid = gt > 0
        components, hint_depth = 1.0 / prediction["mu"][0], 1.0 / hint.disp[0, 0]
        matched = hint.error[0, 0] < INVALID_ERROR
        for name, region in (("away from objects", ~near_object & valid), ("near objects", near_object & valid)):
            counts = choice_counts(components, prediction["alpha"][0, 0], gt, hint_depth, matched, region)
            for key, value in counts.items():
                totals[name][key] += value
            counts = weight_counts(components, w2, gt, hint_depth, matched, region)
            for key, value in counts.items():
                weight_totals[name][key] += value
    return {name: shares(totals[name]) | weight_shares(weight_totals[name]) for name in regions}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--samples", type=int, default=32, help="validation samples")
    parser.add_argument("--lr-px", type=float, default=None, help="left-right check of the hint (default: the run's)")
    parser.add_argument(
        "--split", default="val", choices=["val", "train"], help="val, or the run's first training scenes (fit)"
    )
    args = parser.parse_args()
    for run in args.runs:
        for name, values in diagnose(run, args.samples, args.lr_px, args.split).items():
            print(run.name, args.split, name, {key: round(value, 1) for key, value in values.items()}, flush=True)


if __name__ == "__main__":
    main()
