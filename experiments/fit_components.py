"""Each fitted mixture component alone, the per-pixel oracle, and where both hypotheses are wrong.

Reads ``overfit_fit.py --save-state`` files of mixtures (``docs/results/synthetic.md``, section 17) and prints, per
file, FlyingPoints / AbsRel (%) of the selected depth, of each component alone and of the per-pixel oracle (the
component nearer the truth), then the pixels whose selected depth is more than 25 % off: their share, the share of
them where the other component is within 10 % (a wrong selection rather than wrong hypotheses), the median
selection weight ``w`` of the selected component there, and their share of the AbsRel sum.

    python experiments/fit_components.py logs/research/overfit_self3/*.pt
    python experiments/fit_components.py STATE.pt --figure FILE.png   # also overfit_fit.py's figure of that fit
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch
from overfit_fit import fit_batch, score, write_figure

from mixdepth.config import compose_config

BAD, RIGHT = 0.25, 0.10  # relative error of a wrong selected depth, and of a right other component


def relative_errors(components: torch.Tensor, gt: torch.Tensor) -> torch.Tensor:
    """``(N, 2, H, W)`` ``|d_k - gt| / gt`` of both components against ``gt`` ``(N, 1, H, W)`` (0 where no gt)."""
    valid = gt > 0
    return torch.where(valid, (components - gt).abs() / gt.clamp(min=1e-6), 0.0)


def component_scores(components: torch.Tensor, depth: torch.Tensor, gt: torch.Tensor) -> dict[str, tuple[float, float]]:
    """FlyingPoints and AbsRel (%) of the selected ``depth`` ``(N, 1, H, W)``, each of the ``components`` ``(N, 2, H,
    W)`` alone and the per-pixel oracle (the component nearer ``gt``; the first of equals)."""
    errors = relative_errors(components, gt)
    oracle = torch.where(errors[:, 0:1] <= errors[:, 1:2], components[:, 0:1], components[:, 1:2])
    return {
        "selected": score(depth, gt),
        "component 1": score(components[:, 0:1], gt),
        "component 2": score(components[:, 1:2], gt),
        "oracle": score(oracle, gt),
    }


def wrong_hypotheses(
    components: torch.Tensor, selected: torch.Tensor, w2: torch.Tensor, gt: torch.Tensor
) -> dict[str, float]:
    """Where the selected component (``selected`` ``(N, H, W)``, 0 or 1) is more than ``BAD`` off the truth.

    Returns the share of the valid pixels (%), the share of those where the other component is within ``RIGHT``
    (%), the median selection weight of the selected component there (``w2`` ``(N, H, W)`` is component 2's) and
    their share of the summed relative error (%).
    """
    valid = gt[:, 0] > 0
    errors = relative_errors(components, gt)
    chosen = selected[:, None].long()
    own = errors.gather(1, chosen)[:, 0]
    other = errors.gather(1, 1 - chosen)[:, 0]
    bad = valid & (own > BAD)
    weight = torch.where(selected == 1, w2, 1 - w2)
    count = max(int(bad.sum()), 1)
    return {
        "bad": 100.0 * float(bad.sum()) / max(int(valid.sum()), 1),
        "other right": 100.0 * float((bad & (other < RIGHT)).sum()) / count,
        "median w": float(weight[bad].median()) if bad.any() else float("nan"),
        "error share": 100.0 * float(own[bad].sum()) / max(float(own[valid].sum()), 1e-12),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("states", nargs="+", type=Path, help="overfit_fit.py --save-state files of mixtures")
    parser.add_argument("--figure", type=Path, default=None, help="PNG of one state's fit (must not exist)")
    args = parser.parse_args()
    if args.figure is not None and (len(args.states) != 1 or args.figure.exists()):
        parser.error(f"--figure takes one state and a new file; got {len(args.states)} states, {args.figure}")
    columns = ("selected", "component 1", "component 2", "oracle", "> 25 % off", "other within 10 %", "median w")
    print("| fit | " + " | ".join(columns) + " | error share |")
    print("|---" * (len(columns) + 2) + "|")
    for path in args.states:
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such file (write one with overfit_fit.py --save-state)")
        state = torch.load(path, map_location="cpu", weights_only=False)
        if "components" not in state:
            raise ValueError(f"{path} holds no mixture components (fitted with model=baseline?)")
        gt, components = state["depth_gt"], state["components"]
        scores = component_scores(components, state["depth"], gt)
        wrong = wrong_hypotheses(components, state["selected"], state["w2"], gt)
        cells = [f"{flying:.1f} / {abs_rel:.1f}" for flying, abs_rel in scores.values()]
        cells += [f"{wrong['bad']:.1f}", f"{wrong['other right']:.1f}", f"{wrong['median w']:.2f}"]
        cells.append(f"{wrong['error share']:.1f}")
        print(f"| {path.stem} | " + " | ".join(cells) + " |")
        if args.figure is not None:
            # The fitted images are the first training scenes of the state's own config (overfit_fit.fit_batch).
            images = fit_batch(compose_config("train", state["overrides"]), len(gt), "self")["inputs"]["0"]
            write_figure(args.figure, images, state["depth"], gt)
            print(f"wrote {args.figure}")


if __name__ == "__main__":
    main()
