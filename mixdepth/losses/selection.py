"""Component selection weights and the mixture losses (paper eqs. 8-13)."""

from __future__ import annotations

import math
from typing import Literal

import torch

__all__ = [
    "selection_weights",
    "component_gate",
    "occluding_loser",
    "mixture_loss_maps",
    "choice_cost",
    "weighted_mean",
]

SelectionRule = Literal["cdf", "posterior"]
GateRule = Literal["w", "alpha"]

# Keeps the CDF argument finite when both error variances are zero (e.g. both components automasked).
_VARIANCE_FLOOR = 1e-12
_LOG_FLOOR = 1e-6


def _check_pair_maps(first: torch.Tensor, second: torch.Tensor, names: str = "error mean and variance") -> None:
    if first.ndim != 4 or first.shape[1] != 2 or second.shape != first.shape:
        raise ValueError(f"{names} must both be (B, 2, H, W), got {tuple(first.shape)} and {tuple(second.shape)}")


def selection_weights(
    error_mean: torch.Tensor,
    error_var: torch.Tensor,
    alpha: torch.Tensor | None = None,
    rule: SelectionRule = "cdf",
) -> torch.Tensor:
    """Probability that each component has the lower photometric error (paper eqs. 8-10), gradient stopped.

    ``w_1 = Phi((mu_E2 - mu_E1) / sqrt(var_E1 + var_E2))`` and ``w_2 = 1 - w_1``. With ``rule="posterior"`` (the
    paper's released code) the weights are ``w_k ∝ alpha_k Phi_k`` with ``alpha`` detached.

    Args:
        error_mean: ``(B, 2, H, W)`` mean error of each component.
        error_var: ``(B, 2, H, W)`` error variance of each component.
        alpha: ``(B, 1, H, W)`` weight of component 2 (required for ``"posterior"``).
        rule: ``"cdf"`` or ``"posterior"``.

    Returns:
        ``(B, 2, H, W)`` weights summing to one over the component axis.
    """
    _check_pair_maps(error_mean, error_var)
    if rule not in ("cdf", "posterior"):
        raise ValueError(f"selection rule must be 'cdf' or 'posterior', got {rule!r}")
    with torch.no_grad():
        spread = (error_var.sum(1, keepdim=True) + _VARIANCE_FLOOR).sqrt()
        z = (error_mean[:, 1:2] - error_mean[:, 0:1]) / spread
        w1 = 0.5 * torch.erfc(-z / math.sqrt(2.0))
        weights = torch.cat([w1, 1 - w1], dim=1)
        if rule == "posterior":
            if alpha is None:
                raise ValueError("the 'posterior' selection rule needs alpha")
            weights = weights * torch.cat([1 - alpha, alpha], dim=1)
            weights = weights / weights.sum(1, keepdim=True).clamp(min=_VARIANCE_FLOOR)
    return weights


def component_gate(weights: torch.Tensor, alpha: torch.Tensor | None = None, rule: GateRule = "w") -> torch.Tensor:
    """One-hot choice of the component that ``L_mu`` and ``L_sigma`` train (the rounding in eqs. 11-12).

    Rounding both weights independently would select neither component at exactly 0.5; the gate instead picks
    component 1 when ``w_1 >= 0.5`` (``rule="w"``) or when ``alpha < 0.5`` (``rule="alpha"``, the released code,
    consistent with inference), so exactly one component is trained at every pixel.

    Args:
        weights: ``(B, 2, H, W)`` selection weights.
        alpha: ``(B, 1, H, W)``, required for ``rule="alpha"``.
        rule: ``"w"`` or ``"alpha"``.

    Returns:
        ``(B, 2, H, W)`` float one-hot gate.
    """
    if rule == "w":
        first = weights[:, 0:1] >= 0.5
    elif rule == "alpha":
        if alpha is None:
            raise ValueError("the 'alpha' gate needs alpha")
        first = alpha.detach() < 0.5
    else:
        raise ValueError(f"gate rule must be 'w' or 'alpha', got {rule!r}")
    first = first.to(weights.dtype)
    return torch.cat([first, 1 - first], dim=1)


