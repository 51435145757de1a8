"""One scale's mixture loss terms from its errors: ``L_mu``, ``L_sigma``, ``L_alpha`` (paper eqs. 11-13) and options.

The step of the mixture loss after the minimum over sources and the selection weights (eqs. 8-10): which
component each pixel trains (the gate), what alpha is taught, which pixels each term averages over, and this
project's optional terms (loser weight, depth hints, propagation). Every term is a scalar mean over its pixels.
"""

from __future__ import annotations

from typing import Protocol

import torch

from mixdepth.core.distribution import MixtureParams
from mixdepth.losses.depth_hints import StereoHint, hint_alpha_targets, mixture_hint_map
from mixdepth.losses.hypotheses import farther_hypothesis, loser_propagation_map, neighbour_hypothesis
from mixdepth.losses.selection import choice_cost, mixture_loss_maps, occluding_loser, weighted_mean
from mixdepth.losses.smoothness import edge_aware_smoothness
from mixdepth.methods.common import masked_mean, out_of_view_fraction

__all__ = ["LossWeights", "TermSettings", "mixture_smoothness", "mixture_terms", "scale_loss", "training_stats"]


class TermSettings(Protocol):
    """What :func:`mixture_terms` reads from the method (:class:`~mixdepth.methods.MixtureMethod`)."""

    alpha_target: str
    hint_alpha: bool
    hint_alpha_decided_w: float | None
    loser_weight: float
    loser_pixels: str
    sigma_loss: str
    alpha_automasked: str
    alpha_out_of_view: str
    alpha_pixel_weight: str
    hint_weight: float
    hint_component: str
    propagation_weight: float
    propagation_radius: int
    propagation_min_weight: float
    propagation_min_support: int
    propagation_target: str


class LossWeights(Protocol):
    """What :func:`scale_loss` reads from the method: the weights of the terms."""

    alpha_weight: float
    smoothness_weight: float
    log_var_smoothness_weight: float
    hint_weight: float
    propagation_weight: float


