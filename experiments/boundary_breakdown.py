"""Where do the flying points lie? FlyingPoints split by the kind of ground-truth discontinuity (synthetic data).

The synthetic renderer knows which surface every pixel shows. A GT discontinuity pixel is an *object* boundary when
its 3x3 window touches a box (car, cabin, pole, sign, pedestrian) and a *structure* boundary otherwise (roof lines,
facade ends, the far wall). For each run this prints, on the test split and with the evaluation protocol's scaling:

* how many discontinuity pixels of each kind there are;
* FlyingPoints at each kind, for the selected depth and (mixtures) the per-pixel oracle component;
* AbsRel inside the objects (object pixels whose 3x3 window is all object) against the rest: whether the model
  resolves the objects at all. If it does not, no selection can remove their flying points.
* for mixtures, away from the objects: AbsRel of the per-pixel oracle and of each component, the share of pixels
  where the components differ by more than 10 % of the GT depth, and how often the selection takes the worse one
  there: whether the mixture's price away from objects is its choice or its components.

No training, no change to any run or metric: a reading aid for docs/results/synthetic.md.

    python experiments/boundary_breakdown.py logs/research/RUN [...] [--checkpoint best|last] [--output FILE]
    python experiments/boundary_breakdown.py RUN_A RUN_B --figure FILE.png [--images 0 1 2] [--sides]

A run may carry inference options of its method after ``@`` (``RUN@alpha_guide_radius=8,alpha_guide_eps=1e-4``):
the same checkpoint is then scored with them, so one call compares a model with and without an inference rule.
"""

from __future__ import annotations

import argparse
import contextlib
import json
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from hydra.utils import instantiate
from omegaconf import OmegaConf

import mixdepth.methods.mixture as mixture_module
from mixdepth.checkpoint import load_system
from mixdepth.data.synthetic_render import render_view
from mixdepth.evaluation.metrics.flying_points import depth_discontinuities
from mixdepth.evaluation.protocol import protocol_depth
from mixdepth.viz.colormaps import colorize_depth, disparity_range, to_uint8_image

# GT depth bins of the object-interior AbsRel: does resolving an object depend on its distance (i.e. its size)?
DEPTH_BINS = ((0.0, 10.0), (10.0, 20.0), (20.0, 1000.0))


@contextlib.contextmanager
def captured_selection_weights() -> Iterator[list[torch.Tensor]]:
    """Within the block, every ``(B, 2, H, W)`` selection weight the mixture's loss computes is appended to the
    yielded list (one per scale and loss call, in order); the loss itself is unchanged."""
    captured: list[torch.Tensor] = []
    original = mixture_module.selection_weights

    def capture(*args, **kwargs):
        weights = original(*args, **kwargs)
        captured.append(weights)
        return weights

    mixture_module.selection_weights = capture
    try:
        yield captured
    finally:
        mixture_module.selection_weights = original


def object_mask(dataset, index: int) -> torch.Tensor:
    """``(H, W)`` bool: the target view's pixel-centre ray hits a box."""
    scene = dataset.scene(index)
    view = render_view(
        scene, dataset._K, scene.cam_to_world["0"], dataset.height, dataset.width, with_image=False, with_depth=True
    )
    return torch.from_numpy(np.isin(view.material, scene.box_material))


# The flying test's margin, a fraction of the depth gap (the default rel_margin of the FlyingPoints metric).
FLYING_MARGIN = 0.1


def _window_any(mask: torch.Tensor) -> torch.Tensor:
    return F.max_pool2d(mask[None, None].float(), 3, stride=1, padding=1)[0, 0] > 0


def _flying(depth: torch.Tensor, mask: torch.Tensor, fg: torch.Tensor, bg: torch.Tensor) -> torch.Tensor:
    margin = FLYING_MARGIN * (bg - fg)
    return mask & (depth.double() > fg + margin) & (depth.double() < bg - margin)


def _near_side(gt: torch.Tensor, fg: torch.Tensor, bg: torch.Tensor) -> torch.Tensor:
    """``(H, W)`` bool: the pixel's GT depth is nearer its 3x3 window's foreground than its background."""
    return gt.double() < (fg + bg) / 2


