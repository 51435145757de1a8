"""The per-pixel disparity mixture (paper Section 3.1, eq. 1) and inference (paper eq. 14).

The depth network predicts five raw channels per pixel and scale, in this order::

    0: mu1   1: mu2   2: log sigma1^2   3: log sigma2^2   4: alpha

``mu_k`` pass through a sigmoid mapped to ``[1/max_depth, 1/min_depth]`` (Monodepth2's scaled disparity), the log
variances through a smooth clamp before ``exp`` (so ``exp`` can neither overflow nor reach 0) and ``alpha`` through a
sigmoid. ``alpha`` is the weight of component 2: ``p(d) = (1 - alpha) N(mu1, s1^2) + alpha N(mu2, s2^2)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import torch
import torch.nn.functional as F
from torch import nn

from mixdepth.core.output_range import disparity_from_logits

__all__ = [
    "MIXTURE_CHANNELS",
    "VARIANCE_VARIANTS",
    "MixtureParams",
    "soft_clamp",
    "VarianceModel",
    "decode_mixture",
    "upsample",
    "second_selected",
    "select_component",
    "mixture_mean",
    "mixture_variance",
    "predict_mixture",
]

MIXTURE_CHANNELS = 5
VARIANCE_VARIANTS = ("per_pixel", "const1", "const2", "const_color")
VarianceVariant = Literal["per_pixel", "const1", "const2", "const_color"]


@dataclass
class MixtureParams:
    """Decoded mixture: ``mu`` ``(B, 2, H, W)`` disparity means, ``var`` ``(B, 2, H, W)`` disparity variances,
    ``alpha`` ``(B, 1, H, W)`` probability of component 2."""

    mu: torch.Tensor
    var: torch.Tensor
    alpha: torch.Tensor

    def resized(self, size: tuple[int, int]) -> MixtureParams:
        """All parameters bilinearly resized to ``size = (H, W)`` (variances stay non-negative)."""
        return MixtureParams(upsample(self.mu, size), upsample(self.var, size), upsample(self.alpha, size))


def soft_clamp(x: torch.Tensor, low: float, high: float) -> torch.Tensor:
    """Smooth, strictly increasing map of ``x`` into ``(low, high)``, close to the identity well inside."""
    return high - F.softplus(high - (low + F.softplus(x - low)))


class VarianceModel(nn.Module):
    """Disparity variances of the two components, per ablation variant (paper Table 4).

    * ``per_pixel``: predicted, ``exp(soft_clamp(raw + init_log_var))`` (default).
    * ``const1``: one learned scalar for both components.
    * ``const2``: one learned scalar per component.
    * ``const_color``: no disparity variance is propagated; a single learned constant is used as the photometric
      error variance instead (:attr:`log_color_var`), the paper's text ablation.

    Args:
        variant: one of :data:`VARIANCE_VARIANTS`.
        init_log_var: initial log disparity variance (raw output 0 maps here).
        min_log_var, max_log_var: range of the log variance.
        init_log_color_var: initial log error variance for ``const_color``.
    """

    def __init__(
        self,
        variant: VarianceVariant = "per_pixel",
        init_log_var: float = -9.0,
        min_log_var: float = -20.0,
        max_log_var: float = 2.0,
        init_log_color_var: float = -6.0,
    ) -> None:
        super().__init__()
        if variant not in VARIANCE_VARIANTS:
            raise ValueError(f"unknown variance variant {variant!r}; valid: {', '.join(VARIANCE_VARIANTS)}")
        if not min_log_var < init_log_var < max_log_var:
            raise ValueError(
                f"need min_log_var < init_log_var < max_log_var, got {min_log_var}, {init_log_var}, {max_log_var}"
            )
        self.variant = variant
        self.init_log_var = init_log_var
        self.min_log_var = min_log_var
        self.max_log_var = max_log_var
        if variant in ("const1", "const2"):
            self.log_var = nn.Parameter(torch.full((1 if variant == "const1" else 2,), float(init_log_var)))
        if variant == "const_color":
            self.log_color_var = nn.Parameter(torch.tensor(float(init_log_color_var)))

    @property
    def propagates(self) -> bool:
        """Whether the disparity variance is propagated into the photometric error."""
        return self.variant != "const_color"

    def forward(self, raw_log_var: torch.Tensor) -> torch.Tensor:
        """Disparity variances.

        Args:
            raw_log_var: ``(B, 2, H, W)`` raw log-variance channels (ignored by the constant variants).

        Returns:
            ``(B, 2, H, W)`` variances ``> 0`` (for ``const_color`` the default ``exp(init_log_var)``, used only for
            reporting uncertainty).
        """
        if raw_log_var.ndim != 4 or raw_log_var.shape[1] != 2:
            raise ValueError(f"raw_log_var must be (B, 2, H, W), got {tuple(raw_log_var.shape)}")
        if self.variant == "per_pixel":
            log_var = raw_log_var + self.init_log_var
        elif self.variant in ("const1", "const2"):
            log_var = self.log_var.view(1, -1, 1, 1).to(raw_log_var.dtype).expand_as(raw_log_var)
        else:
            log_var = torch.full_like(raw_log_var, self.init_log_var)
        return torch.exp(soft_clamp(log_var, self.min_log_var, self.max_log_var))

    def error_variance(self, like: torch.Tensor) -> torch.Tensor:
        """Constant photometric error variance of ``const_color``, broadcast to ``like``'s shape."""
        if self.variant != "const_color":
            raise RuntimeError("error_variance is only defined for the const_color variant")
        return torch.exp(self.log_color_var).to(like.dtype).expand_as(like)


