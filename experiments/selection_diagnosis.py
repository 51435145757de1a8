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
is decided (``|2 w_2 - 1| >= 0.6``, ``--decided``) and right when decided, how often it is right where the hint's
target is wrong, and how often ``model.hint_alpha_decided_w`` at that confidence would teach the right component
(``deferred_right``). ``--sources`` reads ``w`` once per set of sources the loss compares against, the temporal
neighbours at their true poses (``-1,1`` alone, or ``-1,1,s`` as mode MS would with a perfect pose network): for
each set after the first, also how often it is right where the first set's ``w`` is wrong (would evidence from
other views rescue the stereo partner's choice?). ``--poses learned`` puts the temporal neighbours at the run's own
poses instead (its pose network and, where it trained with one, its yaw search): what the loss saw in training;
``--poses rotation`` (``translation``, ``speed``) the learned poses with that part true, as ``system.oracle_pose``
mixes them (no yaw search on a true rotation): which part of the learned pose costs the evidence.
``--pose-refinement N`` refines the learned poses by N steps of ``system.pose_refinement`` first.

No training, no change to any run or metric: a reading aid for docs/results/synthetic.md (sections 20, 30, 31).

    python experiments/selection_diagnosis.py logs/research/RUN [...] [--samples 32] [--lr-px PX] [--split train]
        [--sources=s --sources=-1,1 --sources=-1,1,s] [--decided 0.6] [--poses learned|rotation|...]

``--split train`` reads the run's first training scenes instead (un-augmented): whether alpha fits its target on
images it was trained on, or fits them and does not carry the choice to unseen scenes.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import torch
from boundary_breakdown import ScoredRun, _window_any, captured_selection_weights, object_mask
from boundary_sides import run_split
from torch.utils.data import default_collate

from mixdepth.losses.depth_hints import stereo_hint
from mixdepth.losses.reprojection import INVALID_ERROR

COUNTS = ("decisive", "matched", "target_right", "alpha_right", "alpha_learnt", "first_nearer", "truth_nearer",
          "alpha_nearer")  # fmt: skip
DECISIVE_GAP = 0.1  # components further apart than this fraction of the GT depth
WEIGHT_COUNTS = ("decisive", "w_right", "w_decided", "w_decided_right", "target_wrong", "w_right_target_wrong",
                 "matched", "deferred_right")  # fmt: skip
DECIDED = 0.6  # |2 w_2 - 1| at least this: w gives one component at least 80 %
# Each share's base among WEIGHT_COUNTS (the rest are shares of the decisive pixels).
WEIGHT_BASES = {"w_decided_right": "w_decided", "w_right_target_wrong": "target_wrong", "deferred_right": "matched"}
RESCUE_COUNTS = ("decisive", "first_wrong", "right_first_wrong")
# --poses: the true poses, the run's own, or its own with one part true (DepthSystem(oracle_pose=...)'s parts).
POSES = ("true", "learned", "rotation", "translation", "speed")


