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

With ``model=mixture`` the same check is run for the two-component output under a selection told the truth:
per pixel and scale each component's error ``e_k = |log mu_k - log(1 / depth_gt)|``, the nearer component trains
(``L_mu = (1 - LOSER_SHARE) * min_k e_k + LOSER_SHARE * mean_k e_k``: a relaxed winner-take-all, so that the other
component is not left untrained where it never wins) and alpha learns which one is nearer (binary cross-entropy,
weighted by the config's ``model.alpha_weight``). Inference is the method's own (the component alpha selects). Its
FlyingPoints bound what the mixture's mechanism can give with this network and budget when the selection is right.

A capacity check on synthetic data with dense ground truth, never a recipe:

    python experiments/depth_fit.py experiment=synthetic_repro model=baseline mode=S hydra.run.dir=logs/research/NAME
    python experiments/depth_fit.py experiment=synthetic_repro model=mixture mode=S hydra.run.dir=logs/research/NAME
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn.functional as F

from mixdepth.cli import train as train_cli
from mixdepth.methods.baseline import BaselineMethod
from mixdepth.methods.mixture import MixtureMethod
from mixdepth.system import DepthSystem

# Share of the mean over both components in the mixture's L_mu (see the module docstring).
LOSER_SHARE = 0.05


def log_disparity_target(batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The batch's ground-truth depth, its valid mask and ``log(1 / depth_gt)``, each ``(B, 1, H, W)``."""
    if "depth_gt" not in batch:
        raise KeyError("depth_fit.py needs ground-truth depth ('depth_gt') in the training batches (synthetic data)")
    gt = batch["depth_gt"]
    return gt, gt > 0, -gt.clamp(min=1e-6).log()


def supervised_losses(self: DepthSystem, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The loss of this check in place of :meth:`DepthSystem.compute_losses` (see the module docstring)."""
    if isinstance(self.method, MixtureMethod):
        return supervised_mixture_losses(self, batch)
    if not isinstance(self.method, BaselineMethod):
        raise ValueError(f"depth_fit.py trains model=baseline or model=mixture, got {type(self.method).__name__}")
    gt, valid, log_disp_gt = log_disparity_target(batch)
    per_scale = []
    for raw in self.depth_net(batch["inputs"]["0"]):
        disp = F.interpolate(self.method.decode(raw), size=tuple(gt.shape[-2:]), mode="bilinear", align_corners=False)
        per_scale.append((disp.clamp(min=1e-12).log() - log_disp_gt).abs()[valid].mean())
    loss = torch.stack(per_scale).mean()
    return {"loss": loss, "loss/supervised": loss.detach(), "loss/supervised_finest": per_scale[0].detach()}


def supervised_mixture_losses(self: DepthSystem, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
    """The mixture's loss of this check: relaxed winner-take-all ``L_mu`` and ``L_alpha`` (module docstring)."""
    gt, valid, log_disp_gt = log_disparity_target(batch)
    valid = valid.expand(-1, 2, -1, -1)
    size = tuple(gt.shape[-2:])
    mu_losses, alpha_losses, second_wins = [], [], []
    for raw in self.depth_net(batch["inputs"]["0"]):
        params = self.method.decode(raw)
        mu = F.interpolate(params.mu, size=size, mode="bilinear", align_corners=False)
        alpha = F.interpolate(params.alpha, size=size, mode="bilinear", align_corners=False)
        errors = torch.where(valid, (mu.clamp(min=1e-12).log() - log_disp_gt).abs(), torch.zeros_like(mu))
        nearest = errors.min(dim=1, keepdim=True).values
        mu_losses.append(
            ((1 - LOSER_SHARE) * nearest + LOSER_SHARE * errors.mean(dim=1, keepdim=True))[valid[:, :1]].mean()
        )
        second = (errors[:, 1:2] < errors[:, 0:1]).float()
        bce = F.binary_cross_entropy(alpha.clamp(1e-6, 1 - 1e-6), second, reduction="none")
        alpha_losses.append(bce[valid[:, :1]].mean())
        second_wins.append(second[valid[:, :1]].mean())
    loss_mu, loss_alpha = torch.stack(mu_losses).mean(), torch.stack(alpha_losses).mean()
    loss = loss_mu + self.method.alpha_weight * loss_alpha
    return {
        "loss": loss,
        "loss/supervised": loss_mu.detach(),
        "loss/alpha": loss_alpha.detach(),
        "stats/second_wins": second_wins[0].detach(),
    }


if __name__ == "__main__":
    DepthSystem.compute_losses = supervised_losses
    train_cli.main()
