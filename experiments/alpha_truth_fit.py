"""Can alpha learn the choice at this budget when its target is right? The hinted mixture with alpha told the truth.

Section 20 of docs/results/synthetic.md finds that with ``model.hint_alpha=true`` alpha's target (the component
nearer the stereo hint) is right at 80-87 % of the pixels where the components differ, yet alpha agrees with it at
only 47-66 % of them and ``L_alpha`` stays near ``ln 2``. Either the target's remaining errors (the hint's noise)
stop alpha from learning, or the network cannot learn the choice at this budget whatever the target. This script
separates the two: it runs the normal training task (``mixdepth.cli.train``: preset, data, augmentation, optimiser,
steps, checkpoints, test-after-fit) with one change, ``L_alpha``'s target taken from the ground truth instead of
the hint (the component whose mean is nearer ``1 / depth_gt`` in log disparity, wherever the ground truth is
valid). Everything else, the hint's pull on the depth included, is the run's own self-supervised recipe. A
diagnostic on synthetic data with dense ground truth, never a recipe:

    python experiments/alpha_truth_fit.py experiment=synthetic_repro model=mixture mode=S model.hint_alpha=true \\
        [overrides] hydra.run.dir=logs/research/NAME
"""

from __future__ import annotations

from typing import Any

import torch

import mixdepth.methods.mixture_terms as terms_module  # where one scale's alpha targets are formed
from mixdepth.cli import train as train_cli
from mixdepth.losses.depth_hints import StereoHint
from mixdepth.losses.reprojection import INVALID_ERROR
from mixdepth.system import DepthSystem

_batch_truth: dict[str, torch.Tensor] = {}
_compute_losses = DepthSystem.compute_losses
_hint_alpha_targets = terms_module.hint_alpha_targets


def truth_as_hint(depth_gt: torch.Tensor) -> StereoHint:
    """``depth_gt`` ``(B, 1, H, W)`` as a :class:`StereoHint` matched wherever the ground truth is valid (> 0)."""
    valid = depth_gt > 0
    disp = torch.where(valid, 1.0 / depth_gt.clamp(min=1e-6), torch.ones_like(depth_gt))
    return StereoHint(disp, torch.where(valid, torch.zeros_like(disp), torch.full_like(disp, INVALID_ERROR)))


def losses_with_truth(self: DepthSystem, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
    """:meth:`DepthSystem.compute_losses` with the batch's ground truth kept for ``L_alpha``'s targets."""
    if "depth_gt" not in batch:
        raise KeyError("alpha_truth_fit.py needs ground-truth depth ('depth_gt') in the training batches (synthetic)")
    if not getattr(self.method, "hint_alpha", False):
        raise ValueError("alpha_truth_fit.py replaces the hint_alpha targets: run it with model.hint_alpha=true")
    _batch_truth["depth_gt"] = batch["depth_gt"]
    try:
        return _compute_losses(self, batch)
    finally:
        _batch_truth.clear()


def truth_alpha_targets(mu: torch.Tensor, hint: StereoHint, targets: torch.Tensor) -> torch.Tensor:
    """``hint_alpha_targets`` with the ground truth in place of the hint (during training steps only)."""
    depth_gt = _batch_truth.get("depth_gt")
    if depth_gt is None:  # outside a training step's loss: the method's own rule
        return _hint_alpha_targets(mu, hint, targets)
    if depth_gt.shape[-2:] != mu.shape[-2:]:
        raise ValueError(
            f"the ground truth {tuple(depth_gt.shape)} is not at the loss's resolution {tuple(mu.shape)}: "
            "run with model.loss_resolution=full"
        )
    return _hint_alpha_targets(mu, truth_as_hint(depth_gt.to(mu.dtype)), targets)


if __name__ == "__main__":
    DepthSystem.compute_losses = losses_with_truth
    terms_module.hint_alpha_targets = truth_alpha_targets
    train_cli.main()
