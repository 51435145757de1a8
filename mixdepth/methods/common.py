"""Pieces shared by the mixture and baseline methods: a loss call's input checks, identity errors, per-scale
images (the options' checks are in :mod:`mixdepth.methods.options`)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import torch
import torch.nn.functional as F
from torch.utils.checkpoint import checkpoint

from mixdepth.core.distribution import MixtureParams, upsample
from mixdepth.core.geometry import scale_intrinsics
from mixdepth.core.guided_filter import guided_filter
from mixdepth.core.photometric import SSIM_WEIGHT, TargetStats, error_moments, photometric_error, target_window_stats
from mixdepth.core.propagation import warp_with_sensitivity
from mixdepth.core.window_variance import fused_kernel_available
from mixdepth.losses.depth_hints import HintSweep, StereoHint, stereo_hint
from mixdepth.losses.reprojection import best_window_errors, identity_errors, min_over_sources
from mixdepth.losses.selection import weighted_mean

# What the mixture's selection weights compare (``MixtureMethod(selection_error=...)``).
SELECTION_ERRORS = ("loss", "pixel", "shiftable")

__all__ = [
    "check_loss_inputs",
    "automask_errors",
    "compiled",
    "image_at",
    "ComparisonImages",
    "check_hint_sources",
    "comparison_images",
    "comparisons_by_size",
    "masked_mean",
    "out_of_view_fraction",
    "recomputed",
    "SELECTION_ERRORS",
    "selection_moments",
]


def compiled(fn):
    """``fn`` through ``torch.compile`` with static shapes.

    The methods compile only the per-source comparison. With ``loss_resolution="full"`` its inputs are at full
    resolution for every scale and source: one graph per batch size (a smaller last batch compiles once more), never
    one per scale; with ``"scale"`` each scale's size compiles its own graph once.
    """
    graph = torch.compile(fn, dynamic=False)

    def run(*args):
        if any(isinstance(arg, torch.Tensor) and arg.device.type == "cpu" for arg in args):
            # Built (once) before tracing, so that the graph calls the fused CPU op instead of the plain form.
            fused_kernel_available()
        return graph(*args)

    return run


def recomputed(fn):
    """``fn`` under activation checkpointing: its intermediates are recomputed in the backward pass, not kept."""

    def run(*args):
        return checkpoint(fn, *args, use_reentrant=False)

    return run


def check_loss_inputs(
    outputs: list[torch.Tensor],
    target: torch.Tensor,
    sources: dict[str, torch.Tensor],
    transforms: dict[str, torch.Tensor],
    K: torch.Tensor,
    channels: int,
) -> None:
    """Validate the arguments of a method's loss; raises ``ValueError`` naming the offending argument."""
    if not isinstance(outputs, (list, tuple)) or not outputs:
        raise ValueError("outputs must be a non-empty list of (B, C, h, w) raw decoder outputs, one per scale")
    if target.ndim != 4 or target.shape[1] != 3:
        raise ValueError(f"target must be (B, 3, H, W), got {tuple(target.shape)}")
    batch = target.shape[0]
    for scale, raw in enumerate(outputs):
        if raw.ndim != 4 or raw.shape[0] != batch or raw.shape[1] != channels:
            raise ValueError(f"outputs[{scale}] must be (B={batch}, {channels}, h, w), got {tuple(raw.shape)}")
    if not sources:
        raise ValueError("sources must name at least one source view")
    for name, image in sources.items():
        if image.shape != target.shape:
            raise ValueError(f"source {name!r} has shape {tuple(image.shape)}, target has {tuple(target.shape)}")
        if name not in transforms:
            raise ValueError(f"no transform given for source {name!r}; transforms has {sorted(transforms)}")
    if K.shape != (batch, 3, 3):
        raise ValueError(f"K must be ({batch}, 3, 3), got {tuple(K.shape)}")


def automask_errors(
    target: torch.Tensor,
    sources: dict[str, torch.Tensor],
    ssim_weight: float = SSIM_WEIGHT,
    include_stereo: bool = False,
    target_stats: TargetStats | None = None,
) -> list[torch.Tensor] | None:
    """Identity errors of the sources against the target, ``(B, 1, H, W)`` each (Monodepth2 automasking).

    By default the stereo partner ``"s"`` does not join: automasking detects pixels that do not move between
    *frames* (static camera, objects moving with it). For a stereo pair the unwarped partner wins wherever the
    current disparity is worse than zero disparity, e.g. at every far pixel early in training, which would never
    receive a gradient. ``include_stereo=True`` lets it join as Monodepth2 and the paper's released code do: far,
    textureless and ambiguous pixels then leave the loss.

    ``target_stats``: the target's window statistics when the caller already has them.

    Returns:
        one map per candidate source, or ``None`` when there is none (mode S without ``include_stereo``).
    """
    temporal = [image for name, image in sources.items() if include_stereo or name != "s"]
    if not temporal:
        return None
    with torch.no_grad():
        return identity_errors([photometric_error(image, target, ssim_weight, target_stats) for image in temporal])