def occluding_loser(
    disparity: torch.Tensor, weights: torch.Tensor, gate: torch.Tensor, decisive: float = 0.2
) -> torch.Tensor:
    """Pixels where the component the gate does not pick is *nearer* than the one it picks and decisively worse.

    There a nearer hypothesis has been carried over an occlusion edge onto the surface behind it (the fattened
    foreground of ``docs/results/synthetic.md``, section 7): it loses the pixel, so winner-take-all ``L_mu`` never
    tells it to retract. ``model.loser_pixels=occluding`` keeps it in ``L_mu`` only there.

    Args:
        disparity: ``(B, 2, H, W)`` disparity means.
        weights: ``(B, 2, H, W)`` selection weights.
        gate: ``(B, 2, H, W)`` one-hot gate.
        decisive: the loser's selection weight must be at most this (``0 < decisive <= 0.5``).

    Returns:
        ``(B, 1, H, W)`` bool.
    """
    _check_pair_maps(disparity, weights, "disparity and weights")
    if gate.shape != disparity.shape:
        raise ValueError(f"gate must be {tuple(disparity.shape)}, got {tuple(gate.shape)}")
    if not 0 < decisive <= 0.5:
        raise ValueError(f"decisive must be in (0, 0.5], got {decisive!r}")
    with torch.no_grad():
        loser = 1 - gate
        loser_disparity = (loser * disparity).sum(1, keepdim=True)
        winner_disparity = (gate * disparity).sum(1, keepdim=True)
        loser_weight = (loser * weights).sum(1, keepdim=True)
        return (loser_disparity > winner_disparity) & (loser_weight <= decisive)


def mixture_loss_maps(
    error_mean: torch.Tensor,
    error_var: torch.Tensor,
    alpha: torch.Tensor,
    weights: torch.Tensor,
    gate: torch.Tensor,
    detach_sigma_target: bool = False,
    mu_gate: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """Per-pixel ``L_mu``, ``L_sigma`` and ``L_alpha`` (paper eqs. 11-13).

    ``L_mu = sum_k g_k mu_Ek`` (``g = mu_gate`` when given), ``L_sigma = sum_k g_k (sigma_Ek - mu_Ek)^2`` and
    ``L_alpha = -sum_k w_k log alpha_k`` (cross-entropy; the paper prints it without the minus sign) with
    ``alpha_1 = 1 - alpha``, ``alpha_2 = alpha``.

    Args:
        error_mean, error_var: ``(B, 2, H, W)``.
        alpha: ``(B, 1, H, W)``.
        weights: ``(B, 2, H, W)`` detached selection weights.
        gate: ``(B, 2, H, W)`` one-hot gate.
        detach_sigma_target: stop the gradient of ``mu_Ek`` inside ``L_sigma`` (released code), so that ``L_sigma``
            aligns the error spread with the error without pulling the error towards the spread.
        mu_gate: ``(B, 2, H, W)`` weights of the components in ``L_mu`` instead of ``gate`` (``model.loser_weight``).

    Returns:
        dict of ``(B, 1, H, W)`` maps ``mu``, ``sigma``, ``alpha``.
    """
    _check_pair_maps(error_mean, error_var)
    error_std = (error_var + _VARIANCE_FLOOR).sqrt()
    probabilities = torch.cat([1 - alpha, alpha], dim=1).clamp(min=_LOG_FLOOR)
    sigma_target = error_mean.detach() if detach_sigma_target else error_mean
    if mu_gate is None:
        mu_gate = gate
    elif mu_gate.shape != gate.shape:
        raise ValueError(f"mu_gate must have the gate's shape {tuple(gate.shape)}, got {tuple(mu_gate.shape)}")
    return {
        "mu": (mu_gate * error_mean).sum(1, keepdim=True),
        "sigma": (gate * (error_std - sigma_target).square()).sum(1, keepdim=True),
        "alpha": -(weights.detach() * probabilities.log()).sum(1, keepdim=True),
    }


def choice_cost(mu: torch.Tensor) -> torch.Tensor:
    """``(B, 1, H, W)``: what choosing the wrong component costs at each pixel, ``|log mu_1 - log mu_2|``, detached.

    The selection's error at a pixel is the gap between the two hypotheses in log depth (a scale-free, AbsRel-like
    unit): where the components agree the choice does not matter, where they differ it decides the depth. Weighting
    ``L_alpha`` by it (``model.alpha_pixel_weight=choice_cost``, this project's option) spends alpha's training on
    the pixels where its decision changes the output, instead of on the many where the target is a coin toss
    between two equal hypotheses (``docs/results/synthetic.md``, section 20).

    Args:
        mu: ``(B, 2, H, W)`` component mean disparities (positive).
    """
    if mu.ndim != 4 or mu.shape[1] != 2:
        raise ValueError(f"mu must be (B, 2, H, W), got {tuple(mu.shape)}")
    log_mu = mu.detach().clamp(min=1e-12).log()
    return (log_mu[:, 0:1] - log_mu[:, 1:2]).abs()


def weighted_mean(values: torch.Tensor, weights: torch.Tensor) -> torch.Tensor:
    """``sum(weights * values) / sum(weights)`` of ``(B, 1, H, W)`` maps (zero where every weight is zero).

    Args:
        values: ``(B, 1, H, W)``.
        weights: ``(B, 1, H, W)``, non-negative (a boolean mask gives the masked mean).
    """
    if weights.shape != values.shape:
        raise ValueError(f"weights must have the values' shape {tuple(values.shape)}, got {tuple(weights.shape)}")
    weights = weights.to(values.dtype)
    total = weights.sum()
    return (values * weights).sum() / torch.where(total > 0, total, torch.ones_like(total))