def decode_mixture(
    raw: torch.Tensor,
    variance: VarianceModel,
    min_depth: float = 0.1,
    max_depth: float = 100.0,
    logit_offset: float | tuple[float, float] = 0.0,
) -> MixtureParams:
    """Turn the five raw channels into mixture parameters (paper Section 3.1).

    Args:
        raw: ``(B, 5, H, W)`` network output, channel order ``mu1, mu2, log s1^2, log s2^2, alpha``.
        variance: the :class:`VarianceModel` in use.
        min_depth, max_depth: depth range of the disparity sigmoid.
        logit_offset: added to the mean logits (see
            :func:`~mixdepth.core.output_range.disparity_logit_offset`): one for both, or one per component
            ``(mu1, mu2)`` (``model.init_spread``).

    Returns:
        :class:`MixtureParams` at the resolution of ``raw``.
    """
    if raw.ndim != 4 or raw.shape[1] != MIXTURE_CHANNELS:
        raise ValueError(f"raw must be (B, {MIXTURE_CHANNELS}, H, W), got {tuple(raw.shape)}")
    if isinstance(logit_offset, tuple):
        if len(logit_offset) != 2:
            raise ValueError(f"logit_offset must be one number or one per component (2), got {logit_offset!r}")
        first, second = logit_offset
        # One shared start stays a scalar add, bit for bit the single-offset decode.
        logit_offset = first if first == second else raw.new_tensor(logit_offset).view(1, 2, 1, 1)
    mu = disparity_from_logits(raw[:, 0:2] + logit_offset, min_depth, max_depth)
    return MixtureParams(mu=mu, var=variance(raw[:, 2:4]), alpha=torch.sigmoid(raw[:, 4:5]))


def upsample(x: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """Bilinear resize of a ``(B, K, h, w)`` map to ``(B, K, H, W)`` (no-op when already that size)."""
    if tuple(x.shape[-2:]) == tuple(size):
        return x
    return F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False)