def image_at(image: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """``(B, C, H, W)`` image area-resized to ``size`` (for the smoothness term at each decoder scale)."""
    if tuple(image.shape[-2:]) == tuple(size):
        return image
    return F.interpolate(image, size=tuple(size), mode="area")


@dataclass(frozen=True)
class ComparisonImages:
    """What every comparison at one resolution shares: the images, intrinsics, target statistics, identity errors.

    Attributes:
        target: ``(B, 3, h, w)``.
        sources: ``(B, 3, h, w)`` by frame id.
        K: ``(B, 3, 3)`` intrinsics at ``(h, w)``.
        target_stats: the target's window statistics (:func:`~mixdepth.core.photometric.target_window_stats`).
        identity: the automask's identity errors ``(B, 1, h, w)`` per candidate, or ``None``.
        hint: the stereo depth hint at ``(h, w)`` (:func:`~mixdepth.losses.depth_hints.stereo_hint`), or ``None``.
    """

    target: torch.Tensor
    sources: dict[str, torch.Tensor]
    K: torch.Tensor
    target_stats: TargetStats
    identity: list[torch.Tensor] | None
    hint: StereoHint | None = None


def comparison_images(
    target: torch.Tensor,
    sources: dict[str, torch.Tensor],
    K: torch.Tensor,
    size: tuple[int, int],
    automask: bool,
    ssim_weight: float = SSIM_WEIGHT,
    automask_stereo: bool = False,
    hint_transform: torch.Tensor | None = None,
    hint_sweep: HintSweep | None = None,
) -> ComparisonImages:
    """:class:`ComparisonImages` at ``size``: the images area-downsampled and ``K`` rescaled when ``size`` is
    smaller than the target's (``loss_resolution="scale"``), the full-resolution inputs otherwise.

    With ``hint_transform`` (the stereo partner's ``(B, 4, 4)`` transform) the stereo depth hint is swept as
    ``hint_sweep`` says at ``size`` too (needs a source ``"s"``)."""
    full = tuple(target.shape[-2:])
    size = tuple(size)
    if size != full:
        target = image_at(target, size)
        sources = {name: image_at(image, size) for name, image in sources.items()}
        K = scale_intrinsics(K, full, size)
    stats = target_window_stats(target)
    identity = automask_errors(target, sources, ssim_weight, automask_stereo, stats) if automask else None
    hint = None
    if hint_transform is not None:
        if "s" not in sources or hint_sweep is None:
            raise ValueError("a depth hint needs the stereo source 's' and how to sweep it (hint_sweep)")
        hint = stereo_hint(
            sources["s"],
            target,
            K,
            hint_transform,
            hint_sweep.depths,
            ssim_weight,
            stats,
            window=hint_sweep.window,
            lr_check_px=hint_sweep.lr_check_px,
        )
    return ComparisonImages(target, sources, K, stats, identity, hint)


class ComparisonSettings(Protocol):
    """What :func:`comparisons_by_size` reads from a method (both methods have these attributes)."""

    automask: bool
    ssim_weight: float
    automask_stereo: bool
    hint_sweep: HintSweep
    uses_hint: bool


def comparisons_by_size(
    method: ComparisonSettings,
    target: torch.Tensor,
    sources: dict[str, torch.Tensor],
    transforms: dict[str, torch.Tensor],
    K: torch.Tensor,
) -> Callable[[tuple[int, int]], ComparisonImages]:
    """One loss call's :func:`comparison_images` with ``method``'s settings, computed once per comparison size and
    then reused. When the method uses a depth hint the stereo source must be present, checked here before any work.
    """
    check_hint_sources(method.uses_hint, sources)
    hint_transform = transforms["s"] if method.uses_hint else None
    sweep = method.hint_sweep if method.uses_hint else None
    cache: dict[tuple[int, int], ComparisonImages] = {}

    def at(size: tuple[int, int]) -> ComparisonImages:
        size = tuple(size)
        if size not in cache:
            cache[size] = comparison_images(
                target,
                sources,
                K,
                size,
                method.automask,
                method.ssim_weight,
                method.automask_stereo,
                hint_transform,
                sweep,
            )
        return cache[size]

    return at


def check_hint_sources(uses_hint: bool, sources: dict[str, torch.Tensor]) -> None:
    """Raise when depth hints are on without a stereo partner to sweep."""
    if uses_hint and "s" not in sources:
        raise ValueError(
            "depth hints (model.hint_weight > 0 or model.hint_alpha) sweep the stereo source 's' (mode S or MS); "
            f"sources are {sorted(sources)}"
        )


def masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``values`` ``(B, 1, H, W)`` over the bool ``mask`` ``(B, 1, H, W)`` (zero when the mask is empty):
    :func:`~mixdepth.losses.selection.weighted_mean` with the mask as weights."""
    return weighted_mean(values, mask)


def out_of_view_fraction(valids: list[torch.Tensor]) -> torch.Tensor:
    """Share of warps (pixels x sources x components) that leave the source image or go behind its camera.

    A run whose parametrisation cannot reach the scene's disparities shows it here in the first minutes: at the
    start most warps of a too-near initial depth fall outside the stereo partner.

    Args:
        valids: per source, ``(B, K, H, W)`` bool validity of the warp.

    Returns:
        detached scalar in ``[0, 1]``.
    """
    with torch.no_grad():
        return 1.0 - torch.stack([valid.float() for valid in valids]).mean()


def components_to_batch(x: torch.Tensor) -> torch.Tensor:
    """``(B, 2, H, W)`` -> ``(2B, 1, H, W)``, component-major, so both components warp in one call."""
    batch, _, height, width = x.shape
    return x.transpose(0, 1).reshape(2 * batch, 1, height, width)


def batch_to_components(x: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`components_to_batch` for ``(2B, 1, H, W)`` maps."""
    double, _, height, width = x.shape
    return x.reshape(2, double // 2, height, width).transpose(0, 1)


@torch.no_grad()
def pixel_selection_moments(
    params: MixtureParams,
    targets: torch.Tensor,
    images: ComparisonImages,
    transforms: dict[str, torch.Tensor],
    valids: list[torch.Tensor],
) -> tuple[torch.Tensor, torch.Tensor]:
    """The mixture's selection errors with ``selection_error="pixel"``: each component's per-pixel L1 error (the
    photometric error with SSIM weight 0) and its propagated variance, so that ``w`` compares the components by the
    pixel's own warped colour alone, not by an SSIM window whose neighbours may lie on the other side of an outline.

    Per component the source with the lowest L1 error is taken (identity candidates left out; where one won the
    loss's minimum, :func:`selection_moments` keeps the loss's moments). Detached: the weights are gradient-stopped
    anyway. Costs one more warp per source.

    Args:
        params: the :class:`~mixdepth.core.distribution.MixtureParams` at the comparison resolution.
        targets: ``(2B, 3, H, W)`` the target repeated once per component.
        images: the comparison's :class:`ComparisonImages` (sources and ``K``).
        transforms: ``T_src_from_tgt`` ``(B, 4, 4)`` by frame id.
        valids: per source, ``(B, 2, H, W)`` validity of the loss's warps.

    Returns:
        ``(mean, var)``, both ``(B, 2, H, W)``.
    """
    mu, var = components_to_batch(params.mu), components_to_batch(params.var)
    means, variances = [], []
    for name, source in images.sources.items():
        color, sensitivity, _ = warp_with_sensitivity(source, mu, images.K, transforms[name], copies=2)
        mean, error_var = error_moments(color, sensitivity, var, targets, "window", 0.0)
        means.append(batch_to_components(mean))
        variances.append(batch_to_components(error_var))
    mean, error_var, _, _ = min_over_sources(means, variances, valids)
    return mean, error_var


def selection_moments(
    choice: str,
    params: MixtureParams,
    targets: torch.Tensor,
    images: ComparisonImages,
    transforms: dict[str, torch.Tensor],
    valids: list[torch.Tensor],
    automasked: torch.Tensor,
    loss_mean: torch.Tensor,
    loss_var: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The error moments ``(mean, var)`` ``(B, 2, H, W)`` that the mixture's selection weights compare, by
    ``choice`` (one of :data:`SELECTION_ERRORS`): the loss's own (``"loss"``, the paper), the per-pixel L1 term
    (``"pixel"``, :func:`pixel_selection_moments`) or the best 3x3 window containing the pixel (``"shiftable"``,
    :func:`~mixdepth.losses.reprojection.best_window_errors`, gradient stopped; a neighbour where an identity error
    won is never the best window). Wherever the loss's minimum picked an identity error for a component, the loss's
    moments are kept. Arguments as :func:`pixel_selection_moments`, plus ``automasked`` ``(B, 2, H, W)`` (where an
    identity error won the loss's minimum) and the loss's moments ``loss_mean``, ``loss_var`` ``(B, 2, H, W)``."""
    if choice == "loss":
        return loss_mean, loss_var
    if choice == "pixel":
        mean, var = pixel_selection_moments(params, targets, images, transforms, valids)
    elif choice == "shiftable":
        with torch.no_grad():
            mean, var = best_window_errors(loss_mean, loss_var, automasked)
    else:
        raise ValueError(f"selection_error must be one of {SELECTION_ERRORS}, got {choice!r}")
    # Where either component was automasked both keep the loss's own (the same unwarped comparison).
    keep_loss = automasked.any(dim=1, keepdim=True)
    return torch.where(keep_loss, loss_mean, mean), torch.where(keep_loss, loss_var, var)


def guided_by_image(
    source: torch.Tensor, image: torch.Tensor | None, radius: int, eps: float, name: str
) -> torch.Tensor:
    """``source`` ``(B, 1, H, W)`` through :func:`~mixdepth.core.guided_filter.guided_filter` under ``image``
    ``(B, 3, h, w)`` bilinearly resized to ``(H, W)``; ``radius >= 1`` (the methods skip the filter at 0)."""
    if image is None:
        raise ValueError(f"{name}_radius={radius} filters under the input image, but predict() was given none")
    guide = upsample(image.to(source.dtype), tuple(source.shape[-2:]))
    return guided_filter(guide, source, radius, eps)