def _truth_masks(components: torch.Tensor, gt: torch.Tensor, region: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """``(H, W)`` bool: the decisive pixels of ``region`` and where component 2 is the one nearer the truth."""
    decisive = region & ((components[0] - components[1]).abs() > DECISIVE_GAP * gt)
    return decisive, (components[1] - gt).abs() < (components[0] - gt).abs()


def _choice_masks(
    components: torch.Tensor, gt: torch.Tensor, hint_depth: torch.Tensor, region: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(H, W)`` bool masks shared by the counts: the decisive pixels of ``region``, where component 2 is the one
    nearer the truth, and where it is the one nearer the hint (the hint's target; in log depth, as training)."""
    decisive, truth_second = _truth_masks(components, gt, region)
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
    region: torch.Tensor, decided_at: float = DECIDED,
) -> dict[str, int]:  # fmt: skip
    """Counts of :data:`WEIGHT_COUNTS` over the decisive pixels of ``region``: the photometric target's choice.

    Args:
        components, gt, hint_depth, matched, region: as in :func:`choice_counts`.
        w2: ``(H, W)`` the loss's selection weight of component 2 (its choice: ``w2 >= 0.5``).

    ``target_wrong`` counts the matched decisive pixels where the hint's target is not the component nearer the
    truth; ``w_right_target_wrong`` those of them where ``w`` chooses the nearer one; ``deferred_right`` the
    matched decisive pixels where ``model.hint_alpha_decided_w=decided_at`` would teach the nearer one (``w``'s
    choice where it is decided, ``|2 w_2 - 1| >= decided_at``, the hint's elsewhere).
    """
    decisive, truth_second, hint_second = _choice_masks(components, gt, hint_depth, region)
    w_right = decisive & ((w2 >= 0.5) == truth_second)
    decided = decisive & ((2.0 * w2 - 1.0).abs() >= decided_at)
    target_wrong = decisive & matched & (hint_second != truth_second)
    masks = {
        "decisive": decisive,
        "w_right": w_right,
        "w_decided": decided,
        "w_decided_right": decided & w_right,
        "target_wrong": target_wrong,
        "w_right_target_wrong": target_wrong & w_right,
        "matched": decisive & matched,
        "deferred_right": decisive & matched & torch.where(decided, w_right, hint_second == truth_second),
    }
    return {key: int(masks[key].sum()) for key in WEIGHT_COUNTS}


def rescue_counts(
    components: torch.Tensor, w2_first: torch.Tensor, w2_other: torch.Tensor, gt: torch.Tensor, region: torch.Tensor
) -> dict[str, int]:
    """Counts of :data:`RESCUE_COUNTS` over the decisive pixels of ``region``: where the first set of sources' ``w``
    chooses the component farther from the truth (``first_wrong``), how often another set's ``w`` chooses the nearer
    one (``right_first_wrong``).

    Args:
        components, gt, region: as in :func:`choice_counts`; ``w2_first``, ``w2_other``: ``(H, W)`` component 2's
            selection weight from the loss with each set of sources.
    """
    decisive, truth_second = _truth_masks(components, gt, region)
    first_wrong = decisive & ((w2_first >= 0.5) != truth_second)
    masks = {
        "decisive": decisive,
        "first_wrong": first_wrong,
        "right_first_wrong": first_wrong & ((w2_other >= 0.5) == truth_second),
    }
    return {key: int(masks[key].sum()) for key in RESCUE_COUNTS}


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


REGIONS = ("away from objects", "near objects")


def region_masks(dataset, index: int, gt: torch.Tensor) -> dict[str, torch.Tensor]:
    """``{region: (H, W) bool}``: the valid GT pixels away from the objects and near them (the object mask's 3x3
    window) of sample ``index``."""
    near_object, valid = _window_any(object_mask(dataset, index)), gt > 0
    return {REGIONS[0]: ~near_object & valid, REGIONS[1]: near_object & valid}


def run_hint(method, sample: dict, lr_check_px: float | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """The stereo hint swept as the run's training sweeps it (its depth range, SSIM weight, window and, unless
    ``lr_check_px`` overrides it, its left-right check): ``(H, W)`` hint depth and ``(H, W)`` bool where it matched."""
    sweep, frames = method.hint_sweep, sample["frames"]
    lr_check_px = sweep.lr_check_px if lr_check_px is None else lr_check_px
    hint = stereo_hint(frames["s"][None], frames["0"][None], sample["K"][None], sample["T_stereo"][None],
                       sweep.depths, method.ssim_weight, window=sweep.window, lr_check_px=lr_check_px)  # fmt: skip
    return 1.0 / hint.disp[0, 0], hint.error[0, 0] < INVALID_ERROR


def _loss_weights(
    system, outputs: list[torch.Tensor], sample: dict, sources: tuple[str, ...], poses: str = "true"
) -> torch.Tensor:
    """``(H, W)``: component 2's selection weight at the finest scale from the run's loss comparing the target with
    ``sources``: the stereo partner at its extrinsics, temporal neighbours at their true poses, or with ``poses =
    "learned"`` at the run's own (its pose network, corrected by its yaw search where the run used one)."""
    method, frames = system.method, sample["frames"]
    transforms = {fid: sample["T_stereo"] if fid == "s" else sample["poses_gt"][fid] for fid in sources}
    if poses == "learned" and any(fid != "s" for fid in sources):
        learned, _ = system.loss_transforms(default_collate([sample]), outputs)
        transforms = {fid: transforms[fid] if fid == "s" else learned[fid][0] for fid in sources}
    if "s" not in sources:  # the hint sweeps the stereo partner; w does not depend on it (eqs. 8-10)
        method = copy.copy(method)
        method.hint_weight, method.hint_alpha = 0.0, False
    with captured_selection_weights() as captured:
        method(outputs, frames["0"][None], {fid: frames[fid][None] for fid in sources},
               {fid: T[None] for fid, T in transforms.items()}, sample["K"][None])  # fmt: skip
    return captured[0][0, 1]  # at the input resolution (loss_resolution="full"; checked by the caller)


def _add(total: dict[str, int], counts: dict[str, int]) -> None:
    for key, value in counts.items():
        total[key] += value


def _source_set_name(sources: tuple[str, ...]) -> str:
    return ",".join(sources)


@torch.no_grad()
def diagnose(
    run: Path, samples: int, lr_px: float | None = None, split: str = "val",
    source_sets: tuple[tuple[str, ...], ...] = (("s",),), decided_at: float = DECIDED, poses: str = "true",
    pose_refinement: int | None = None,
) -> dict[str, dict[str, float]]:  # fmt: skip
    """Shares by region (:func:`shares`, :func:`weight_shares` of the first source set; for each other set the same
    weight shares and ``right where <first> wrong`` under the key prefix ``"<set>: "``)."""
    if not source_sets or "s" not in source_sets[0]:
        raise ValueError(f"the first source set must hold the stereo partner 's' (the hint's), got {source_sets}")
    if poses not in POSES:
        raise ValueError(f"poses must be one of {POSES}, got {poses!r}")
    scored = ScoredRun(run)
    method = scored.system.method
    temporal = sorted({fid for sources in source_sets for fid in sources if fid != "s"})
    if poses != "true" and temporal:
        missing = [fid for fid in temporal if fid not in scored.system.source_ids]
        if scored.system.pose_net is None or missing:
            raise ValueError(
                f"{run}: --poses {poses} needs a run trained with the temporal sources {temporal} (a pose network); "
                f"its sources are {list(scored.system.source_ids)}"
            )
    if pose_refinement is not None:
        if poses == "true":
            raise ValueError("pose_refinement refines the learned poses: give poses='learned' (or a part) with it")
        scored.system.pose_refinement = pose_refinement
    if poses in ("rotation", "translation", "speed"):
        scored.system.oracle_pose = poses
        scored.system.yaw_search = scored.system.yaw_search and poses != "rotation"
        poses = "learned"
    frame_ids = tuple(sorted({fid for sources in source_sets for fid in sources}))
    dataset = run_split(scored, samples, split, frame_ids)
    totals = {name: dict.fromkeys(COUNTS, 0) for name in REGIONS}
    weight_totals = {(name, sources): dict.fromkeys(WEIGHT_COUNTS, 0) for name in REGIONS for sources in source_sets}
    others = source_sets[1:]
    rescue_totals = {(name, sources): dict.fromkeys(RESCUE_COUNTS, 0) for name in REGIONS for sources in others}
    for index in range(len(dataset)):
        sample = dataset[index]
        gt = sample["depth_gt"][0]
        image = sample["inputs"]["0"][None]
        outputs = scored.system.depth_net(image)  # once: for the prediction and for the loss's weights
        prediction = method.predict(outputs[0], tuple(gt.shape), image)  # as system.predict_depth
        weights = {sources: _loss_weights(scored.system, outputs, sample, sources, poses) for sources in source_sets}
        w2_first = weights[source_sets[0]]
        if tuple(w2_first.shape) != tuple(gt.shape):
            raise ValueError(f"{run}: selection weights {tuple(w2_first.shape)} are not at the GT's {tuple(gt.shape)}")
        hint_depth, matched = run_hint(method, sample, lr_px)
        components = 1.0 / prediction["mu"][0]
        for name, region in region_masks(dataset, index, gt).items():
            _add(totals[name], choice_counts(components, prediction["alpha"][0, 0], gt, hint_depth, matched, region))
            for sources, w2 in weights.items():
                counts = weight_counts(components, w2, gt, hint_depth, matched, region, decided_at)
                _add(weight_totals[name, sources], counts)
                if sources in others:  # the first set against itself is never rescued
                    _add(rescue_totals[name, sources], rescue_counts(components, w2_first, w2, gt, region))
    first = _source_set_name(source_sets[0])
    results = {}
    for name in REGIONS:
        results[name] = shares(totals[name]) | weight_shares(weight_totals[name, source_sets[0]])
        for sources in source_sets[1:]:
            prefix = f"{_source_set_name(sources)}: "
            rescue = rescue_totals[name, sources]
            results[name] |= {prefix + key: value for key, value in weight_shares(weight_totals[name, sources]).items()}
            results[name][f"{prefix}right where {first} wrong"] = (
                100.0 * rescue["right_first_wrong"] / max(rescue["first_wrong"], 1)
            )
    return results


def _source_set(text: str) -> tuple[str, ...]:
    sources = tuple(fid.strip() for fid in text.split(",") if fid.strip())
    unknown = [fid for fid in sources if fid not in ("-1", "1", "s")]
    if not sources or unknown:
        raise argparse.ArgumentTypeError(f"a source set is frame ids among -1, 1, s joined by commas, got {text!r}")
    return sources


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--samples", type=int, default=32, help="validation samples")
    parser.add_argument("--lr-px", type=float, default=None, help="left-right check of the hint (default: the run's)")
    parser.add_argument(
        "--split", default="val", choices=["val", "train"], help="val, or the run's first training scenes (fit)"
    )
    parser.add_argument(
        "--sources", action="append", type=_source_set, default=None,
        help="a set of sources for w, repeated (the first must hold s; default s alone); temporal ones at their true "
        "poses; write --sources=-1,1 (with '=') for a set that starts with -1",
    )  # fmt: skip
    parser.add_argument(
        "--poses", default="true", choices=POSES,
        help="the temporal neighbours at their true poses, at the run's learned ones (its pose network and yaw "
        "search; a run trained in mode M or MS), or at the learned ones with the rotation, translation or speed true",
    )  # fmt: skip
    parser.add_argument(
        "--pose-refinement",
        type=int,
        default=None,
        help="with learned poses: this many Gauss-Newton steps of system.pose_refinement (default: the run's own)",
    )
    parser.add_argument(
        "--decided", type=float, default=DECIDED, help="|2 w_2 - 1| from which w counts as decided (default 0.6)"
    )
    args = parser.parse_args()
    source_sets = tuple(args.sources or [("s",)])
    for run in args.runs:
        for name, values in diagnose(
            run, args.samples, args.lr_px, args.split, source_sets, args.decided, args.poses, args.pose_refinement
        ).items():
            print(run.name, args.split, name, {key: round(value, 1) for key, value in values.items()}, flush=True)


if __name__ == "__main__":
    main()
