"""Minimum reprojection over several source views with automasking (Monodepth2), per mixture component, and the
best of the nine 3x3 windows containing a pixel (shiftable windows)."""

from __future__ import annotations

import torch
import torch.nn.functional as F

__all__ = [
    "INVALID_ERROR",
    "ERROR_WINDOWS",
    "best_ssim_window_errors",
    "best_window_errors",
    "identity_errors",
    "min_over_sources",
]

# Error given to a warp that leaves the source image or goes behind its camera: any real error ([0, 1]) beats it.
INVALID_ERROR = 1e3
# The photometric error a loss uses at a pixel: "centred" (paper eq. 7, Monodepth2: the SSIM window centred on the
# pixel), "shiftable" (the best of the nine 3x3 windows containing it, :func:`best_window_errors`) or
# "shiftable_ssim" (that window's SSIM term and the pixel's own L1 term, :func:`best_ssim_window_errors`).
ERROR_WINDOWS = ("centred", "shiftable", "shiftable_ssim")
# The nine 3x3 windows containing a pixel, by the offset of their centre; the pixel's own window first, so that it
# wins ties.
_WINDOW_CENTRES = ((0, 0),) + tuple((dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if (dy, dx) != (0, 0))
# Monodepth2 breaks ties between identical identity and reprojection errors with noise of this size.
IDENTITY_NOISE = 1e-5


def identity_errors(errors: list[torch.Tensor], generator: torch.Generator | None = None) -> list[torch.Tensor]:
    """Identity errors (source compared with the target without warping) plus tiny noise to break ties.

    Args:
        errors: list of ``(B, 1, H, W)`` photometric errors of each unwarped source.

    Returns:
        the same list with noise of size :data:`IDENTITY_NOISE` added.
    """
    out = []
    for error in errors:
        noise = torch.rand(error.shape, generator=generator, device=error.device, dtype=error.dtype)
        out.append(error + IDENTITY_NOISE * noise)
    return out


def min_over_sources(
    means: list[torch.Tensor],
    variances: list[torch.Tensor] | None,
    valids: list[torch.Tensor],
    identity: list[torch.Tensor] | None = None,
) -> tuple[torch.Tensor, torch.Tensor | None, torch.Tensor, torch.Tensor]:
    """Pick, per pixel and channel, the source with the lowest mean error.

    The mixture's two components are channels, so each picks its own source (its own occlusions). Identity errors
    join the candidates with zero variance: where one wins, the pixel is static or textureless for that component
    and receives no gradient (automasking).

    Args:
        means: per source, ``(B, K, H, W)`` mean errors (K = 1 baseline, 2 mixture).
        variances: per source, ``(B, K, H, W)`` error variances, or ``None``.
        valids: per source, ``(B, K, H, W)`` bool validity of the warp.
        identity: per source, ``(B, 1, H, W)`` identity errors, or ``None`` to disable automasking.

    Returns:
        ``mean`` ``(B, K, H, W)``, ``var`` (or ``None``), ``usable`` ``(B, K, H, W)`` bool (some candidate was
        valid) and ``automasked`` ``(B, K, H, W)`` bool (an identity error won).
    """
    if not means or len(means) != len(valids) or (variances is not None and len(variances) != len(means)):
        raise ValueError("means, variances and valids need one entry per source")
    candidates = [
        torch.where(valid, mean, torch.full_like(mean, INVALID_ERROR))
        for mean, valid in zip(means, valids, strict=True)
    ]
    candidate_vars = list(variances) if variances is not None else None
    num_warped = len(candidates)
    if identity:
        shape = means[0].shape
        candidates += [error.expand(shape) for error in identity]
        if candidate_vars is not None:
            candidate_vars += [torch.zeros(shape, device=means[0].device, dtype=means[0].dtype)] * len(identity)
    stacked = torch.stack(candidates)
    best_mean, best_index = stacked.min(dim=0)
    best_var = None
    if candidate_vars is not None:
        best_var = torch.stack(candidate_vars).gather(0, best_index.unsqueeze(0)).squeeze(0)
    usable = best_mean < INVALID_ERROR
    automasked = best_index >= num_warped
    return best_mean, best_var, usable, automasked


def best_window_errors(
    error_mean: torch.Tensor, error_var: torch.Tensor | None = None, excluded: torch.Tensor | None = None
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """Each channel's error at a pixel taken from the best of the nine 3x3 windows that contain it ("shiftable
    windows", Scharstein & Szeliski, IJCV 2002): the error mean (and variance) of the neighbour, or the pixel itself,
    whose window has the lowest mean, chosen per channel (per mixture component).

    The photometric error at a pixel (paper eq. 7) is the SSIM of the 3x3 window centred on it plus its L1 term;
    next to an outline that window reaches over the other side. A hypothesis wrong at the pixel is wrong in every
    window containing it, while one right there keeps at least the window on the pixel's own side
    (``docs/results/synthetic.md``, section 16). The gradient flows to the chosen window's error. Neighbours
    outside the image are never chosen, nor ``excluded`` ones (identity errors: automasked pixels), which keep their
    own error.

    Args:
        error_mean: ``(B, K, H, W)`` error means (``K = 1`` baseline, 2 mixture).
        error_var: ``(B, K, H, W)`` their variances, or ``None``.
        excluded: ``(B, K, H, W)`` bool, or ``None``.

    Returns:
        ``(mean, var)`` shaped as the inputs (``var`` ``None`` when not given).
    """
    if error_mean.ndim != 4:
        raise ValueError(f"error_mean must be (B, K, H, W), got {tuple(error_mean.shape)}")
    for name, other in (("error_var", error_var), ("excluded", excluded)):
        if other is not None and other.shape != error_mean.shape:
            raise ValueError(f"{name} must match error_mean {tuple(error_mean.shape)}, got {tuple(other.shape)}")
    height, width = error_mean.shape[-2:]
    candidates = error_mean
    if excluded is not None:
        candidates = torch.where(excluded, torch.full_like(error_mean, float("inf")), error_mean)
    windows = [(1 + dy, 1 + dx) for dy, dx in _WINDOW_CENTRES]

    def shifted(x: torch.Tensor, fill: float) -> torch.Tensor:
        padded = F.pad(x, (1, 1, 1, 1), value=fill)
        return torch.stack([padded[..., y : y + height, x : x + width] for y, x in windows])

    best = shifted(candidates, float("inf")).argmin(0, keepdim=True)
    mean = shifted(error_mean, 0.0).gather(0, best)[0]
    var = None if error_var is None else shifted(error_var, 0.0).gather(0, best)[0]
    if excluded is not None:
        mean = torch.where(excluded, error_mean, mean)
        var = None if var is None else torch.where(excluded, error_var, var)
    return mean, var


def best_ssim_window_errors(
    error_mean: torch.Tensor, error_var: torch.Tensor | None, l1_term: torch.Tensor, valid: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """One source's error with the SSIM term of the best 3x3 window containing the pixel and the pixel's own L1
    term (the hint sweep's shiftable cost, :func:`~mixdepth.losses.depth_hints.stereo_hint`), so that the pixel's
    own colour still weighs in while the window need not reach over an outline.

    ``SSIM part = error_mean - l1_term`` (paper eq. 7 is their sum) is shifted by :func:`best_window_errors`, never
    onto a window centred on an invalid warp, and the pixel's ``l1_term`` added back; the variance is the chosen
    window's.

    Args:
        error_mean: ``(B, K, H, W)`` centred errors of one source.
        error_var: ``(B, K, H, W)`` their variances, or ``None``.
        l1_term: ``(B, K, H, W)`` the weighted L1 part of ``error_mean`` (``(1 - w) |pred - target|``, channel mean).
        valid: ``(B, K, H, W)`` bool validity of the warp.

    Returns:
        ``(mean, var)`` shaped as the inputs (``var`` ``None`` when not given).
    """
    if l1_term.shape != error_mean.shape or valid.shape != error_mean.shape:
        shapes = f"{tuple(l1_term.shape)} and {tuple(valid.shape)}"
        raise ValueError(f"l1_term and valid must match error_mean {tuple(error_mean.shape)}, got {shapes}")
    ssim_part, var = best_window_errors(error_mean - l1_term, error_var, ~valid)
    return ssim_part + l1_term, var