def second_selected(
    mu: torch.Tensor, alpha: torch.Tensor, threshold: float = 0.5, nearer_threshold: float | None = None
) -> torch.Tensor:
    """Where inference takes component 2 (paper eq. 14: ``alpha >= 0.5``).

    ``threshold`` replaces the 0.5 (an option of this project: component 2 only where alpha is at least that
    confident). ``nearer_threshold``, when given, replaces the rule by one about depth order instead of component
    index: the nearer component (the larger disparity) is taken only where alpha gives it a probability of at least
    ``nearer_threshold``, the farther one elsewhere; at 0.5 it is eq. 14 except where alpha is exactly 0.5. It
    exists because alpha was measured to take the foreground hypothesis too often at object outlines
    (docs/results/synthetic.md, sections 25-26); choose it on the validation split only.

    Args:
        mu: ``(B, 2, H, W)`` component means (disparities).
        alpha: ``(B, 1, H, W)`` weight of component 2.
        threshold: alpha from which component 2 is selected, in ``(0, 1]``; above 1 never.
        nearer_threshold: ``None`` or the probability from which the nearer component is selected.

    Returns:
        ``(B, 1, H, W)`` bool, true where component 2 is selected.
    """
    if mu.ndim != 4 or mu.shape[1] != 2 or alpha.shape != mu[:, :1].shape:
        raise ValueError(f"need mu (B, 2, H, W) and alpha (B, 1, H, W), got {tuple(mu.shape)}, {tuple(alpha.shape)}")
    if nearer_threshold is None:
        return alpha >= threshold
    second_nearer = mu[:, 1:2] > mu[:, 0:1]
    nearer_probability = torch.where(second_nearer, alpha, 1 - alpha)
    take_nearer = nearer_probability >= nearer_threshold
    return take_nearer == second_nearer


def select_component(
    mu: torch.Tensor, alpha: torch.Tensor, threshold: float = 0.5, nearer_threshold: float | None = None
) -> torch.Tensor:
    """Paper eq. 14: ``d* = mu1 if alpha < 0.5 else mu2``; the options as in :func:`second_selected`.

    Args:
        mu: ``(B, 2, H, W)`` component means.
        alpha: ``(B, 1, H, W)`` weight of component 2.
        threshold: alpha from which component 2 is selected, in ``(0, 1]``; above 1 never.
        nearer_threshold: ``None`` or the probability from which the nearer component is selected.

    Returns:
        ``(B, 1, H, W)`` selected disparity.
    """
    return _selected(mu, second_selected(mu, alpha, threshold, nearer_threshold))


def _selected(pair: torch.Tensor, second: torch.Tensor) -> torch.Tensor:
    """The ``(B, 1, H, W)`` values of a ``(B, 2, H, W)`` per-component ``pair`` that ``second`` selects."""
    return torch.where(second, pair[:, 1:2], pair[:, 0:1])


def mixture_mean(mu: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Mean of the mixture ``(1 - alpha) mu1 + alpha mu2``, ``(B, 1, H, W)``: the blurry regression answer."""
    return (1 - alpha) * mu[:, 0:1] + alpha * mu[:, 1:2]


def mixture_variance(mu: torch.Tensor, var: torch.Tensor, alpha: torch.Tensor) -> torch.Tensor:
    """Total variance of the mixture (within-component plus between-component), ``(B, 1, H, W)``."""
    weights = torch.cat([1 - alpha, alpha], dim=1)
    second_moment = (weights * (var + mu.square())).sum(1, keepdim=True)
    return (second_moment - mixture_mean(mu, alpha).square()).clamp(min=0)


def predict_mixture(
    params: MixtureParams, size: tuple[int, int], threshold: float = 0.5, nearer_threshold: float | None = None
) -> dict[str, torch.Tensor]:
    """Inference outputs at ``size``: upsample ``mu, sigma, alpha`` first, then select (selecting first and then
    upsampling would blur the edge again); ``threshold``, ``nearer_threshold``: see :func:`second_selected`.

    Returns:
        dict with ``disp`` ``(B, 1, H, W)`` selected disparity, ``depth`` its inverse, ``mu``/``sigma`` ``(B, 2, H,
        W)``, ``alpha`` ``(B, 1, H, W)``, ``mixture_mean_disp`` ``(B, 1, H, W)``, ``uncertainty`` ``(B, 1, H, W)``
        (standard deviation of the whole mixture), ``selected_sigma`` ``(B, 1, H, W)`` and ``second`` ``(B, 1, H, W)``
        bool (where component 2 is selected).
    """
    params = params.resized(size)
    second = second_selected(params.mu, params.alpha, threshold, nearer_threshold)
    disp = _selected(params.mu, second)
    sigma = params.var.sqrt()
    return {
        "disp": disp,
        "depth": 1.0 / disp,
        "mu": params.mu,
        "sigma": sigma,
        "alpha": params.alpha,
        "mixture_mean_disp": mixture_mean(params.mu, params.alpha),
        "uncertainty": mixture_variance(params.mu, params.var, params.alpha).sqrt(),
        "selected_sigma": _selected(sigma, second),
        "second": second,
    }