def mixture_terms(
    settings: TermSettings,
    params: MixtureParams,
    hint: StereoHint | None,
    mean: torch.Tensor,
    var: torch.Tensor,
    usable: torch.Tensor,
    automasked: torch.Tensor,
    weights: torch.Tensor,
    gate: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """The scalar loss terms of one scale (unweighted): ``mu``, ``sigma``, ``alpha``, and ``hint`` and
    ``propagation`` where those options are on.

    Args:
        settings: the method's options.
        params: the mixture at the comparison resolution ``(H, W)``.
        hint: the stereo hint at that resolution (``None`` when the method sweeps none).
        mean, var: ``(B, 2, H, W)`` both components' error mean and variance, minimum over sources.
        usable: ``(B, 2, H, W)`` bool, where a component has a valid candidate warp.
        automasked: ``(B, 2, H, W)`` bool, where an identity error won the minimum.
        weights: ``(B, 2, H, W)`` selection weights ``w_k`` (eqs. 8-10).
        gate: ``(B, 2, H, W)`` one-hot choice from the weights or alpha.
    """
    both_usable = usable.all(dim=1, keepdim=True)
    # A component whose every candidate warp is invalid must not be trained; use the other one there.
    gate = torch.where(both_usable, gate, usable.to(gate.dtype))
    # L_alpha's targets: the soft weights (paper) or the gate's decision (alpha_target="gate").
    alpha_targets = gate if settings.alpha_target == "gate" else weights
    if settings.hint_alpha:
        alpha_targets = hint_alpha_targets(params.mu, hint, alpha_targets, weights, settings.hint_alpha_decided_w)
    mu_gate = None
    if settings.loser_weight > 0:
        # The loser's error is only trusted where both components' warps are valid.
        trained = both_usable
        if settings.loser_pixels == "occluding":
            trained = trained & occluding_loser(params.mu, weights, gate)
        mu_gate = gate + settings.loser_weight * (1 - gate) * trained.to(gate.dtype)
    maps = mixture_loss_maps(
        mean, var, params.alpha, alpha_targets, gate, settings.sigma_loss == "variance_only", mu_gate
    )
    pixels = usable.any(dim=1, keepdim=True)
    terms = {key: masked_mean(value, pixels) for key, value in maps.items()}
    alpha_pixels = pixels
    if settings.alpha_automasked == "exclude":
        alpha_pixels = alpha_pixels & ~automasked.any(dim=1, keepdim=True)
    if settings.alpha_out_of_view == "exclude":
        alpha_pixels = alpha_pixels & both_usable
    if settings.alpha_pixel_weight == "choice_cost":
        terms["alpha"] = weighted_mean(maps["alpha"], alpha_pixels * choice_cost(params.mu))
    elif alpha_pixels is not pixels:
        terms["alpha"] = masked_mean(maps["alpha"], alpha_pixels)
    if settings.hint_weight > 0:
        hint_map = mixture_hint_map(params.mu, hint, mean, gate, settings.hint_component)
        terms["hint"] = masked_mean(hint_map, pixels)
    if settings.propagation_weight > 0:
        candidates = (
            settings.propagation_radius,
            weights,
            settings.propagation_min_weight,
            settings.propagation_min_support,
        )
        pulls = []
        if settings.propagation_target in ("loser", "both"):
            pulls.append(loser_propagation_map(params.mu, gate, neighbour_hypothesis(params.mu, gate, *candidates)))
        if settings.propagation_target in ("farther", "both"):
            target_hypothesis, pulled = farther_hypothesis(params.mu, gate, *candidates)
            # loser_propagation_map pulls the components a gate does not pick: here the pulled farther one.
            pulls.append(loser_propagation_map(params.mu, 1 - pulled, target_hypothesis))
        terms["propagation"] = masked_mean(sum(pulls[1:], pulls[0]), both_usable)
    return terms


def mixture_smoothness(
    params: MixtureParams, image: torch.Tensor, scale: int, with_log_var: bool
) -> tuple[torch.Tensor, torch.Tensor]:
    """``L_s`` of one scale: the edge-aware smoothness of both means, and of both log variances where
    ``with_log_var`` (else a zero), under ``image`` at the decoder's resolution, each divided by ``2^scale`` as in
    Monodepth2.

    Args:
        params: the mixture at the decoder's resolution ``(B, 2, h, w)`` per field.
        image: the target at the same resolution ``(B, 3, h, w)``.
        scale: the decoder scale ``s`` (resolution ``1/2^s`` of the input).
        with_log_var: also smooth the log variances (the released code's 1e-3 term; the paper has none).

    Returns:
        Two scalars: the means' and the log variances' smoothness.
    """
    factor = 2.0**scale
    smooth = sum(edge_aware_smoothness(params.mu[:, k : k + 1], image) for k in range(2)) / factor
    if not with_log_var:
        return smooth, torch.zeros((), device=image.device)
    log_var = sum(edge_aware_smoothness(params.var[:, k : k + 1].log(), image) for k in range(2)) / factor
    return smooth, log_var


def scale_loss(
    weights: LossWeights, terms: dict[str, torch.Tensor], smooth: torch.Tensor, log_var_smooth: torch.Tensor
) -> torch.Tensor:
    """One scale's loss, ``L_mu + L_sigma + lambda_alpha L_alpha + lambda_s L_s`` (the total loss of
    :class:`~mixdepth.methods.MixtureMethod`), plus the options' weighted terms where :func:`mixture_terms`
    returned them (``hint``, ``propagation``) and the log-variance smoothness; a scalar."""
    total = (
        terms["mu"]
        + terms["sigma"]
        + weights.alpha_weight * terms["alpha"]
        + weights.smoothness_weight * smooth
        + weights.log_var_smoothness_weight * log_var_smooth
    )
    if "hint" in terms:
        total = total + weights.hint_weight * terms["hint"]
    if "propagation" in terms:
        total = total + weights.propagation_weight * terms["propagation"]
    return total


@torch.no_grad()
def training_stats(
    params: MixtureParams,
    weights: torch.Tensor,
    error_var: torch.Tensor,
    automasked: torch.Tensor,
    valids: list[torch.Tensor],
) -> dict[str, torch.Tensor]:
    """One scale's detached diagnostics, logged under ``train/stats/``: the automasked and out-of-view fractions,
    the mean ``w_1``, alpha, disparity std and error std, and the components' relative disparity gap.

    Args:
        params: the mixture at the comparison resolution ``(B, 2, H, W)`` per field (alpha ``(B, 1, H, W)``).
        weights: selection weights ``(B, 2, H, W)``.
        error_var: the error variance after the minimum over sources ``(B, 2, H, W)``.
        automasked: where an identity error won the minimum ``(B, 2, H, W)``.
        valids: per source, where each component's warp lands in view ``(B, 2, H, W)``.
    """
    gap = (params.mu[:, 0] - params.mu[:, 1]).abs() / params.mu.mean(1).clamp(min=1e-6)
    return {
        "automasked": automasked.float().mean(),
        "out_of_view": out_of_view_fraction(valids),
        "w1": weights[:, 0].mean(),
        "alpha": params.alpha.mean(),
        "sigma_disp": params.var.sqrt().mean(),
        "error_std": error_var.sqrt().mean(),
        "component_gap": gap.mean(),
    }
