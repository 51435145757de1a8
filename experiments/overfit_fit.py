"""Can the depth network draw a sharp step at all? Fit a few synthetic training images to their ground truth.

Section 12 of docs/results/synthetic.md found the network of the reproduction preset flying at 57-64 % of the
outline pixels on the test split even when it is trained on the ground truth (``experiments/depth_fit.py``). That
mixes three causes: the network cannot represent a step (architecture), it has not been trained long enough
(budget), or what it learnt on the training scenes does not carry to the test scenes (generalisation). This script
takes the first causes apart: it fits a handful of training images (no augmentation, the whole set in every step,
Adam) with the same supervised loss as ``depth_fit.py`` and reports, every ``--eval-every`` steps, FlyingPoints and
AbsRel *on those same images*. If they stay high here, the network cannot draw the steps however it is trained.
``--loss self`` fits the same images with the method's own self-supervised training loss instead (the config's
model and mode, its stereo partner or frames, no augmentation), the check of whether the self-supervised selection
draws the outlines a network told the truth draws when both fit the same few scenes.
At the end it prints where the prediction lies at the discontinuity pixels, as the fraction ``t = (pred - fg) /
(bg - fg)`` of the gap (FlyingPoints counts ``0.1 < t < 0.9``), for the pixels of the foreground side and of the
background side apart (the background side also split by whether the stereo partner sees it,
:func:`partner_visibility`); for a mixture also what its two components hold there, which one inference selects
and which one the training loss's selection weight favours (:func:`component_roles`). ``--figure`` writes the
images, their ground truth and the fitted depth with the discontinuity pixels marked (red: flying, green: not).

The network is built from the training config (Hydra overrides as positional arguments) exactly as the training
task builds it. ``--upsample bilinear`` swaps the MD2 decoder's nearest-neighbour x2 upsampling for bilinear one
(a diagnostic switch, not a config option). Prints one Markdown row per evaluation; writes nothing but the figure and
``--save-state``'s file.

    python experiments/overfit_fit.py experiment=synthetic_repro model=baseline mode=S [--images 8] [--steps 1000]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from boundary_breakdown import _flying, captured_selection_weights, step_sides, write_grid
from depth_fit import supervised_losses
from hydra.utils import instantiate
from omegaconf import DictConfig
from torch.utils.data import default_collate

from mixdepth.config import compose_config
from mixdepth.data.synthetic import SyntheticDataset
from mixdepth.evaluation.metrics.flying_points import depth_discontinuities, flying_points_counts
from mixdepth.methods.mixture import MixtureMethod
from mixdepth.networks import md2_decoder
from mixdepth.system import DepthSystem
from mixdepth.viz.colormaps import colorize_depth, disparity_range, to_uint8_image

T_BINS = (0.0, 0.1, 0.5, 0.9, 1.0)
# The intervals' labels, the column names of every gap table ("0-0.1", ...).
GAP_INTERVALS = tuple(f"{lo:g}-{hi:g}" for lo, hi in zip(T_BINS, T_BINS[1:], strict=False))


def gap_fraction(depth: torch.Tensor, fg: torch.Tensor, bg: torch.Tensor) -> torch.Tensor:
    """Where ``depth`` lies in an outline's gap, ``t = (depth - fg) / (bg - fg)`` clipped to [0, 1], in float64
    (``fg``, ``bg``: the window's foreground and background depths, broadcast against ``depth``)."""
    return ((depth.double() - fg) / (bg - fg)).clamp(0.0, 1.0)


def bilinear2x(x: torch.Tensor) -> torch.Tensor:
    """``(B, C, H, W)`` -> ``(B, C, 2H, 2W)`` bilinear (the ``--upsample bilinear`` replacement)."""
    return F.interpolate(x, scale_factor=2.0, mode="bilinear", align_corners=False)


@torch.no_grad()
def predict(system: DepthSystem, images: torch.Tensor) -> torch.Tensor:
    """Depth ``(N, 1, H, W)`` of ``system`` for ``images`` ``(N, 3, H, W)``, in eval mode (its mode restored)."""
    training = system.training
    depth = system.eval().predict_depth(images)["depth"]
    system.train(training)
    return depth


@torch.no_grad()
def score(depth: torch.Tensor, gt: torch.Tensor) -> tuple[float, float]:
    """Pooled FlyingPoints (%) and mean AbsRel (%) of ``depth`` against ``gt``, both ``(N, 1, H, W)`` (no median
    scaling: the fit is metric)."""
    flying = pixels = 0
    abs_rel = []
    for pred_i, gt_i in zip(depth[:, 0], gt[:, 0], strict=True):
        f, p = flying_points_counts(pred_i, gt_i)
        flying, pixels = flying + f, pixels + p
        valid = gt_i > 0
        abs_rel.append(((pred_i[valid] - gt_i[valid]).abs() / gt_i[valid]).mean())
    return 100.0 * flying / max(pixels, 1), 100.0 * float(torch.stack(abs_rel).mean())


# Where the stereo partner sees a pixel (partner_visibility's codes) and the row names of the split gap table.
SEEN, HIDDEN, OUT_OF_VIEW = 0, 1, 2
BACKGROUND_ROWS = {
    SEEN: "background side, seen by the partner",
    HIDDEN: "background side, hidden behind the foreground",
    OUT_OF_VIEW: "background side, out of the partner's view",
}


@torch.no_grad()
def partner_visibility(gt: torch.Tensor, K: torch.Tensor, T_stereo: torch.Tensor) -> torch.Tensor:
    """Where a rectified stereo partner sees each pixel of the target, from the target's ground-truth depth.

    The pixel at column ``u`` lands at ``u' = u + fx t_x / depth`` in the partner (``T_stereo = T_src_from_tgt``, a
    pure translation ``t_x``). It is hidden when a pixel on the side the partner moves towards lands less than half a
    pixel to the right of it (for ``t_x < 0``, the right camera: ``min_{q > u} u'(q) < u'(u) + 0.5``, the ordering
    violated, so a nearer surface covers it), and out of view when ``u'`` leaves ``[-0.5, W - 0.5]``.

    Args:
        gt: ``(H, W)`` depth in metres, positive.
        K: ``(3, 3)`` intrinsics.
        T_stereo: ``(4, 4)`` target-to-partner transform, a translation along x only.

    Returns:
        ``(H, W)`` long: ``SEEN`` (0), ``HIDDEN`` (1) or ``OUT_OF_VIEW`` (2).
    """
    if gt.ndim != 2 or not bool((gt > 0).all()):
        raise ValueError(f"gt must be an (H, W) map of positive depths, got shape {tuple(gt.shape)}")
    T = T_stereo.double()
    tx = float(T[0, 3])
    rectified = torch.allclose(T[:3, :3], torch.eye(3, dtype=T.dtype)) and float(T[1:3, 3].abs().max()) < 1e-9
    if not rectified or tx == 0:
        raise ValueError(f"T_stereo must be a translation along x only (a rectified pair), got {T.tolist()}")
    width = gt.shape[-1]
    landing = torch.arange(width, dtype=torch.float64) + float(K[0, 0]) * tx / gt.double()
    if tx > 0:  # a partner on the left: mirror the rows so that the occluders again lie to the right
        landing = (width - 1) - landing.flip(-1)
    # min over q > u of landing(q): a reversed running minimum, shifted by one column
    after = landing.flip(-1).cummin(dim=-1).values.flip(-1)
    after = torch.cat([after[:, 1:], torch.full_like(after[:, :1], torch.inf)], dim=-1)
    codes = torch.where(after < landing + 0.5, HIDDEN, SEEN)
    codes = torch.where((landing < -0.5) | (landing > width - 0.5), OUT_OF_VIEW, codes)
    return codes.flip(-1) if tx > 0 else codes


def batch_visibility(gt: torch.Tensor, K: torch.Tensor, T_stereo: torch.Tensor) -> torch.Tensor:
    """:func:`partner_visibility` of each image: ``gt`` ``(N, 1, H, W)``, ``K`` ``(N, 3, 3)``, ``T_stereo`` ``(N, 4,
    4)`` -> ``(N, H, W)``."""
    return torch.stack([partner_visibility(g[0], k, T) for g, k, T in zip(gt, K, T_stereo, strict=True)])


@torch.no_grad()
def gap_positions(
    depth: torch.Tensor, gt: torch.Tensor, visibility: torch.Tensor | None = None
) -> dict[str, list[float]]:
    """Share (%) of the discontinuity pixels of each side whose prediction lies in each ``T_BINS`` interval of
    ``t = (pred - fg) / (bg - fg)`` (clipped to [0, 1]); ``depth`` and ``gt`` ``(N, 1, H, W)``. With
    ``visibility`` (``(N, H, W)``, :func:`partner_visibility`'s codes) the background side is also split by where
    the stereo partner sees it (``BACKGROUND_ROWS``)."""
    positions: dict[str, list[torch.Tensor]] = {"foreground side": [], "background side": []}
    if visibility is not None:
        positions.update({row: [] for row in BACKGROUND_ROWS.values()})
    for i, (pred_i, gt_i) in enumerate(zip(depth[:, 0], gt[:, 0], strict=True)):
        near, far, fg, bg = step_sides(gt_i)
        t = gap_fraction(pred_i, fg, bg)
        positions["foreground side"].append(t[near])
        positions["background side"].append(t[far])
        if visibility is not None:
            for code, row in BACKGROUND_ROWS.items():
                positions[row].append(t[far & (visibility[i] == code)])
    edges = torch.tensor(T_BINS, dtype=torch.float64)
    shares = {}
    for side, values in positions.items():
        t = torch.cat(values)
        counts = torch.histogram(t, bins=edges).hist
        shares[side] = (100.0 * counts / max(len(t), 1)).tolist()
    return shares


@torch.no_grad()
def background_visibility_shares(gt: torch.Tensor, visibility: torch.Tensor) -> dict[str, float]:
    """Share (%) of the background-side discontinuity pixels in each ``BACKGROUND_ROWS`` class; ``gt`` ``(N, 1, H,
    W)``, ``visibility`` ``(N, H, W)``."""
    counts = dict.fromkeys(BACKGROUND_ROWS.values(), 0)
    for gt_i, visibility_i in zip(gt[:, 0], visibility, strict=True):
        background = step_sides(gt_i)[1]
        for code, row in BACKGROUND_ROWS.items():
            counts[row] += int((background & (visibility_i == code)).sum())
    total = max(sum(counts.values()), 1)
    return {row: 100.0 * count / total for row, count in counts.items()}


COMPONENT_COLUMNS = (
    "background held",
    "foreground held",
    "farther selected",
    "w favours farther",
    "selection follows w",
    "farther selected, where background held",
    "w favours farther, where background held",
)


@torch.no_grad()
def component_roles(
    components: torch.Tensor,
    selected: torch.Tensor,
    w2: torch.Tensor,
    gt: torch.Tensor,
    visibility: torch.Tensor | None = None,
) -> dict[str, list[float]]:
    """What the mixture's two components hold at each side of the outlines, which one inference selects and which
        one the training loss's selection weight favours.

        Per pixel of each side (rows as :func:`gap_positions`) the components' gap positions ``t_k = (depth_k - fg) /
        (bg - fg)`` (clipped to [0, 1]) name the *farther* component (the larger ``t``). Columns (``COMPONENT_COLUMNS``,
        % of the row's pixels): a component within a tenth of the gap of the background (``max t > 0.9``) / of the
        foreground (``min t < 0.1``); inference selects the farther one; the weight ``w`` of the farther one exceeds
        0.5; the selected component is the one ``w`` favours; the third and fourth again, as shares of the pixels where
    the background is held (0 where it is held nowhere). On the background side a pixel needs the farther component
        at the background, selected; if it is held but not selected, the selection fails, if it is not held, the
        components do.

        Args:
            components: ``(N, 2, H, W)`` depth of each component.
            selected: ``(N, H, W)`` long, the component inference selects (0 or 1).
            w2: ``(N, H, W)`` training selection weight of component 2 (index 1).
            gt: ``(N, 1, H, W)`` ground-truth depth.
            visibility: optional ``(N, H, W)`` :func:`partner_visibility` codes.

        Returns:
            row name -> the ``COMPONENT_COLUMNS`` shares, and ``"<row> pixels"`` -> ``[the row's pixel count]``.
    """
    n, _, h, w = components.shape
    if components.shape[1] != 2 or selected.shape != (n, h, w) or w2.shape != (n, h, w) or gt.shape != (n, 1, h, w):
        raise ValueError(
            f"components (N, 2, H, W), selected and w2 (N, H, W), gt (N, 1, H, W) expected, got "
            f"{tuple(components.shape)}, {tuple(selected.shape)}, {tuple(w2.shape)}, {tuple(gt.shape)}"
        )
    rows: dict[str, list[torch.Tensor]] = {"foreground side": [], "background side": []}
    if visibility is not None:
        rows.update({row: [] for row in BACKGROUND_ROWS.values()})
    for i in range(n):
        near, far, fg, bg = step_sides(gt[i, 0])
        t = gap_fraction(components[i], fg, bg)  # (2, H, W)
        farther = (t[1] > t[0]).long()
        w_farther = torch.where(farther == 1, w2[i].double(), 1.0 - w2[i].double())
        favoured = (w2[i] > 0.5).long()
        columns = torch.stack(
            [
                t.max(0).values > 0.9,
                t.min(0).values < 0.1,
                selected[i] == farther,
                w_farther > 0.5,
                selected[i] == favoured,
            ]
        )  # (5, H, W); the conditional columns are formed from the first, third and fourth below
        rows["foreground side"].append(columns[:, near])
        rows["background side"].append(columns[:, far])
        if visibility is not None:
            for code, row in BACKGROUND_ROWS.items():
                rows[row].append(columns[:, far & (visibility[i] == code)])
    shares = {}
    for row, values in rows.items():
        flags = torch.cat(values, dim=1).double()
        held = flags[0]
        conditional = 100.0 * (flags[2:4] * held).sum(1) / max(float(held.sum()), 1.0)
        shares[row] = (100.0 * flags.sum(1) / max(flags.shape[1], 1)).tolist() + conditional.tolist()
        shares[f"{row} pixels"] = [float(flags.shape[1])]
    return shares


@torch.no_grad()
def mixture_state(system: DepthSystem, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The mixture's components ``(N, 2, H, W)`` (depth), selected component ``(N, H, W)`` and the training loss's
    finest-scale selection weight of component 2 ``(N, H, W)`` for ``batch``, all in eval mode (its mode restored)."""
    training = system.training
    system.eval()
    try:
        outputs = system.predict_depth(batch["inputs"]["0"])
        components = 1.0 / outputs["mu"]
        selected = outputs["second"][:, 0].long()
        with captured_selection_weights() as captured:
            system.compute_losses(batch)
        w2 = captured[0][:, 1]
    finally:
        system.train(training)
    if w2.shape != selected.shape:
        shapes = f"{tuple(w2.shape)} against {tuple(selected.shape)}"
        raise RuntimeError(f"the finest-scale selection weights do not match the prediction: {shapes}")
    return components, selected, w2


def fit_batch(cfg: DictConfig, count: int, loss: str) -> dict[str, Any]:
    """The first ``count`` training scenes of the synthetic dataset's default seed as one batch, without
    augmentation: with the stereo partner for ``loss="gt"`` (not trained on, its ``T_stereo`` feeds the visibility
    split), the config's mode's sources for ``"self"``."""
    frame_ids = tuple(cfg.mode.source_ids) if loss == "self" else ("s",)
    dataset = SyntheticDataset("train", count, cfg.data.height, cfg.data.width, frame_ids)
    return default_collate([dataset[i] for i in range(len(dataset))])


def training_loss(system: DepthSystem, batch: dict[str, Any], loss: str) -> torch.Tensor:
    """``loss="gt"``: ``depth_fit.py``'s supervised loss; ``"self"``: the method's own training loss, which never
    reads ``batch["depth_gt"]``."""
    if loss == "gt":
        return supervised_losses(system, batch)["loss"]
    if loss == "self":
        return system.compute_losses(batch)["loss"]
    raise ValueError(f"loss must be 'gt' or 'self', got {loss!r}")


def write_figure(path: Path, images: torch.Tensor, depth: torch.Tensor, gt: torch.Tensor) -> None:
    """Per image a row: the input, the ground truth, the fitted depth with its discontinuity pixels marked."""
    rows = []
    for image, pred_i, gt_i in zip(images, depth[:, 0], gt[:, 0], strict=True):
        disp_range = disparity_range([gt_i, pred_i])
        mask, fg, bg = depth_discontinuities(gt_i)
        flying = _flying(pred_i, mask, fg, bg)
        tile = colorize_depth(pred_i, disp_range=disp_range)
        tile[(mask & ~flying).numpy()] = (0, 200, 0)
        tile[flying.numpy()] = (230, 0, 0)
        rows.append(np.concatenate([to_uint8_image(image), colorize_depth(gt_i, disp_range=disp_range), tile], 1))
    write_grid(rows, path, zoom=2)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("overrides", nargs="*", help="Hydra overrides of the training config")
    parser.add_argument("--images", type=int, default=8, help="training images fitted (all in every step)")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--lr", type=float, default=None, help="default: the config's optimizer.lr")
    parser.add_argument("--eval-every", type=int, default=100)
    parser.add_argument("--upsample", choices=("nearest", "bilinear"), default="nearest")
    parser.add_argument(
        "--loss",
        choices=("gt", "self"),
        default="gt",
        help="gt: depth_fit.py's supervised loss; self: the method's own self-supervised training loss",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--figure", type=Path, default=None, help="PNG of the first images' fit (must not exist)")
    parser.add_argument("--figure-images", type=int, default=2)
    parser.add_argument(
        "--save-state",
        type=Path,
        default=None,
        help="torch file (must not exist): the fitted weights, the batch's ground truth and visibility and, for a "
        "mixture, its components, selection and training weights, for later analysis",
    )
    args = parser.parse_intermixed_args()
    if args.images < 1 or args.steps < 1 or args.eval_every < 1:
        parser.error("--images, --steps and --eval-every must be positive")
    for path in (args.figure, args.save_state):
        if path is not None and path.exists():
            parser.error(f"{path} exists; not overwriting")

    cfg = compose_config("train", args.overrides)
    if args.loss == "self" and "s" not in cfg.mode.source_ids:
        # Scored without median scaling: only a stereo partner makes the self-supervised depth metric.
        parser.error(f"--loss self needs a mode with the stereo partner (S or MS), got sources {cfg.mode.source_ids}")
    if args.upsample == "bilinear":
        md2_decoder.upsample2x = bilinear2x
    torch.manual_seed(args.seed)
    system: DepthSystem = instantiate(cfg.system)
    batch = fit_batch(cfg, args.images, args.loss)
    images, gt = batch["inputs"]["0"], batch["depth_gt"]
    trainable = [p for p in system.parameters() if p.requires_grad]  # the pose net too in modes M and MS
    optimiser = torch.optim.Adam(trainable, lr=args.lr or float(cfg.optimizer.lr))
    print(
        f"{args.images} training images, {cfg.data.height}x{cfg.data.width}, upsample={args.upsample}, loss={args.loss}"
    )
    print("| step | loss | FlyingPoints | AbsRel | s |")
    print("|---|---|---|---|---|")
    start = time.perf_counter()
    loss = torch.tensor(float("nan"))
    for step in range(args.steps + 1):
        if step % args.eval_every == 0 or step == args.steps:
            depth = predict(system, images)  # the one after the final step also feeds the gap table and figure
            flying, abs_rel = score(depth, gt)
            seconds = time.perf_counter() - start
            print(f"| {step} | {float(loss.detach()):.4f} | {flying:.1f} | {abs_rel:.1f} | {seconds:.0f} |")
        if step == args.steps:
            break
        system.apply_schedules(step)
        loss = training_loss(system, batch, args.loss)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()

    visibility = batch_visibility(gt, batch["K"], batch["T_stereo"])
    header = " | ".join(GAP_INTERVALS)
    print("\nwhere the prediction lies in the gap, t = (pred - fg) / (bg - fg), % of the side's pixels")
    print(f"| side | {header} |")
    print("|---" * (len(T_BINS)) + "|")
    for side, shares in gap_positions(depth, gt, visibility).items():
        print(f"| {side} | " + " | ".join(f"{share:.1f}" for share in shares) + " |")
    split = ", ".join(f"{row}: {share:.1f} %" for row, share in background_visibility_shares(gt, visibility).items())
    print(f"background-side pixels: {split}")
    state = {"state_dict": system.state_dict(), "overrides": args.overrides, "depth": depth, "depth_gt": gt}
    state["visibility"] = visibility
    if isinstance(system.method, MixtureMethod):
        components, selected, w2 = mixture_state(system, batch)
        state.update(components=components, selected=selected, w2=w2)
        roles = component_roles(components, selected, w2, gt, visibility)
        print("\nthe components at the discontinuity pixels (% of the row's pixels; farther = the larger t)")
        print(f"| row | pixels | {' | '.join(COMPONENT_COLUMNS)} |")
        print("|---" * (len(COMPONENT_COLUMNS) + 2) + "|")
        for row, shares in roles.items():
            if not row.endswith(" pixels"):
                count = int(roles[f"{row} pixels"][0])
                print(f"| {row} | {count} | " + " | ".join(f"{share:.1f}" for share in shares) + " |")
    if args.save_state is not None:
        torch.save(state, args.save_state)
        print(f"wrote {args.save_state}")
    if args.figure is not None:
        count = min(args.figure_images, len(images))
        write_figure(args.figure, images[:count], depth[:count], gt[:count])
        print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
