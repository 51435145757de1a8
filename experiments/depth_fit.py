"""Can the depth network draw the synthetic outlines at the reproduction's budget when it is told the true depth?

Section 11 of docs/results/synthetic.md found the stereo hint right at two thirds of the boundary pixels, winning
against the prediction at 97 % of them, and every model trained on it still flying at 54-63 % of them. This script
asks whether the network can follow a sharp target at all at this budget: it runs the normal training task
(``mixdepth.cli.train``: the same preset, data, augmentation, optimiser, steps, checkpoints and test-after-fit)
with the baseline's self-supervised loss replaced by a supervised one, ``|log disp - log(1 / depth_gt)|`` at every
valid ground-truth pixel, averaged over the decoder's scales (each upsampled bilinearly to the ground truth's
size, as the photometric loss compares them). The FlyingPoints of that run bound what any loss can reach with this
network and budget: if the ground truth itself does not give sharp outlines, the benchmark cannot reward a method
that gives them.

A capacity check on synthetic data with dense ground truth, never a recipe (the model=baseline method only):

    python experiments/depth_fit.py experiment=synthetic_repro model=baseline mode=S hydra.run.dir=logs/research/NAME
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from mixdepth.cli import train as train_cli
from mixdepth.methods.baseline import BaselineMethod
from mixdepth.system import DepthSystem


def supervised_losses(self: DepthSystem, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The loss of this check in place of :meth:`DepthSystem.compute_losses` (see the module docstring)."""
    if not isinstance(self.method, BaselineMethod):
        raise ValueError(f"depth_fit.py trains model=baseline only, got {type(self.method).__name__}")
    if "depth_gt" not in batch:
        raise KeyError("depth_fit.py needs ground-truth depth ('depth_gt') in the training batches (synthetic data)")
    gt = batch["depth_gt"]
    valid = gt > 0
    log_disp_gt = -gt.clamp(min=1e-6).log()
    per_scale = []
    for raw in self.depth_net(batch["inputs"]["0"]):
        disp = F.interpolate(self.method.decode(raw), size=tuple(gt.shape[-2:]), mode="bilinear", align_corners=False)
        per_scale.append((disp.clamp(min=1e-12).log() - log_disp_gt).abs()[valid].mean())
    loss = torch.stack(per_scale).mean()
    return {"loss": loss, "loss/supervised": loss.detach(), "loss/supervised_finest": per_scale[0].detach()}


if __name__ == "__main__":
    DepthSystem.compute_losses = supervised_losses
    train_cli.main()
