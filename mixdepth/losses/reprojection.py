"""Minimum reprojection over several source views with automasking (Monodepth2), per mixture component."""

from __future__ import annotations

import torch

__all__ = ["INVALID_ERROR", "identity_errors", "min_over_sources"]

# Error given to a warp that leaves the source image or goes behind its camera: any real error ([0, 1]) beats it.
INVALID_ERROR = 1e3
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