def step_sides(gt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """``(near, far, fg, bg)`` of a ground-truth depth ``(H, W)``: its discontinuity pixels on the foreground side
    and on the background side (``_near_side``), and the 3x3 window's foreground and background depths
    (``depth_discontinuities``)."""
    mask, fg, bg = depth_discontinuities(gt)
    near = _near_side(gt, fg, bg)
    return mask & near, mask & ~near, fg, bg


def _other_side(
    depth: torch.Tensor, mask: torch.Tensor, fg: torch.Tensor, bg: torch.Tensor, near: bool | torch.Tensor
) -> torch.Tensor:
    """Pixels of ``mask`` whose depth is at the other side's depth or beyond it (the flying test's margin).

    Args:
        depth, fg, bg: ``(H, W)`` depth, and the 3x3 window's GT foreground and background depths.
        mask: ``(H, W)`` bool, the pixels to test.
        near: whether the pixels are on the near side: one bool for all, or an ``(H, W)`` bool map.

    Returns:
        ``(H, W)`` bool.
    """
    margin = FLYING_MARGIN * (bg - fg)
    depth = depth.double()
    return mask & torch.where(torch.as_tensor(near), depth >= bg - margin, depth <= fg + margin)


def run_spec(spec: str) -> tuple[Path, dict[str, float]]:
    """``"RUN"`` or ``"RUN@key=value,..."`` -> ``(RUN, {key: number})``: a run and inference options of its method."""
    path, _, options = str(spec).partition("@")
    parsed = {}
    for item in filter(None, options.split(",")):
        key, _, value = item.partition("=")  # without "=" the value is empty, which is no number
        try:
            parsed[key] = int(value) if value.lstrip("-").isdigit() else float(value)
        except ValueError:
            raise SystemExit(f"{spec}: option {item!r} must be key=number") from None
    return Path(path), parsed


class ScoredRun:
    """A run's best (or last) checkpoint with its test split, predicting as the evaluation protocol scores;
    ``run`` may carry inference options (:func:`run_spec`)."""

    def __init__(self, run: Path | str, checkpoint: str = "best"):
        run, options = run_spec(str(run))
        self.system, train_cfg = load_system(run / "checkpoints" / f"{checkpoint}.ckpt", inference=options)
        self.system.eval()
        data = OmegaConf.create(train_cfg["data"])
        self.dataset = instantiate(data.datamodule["test"])
        self.median_scaling = bool(train_cfg["mode"]["median_scaling"])
        self.range = (float(data.eval_min_depth), float(data.eval_max_depth))

    @torch.no_grad()
    def scored_components(self, index: int) -> dict[str, torch.Tensor | None]:
        """Test sample ``index`` as the protocol scores it: ``gt``, ``pred``, ``valid`` ``(H, W)`` and, for a mixture,
        ``components`` ``(2, H, W)`` (each component's depth, scaled as ``pred``) and ``alpha`` ``(H, W)``."""
        sample = self.dataset[index]
        gt = sample["depth_gt"][0]
        prediction = self.system.predict_depth(sample["inputs"]["0"][None], size=tuple(gt.shape))
        low, high = self.range
        if "mu" not in prediction:
            pred, valid = protocol_depth(prediction["depth"][0, 0], gt, low, high, self.median_scaling)
            return {"gt": gt, "pred": pred, "valid": valid, "components": None, "alpha": None}
        components = 1.0 / prediction["mu"][0].clamp(min=1e-12)
        pred, valid, components = protocol_depth(
            prediction["depth"][0, 0], gt, low, high, self.median_scaling, components
        )
        alpha = prediction["alpha"][0, 0]
        return {"gt": gt, "pred": pred, "valid": valid, "components": components, "alpha": alpha}

    def predict(self, index: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """``(gt, scored prediction, valid, oracle component or None)`` for test sample ``index``, each ``(H, W)``."""
        scored = self.scored_components(index)
        gt, components = scored["gt"], scored["components"]
        oracle = None if components is None else oracle_component(components, gt)
        return gt, scored["pred"], scored["valid"], oracle


def oracle_component(components: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """``(H, W)``: per pixel the one of the ``(2, H, W)`` component depths nearer the GT depth ``(H, W)``."""
    reference = gt.double()
    nearer_first = (components[0] - reference).abs() <= (components[1] - reference).abs()
    return torch.where(nearer_first, components[0], components[1])


def breakdown(run: Path, checkpoint: str) -> dict[str, float]:
    scored = ScoredRun(run, checkpoint)
    dataset = scored.dataset
    counts: dict[str, float] = {}

    def add(key: str, value: float) -> None:
        counts[key] = counts.get(key, 0.0) + float(value)

    for index in range(len(dataset)):
        prediction = scored.scored_components(index)
        gt, pred, valid, components = (prediction[key] for key in ("gt", "pred", "valid", "components"))
        oracle = None if components is None else oracle_component(components, gt)
        disc, fg, bg = depth_discontinuities(gt, valid)
        objects = object_mask(dataset, index)
        near_object = _window_any(objects)
        interior = ~_window_any(~objects) & valid
        rest = ~near_object & valid
        relative = (pred - gt).abs() / gt
        for kind, where in (("object", disc & near_object), ("structure", disc & ~near_object)):
            add(f"{kind}_disc", where.sum())
            add(f"{kind}_flying", _flying(pred, where, fg, bg).sum())
            if oracle is not None:
                add(f"{kind}_oracle_flying", _flying(oracle, where, fg, bg).sum())
        add("interior_pixels", interior.sum())
        add("interior_abs_rel", relative[interior].sum())
        for low_m, high_m in DEPTH_BINS:
            in_bin = interior & (gt >= low_m) & (gt < high_m)
            add(f"interior_pixels_{low_m:g}-{high_m:g}m", in_bin.sum())
            add(f"interior_abs_rel_{low_m:g}-{high_m:g}m", relative[in_bin].sum())
        add("rest_pixels", rest.sum())
        add("rest_abs_rel", relative[rest].sum())
        if components is not None:
            # Away from objects: is the mixture's price its choice (oracle far better than the selection) or its
            # components (both off)? "decisive" pixels: the components differ by more than 10 % of the GT depth.
            add("rest_oracle_abs_rel", ((oracle - gt).abs() / gt)[rest].sum())
            for k in range(2):
                add(f"rest_component{k + 1}_abs_rel", ((components[k] - gt).abs() / gt)[rest].sum())
            decisive = rest & ((components[0] - components[1]).abs() > 0.1 * gt)
            add("rest_decisive", decisive.sum())
            add("rest_decisive_wrong", (decisive & ((pred - oracle).abs() > 1e-6 * gt)).sum())

    result = {}
    total = counts["object_disc"] + counts["structure_disc"]
    for kind in ("object", "structure"):
        n = counts[f"{kind}_disc"]
        result[f"{kind}_share_of_discontinuities"] = 100.0 * n / total
        result[f"{kind}_FlyingPoints"] = 100.0 * counts[f"{kind}_flying"] / n
        if f"{kind}_oracle_flying" in counts:
            result[f"{kind}_OracleFlyingPoints"] = 100.0 * counts[f"{kind}_oracle_flying"] / n
    result["AbsRel_object_interior"] = 100.0 * counts["interior_abs_rel"] / counts["interior_pixels"]
    for low_m, high_m in DEPTH_BINS:
        name = f"{low_m:g}-{high_m:g}m"
        pixels = counts[f"interior_pixels_{name}"]
        result[f"share_of_object_interior_{name}"] = 100.0 * pixels / counts["interior_pixels"]
        result[f"AbsRel_object_interior_{name}"] = 100.0 * counts[f"interior_abs_rel_{name}"] / max(pixels, 1.0)
    result["AbsRel_away_from_objects"] = 100.0 * counts["rest_abs_rel"] / counts["rest_pixels"]
    if "rest_oracle_abs_rel" in counts:
        for name in ("oracle", "component1", "component2"):
            result[f"AbsRel_away_from_objects_{name}"] = 100.0 * counts[f"rest_{name}_abs_rel"] / counts["rest_pixels"]
        result["away_from_objects_decisive_share"] = 100.0 * counts["rest_decisive"] / counts["rest_pixels"]
        result["away_from_objects_decisive_wrong_choice"] = (
            100.0 * counts["rest_decisive_wrong"] / max(counts["rest_decisive"], 1.0)
        )
    return result


def figure(
    runs: list[Path], path: Path, indices: list[int], checkpoint: str = "best", zoom: int = 2, sides: bool = False
) -> None:
    """Per test image a row: the input, the GT depth, then each run's depth with the GT discontinuity pixels marked:
    red = flying at an object boundary, yellow = flying at a structure boundary, green = not flying. With ``sides``
    the pixels that are not flying split into green = on their own side and blue = given the other side's depth
    (an object pixel given the background, a background pixel given the foreground; see ``boundary_sides.py``)."""
    scored = [ScoredRun(run, checkpoint) for run in runs]
    rows = []
    for index in indices:
        predictions = [run.predict(index) for run in scored]  # each run predicts once per image
        gt = predictions[0][0]
        for run, (gt_run, *_) in zip(runs, predictions, strict=True):
            if not torch.equal(gt_run, gt):
                raise ValueError(f"{run} has another test split than {runs[0]}: the figure needs runs on the same data")
        disp_range = disparity_range([gt] + [pred for _, pred, _, _ in predictions])
        sample = scored[0].dataset[index]
        tiles = [to_uint8_image(sample["inputs"]["0"]), colorize_depth(gt, disp_range=disp_range)]
        near_object = _window_any(object_mask(scored[0].dataset, index))
        for _, pred, valid, _ in predictions:
            disc, fg, bg = depth_discontinuities(gt, valid)
            flying = _flying(pred, disc, fg, bg)
            tile = colorize_depth(pred, disp_range=disp_range)
            tile[(disc & ~flying).numpy()] = (0, 200, 0)
            if sides:
                tile[_other_side(pred, disc, fg, bg, _near_side(gt, fg, bg)).numpy()] = (40, 90, 255)
            tile[(flying & near_object).numpy()] = (230, 0, 0)
            tile[(flying & ~near_object).numpy()] = (255, 220, 0)
            tiles.append(tile)
        rows.append(np.concatenate(tiles, axis=1))
    write_grid(rows, path, zoom)


def write_grid(rows: list[np.ndarray], path: Path, zoom: int) -> None:
    """Stack the ``(h, w, 3)`` RGB rows of a figure, enlarge them ``zoom`` times (pixel repeat) and write a PNG."""
    grid = np.concatenate(rows, axis=0).repeat(zoom, axis=0).repeat(zoom, axis=1)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), grid[..., ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", help="run directories, each optionally RUN@key=value,...")
    parser.add_argument("--checkpoint", default="best", choices=["best", "last"])
    parser.add_argument("--output", type=Path, default=None, help="JSON file for the results (must not exist)")
    parser.add_argument("--figure", type=Path, default=None, help="PNG of the marked discontinuities (must not exist)")
    parser.add_argument("--images", type=int, nargs="+", default=[0, 1, 2], help="test images of the figure")
    parser.add_argument("--sides", action="store_true", help="figure: mark pixels given the other side's depth blue")
    args = parser.parse_args()
    for path in (args.output, args.figure):
        if path is not None and path.exists():
            raise SystemExit(f"{path} exists; not overwriting")
    if args.figure is not None:
        figure(args.runs, args.figure, args.images, args.checkpoint, sides=args.sides)
        print(f"wrote {args.figure}")
        if args.output is None:  # a figure alone; with --output the breakdown follows
            return
    results = {}
    for run in args.runs:
        name = Path(run).name
        results[name] = breakdown(run, args.checkpoint)
        print(name, json.dumps({k: round(v, 2) for k, v in results[name].items()}), flush=True)
    if args.output is not None:
        args.output.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
