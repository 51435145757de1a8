"""The single-disparity baseline (Monodepth2 loss): the paper's "MD2" and "HR-Depth" rows."""

from __future__ import annotations

import torch
from torch import nn

from mixdepth.core.distribution import upsample
from mixdepth.core.output_range import disparity_from_logits, output_range
from mixdepth.core.photometric import SSIM_WEIGHT, TargetStats, photometric_error
from mixdepth.core.propagation import warp
from mixdepth.losses.depth_hints import hint_loss_map
from mixdepth.losses.reprojection import ERROR_WINDOWS, best_ssim_window_errors, best_window_errors, min_over_sources
from mixdepth.losses.smoothness import edge_aware_smoothness
from mixdepth.methods.common import (
    check_loss_inputs,
    comparisons_by_size,
    compiled,
    guided_by_image,
    image_at,
    masked_mean,
    out_of_view_fraction,
)
from mixdepth.methods.options import check_choice, check_guide, check_loss_resolution, check_weight, checked_hint_sweep

__all__ = ["BaselineMethod"]


class BaselineMethod(nn.Module):
    """One disparity per pixel; SSIM + L1, minimum reprojection, automasking and edge-aware smoothness.

    Args:
        depth_range: the data's expected depth range ``[min, max]`` (metres); the output parametrisation follows
            it (see :func:`mixdepth.core.output_range.output_range`). ``None``: the fixed ``[0.1, 100]`` m from 10 m.
        range_margin: factor between the data range and the disparity sigmoid's range.
        min_depth, max_depth: explicit range of the disparity sigmoid (``None``: from ``depth_range``).
        init_depth: depth that a raw output of 0 means: ``"auto"`` (from ``depth_range``), a depth, or ``None``
            (the sigmoid's mid-range).
        smoothness_weight: ``lambda_s`` (1e-3).
        automask: let identity errors join the minimum.
        ssim_weight: SSIM weight of the photometric error (0.85).
        automask_stereo: let the unwarped stereo partner join the identity candidates (Monodepth2).
        compile: run the per-source warp and photometric error through ``torch.compile``.
        loss_resolution: ``"full"`` (Monodepth2: every scale's disparity upsampled and compared at the input
            resolution) or ``"scale"`` (Monodepth, SfMLearner: each scale compared at its own resolution, against
            area-downsampled images with rescaled intrinsics). The coarse comparisons see blurred images, whose
            photometric basin spans more pixels of the input: a disparity or a rotation far from the truth still
            gets a gradient towards it (``docs/results/synthetic.md``, sections 3 and 6).
        hint_weight: weight of the stereo depth hints (Watson et al. 2019; 0 = off, the paper): a winner-take-all
            disparity sweep of the stereo partner over ``depth_range``
            (:func:`~mixdepth.losses.depth_hints.stereo_hint`) supervises ``|log disp - log disp_hint|`` wherever
            the hint's photometric error is lower than the prediction's. Needs the stereo source (mode S or MS).
        hint_window: the sweep's SSIM window, ``"centred"`` (the loss's own) or ``"shiftable"`` (the best of the
            nine windows containing the pixel, which does not fatten foreground edges).
        hint_lr_check_px: drop the hint where a sweep from the partner's side disagrees by more than this many
            pixels (half-occlusions); 0 = no check, half the sweep's cost.
        error_window: the photometric error's window (see :class:`~mixdepth.methods.MixtureMethod`).
        disp_guide_radius: 0 (the paper) or the radius of a colour-guided filter that the disparity passes through
            at inference, under the input image (:func:`mixdepth.core.guided_filter.guided_filter`): the single
            output's counterpart of the mixture's ``alpha_guide_radius``, the control that says whether a gain of
            the guided selection is the mixture's or the filter's (docs/results/synthetic.md, section 28).
        disp_guide_eps: the filter's ridge penalty, in squared colour units of the ``[0, 1]`` image.
        disp_guide_training: also train through the filter (every scale's disparity at the loss's resolution,
            under the target image): the control for the mixture's ``alpha_guide_training``.
    """

    out_channels = 1
    # Options that change only how a trained model predicts (mixdepth-eval / mixdepth-infer ``inference=...``).
    inference_options = ("disp_guide_radius", "disp_guide_eps")

    def __init__(
        self,
        depth_range: tuple[float, float] | list[float] | None = None,
        range_margin: float = 2.0,
        min_depth: float | None = None,
        max_depth: float | None = None,
        init_depth: float | str | None = "auto",
        smoothness_weight: float = 1e-3,
        automask: bool = True,
        ssim_weight: float = SSIM_WEIGHT,
        automask_stereo: bool = False,
        compile: bool = False,
        loss_resolution: str = "full",
        hint_weight: float = 0.0,
        hint_window: str = "centred",
        hint_lr_check_px: float = 0.0,
        error_window: str = "centred",
        disp_guide_radius: int = 0,
        disp_guide_eps: float = 1e-3,
        disp_guide_training: bool = False,
    ) -> None:
        super().__init__()
        self.disp_guide_radius, self.disp_guide_eps, self.disp_guide_training = check_guide(
            "disp_guide", disp_guide_radius, disp_guide_eps, disp_guide_training
        )
        self.loss_resolution = check_loss_resolution(loss_resolution)
        self.hint_weight = check_weight("hint_weight", hint_weight)
        self.error_window = check_choice("error_window", error_window, ERROR_WINDOWS)
        self.output_range = output_range(depth_range, range_margin, min_depth, max_depth, init_depth)
        self.hint_sweep = checked_hint_sweep(depth_range, self.output_range, hint_window, hint_lr_check_px)
        self.min_depth, self.max_depth = self.output_range.min_depth, self.output_range.max_depth
        self.logit_offset = self.output_range.logit_offset
        self.smoothness_weight, self.automask, self.ssim_weight = smoothness_weight, automask, ssim_weight
        self.automask_stereo = automask_stereo
        self.compile_errors = bool(compile)
        self._error = compiled(self._source_error) if compile else self._source_error

    def _source_error(
        self,
        source: torch.Tensor,
        disp: torch.Tensor,
        K: torch.Tensor,
        transform: torch.Tensor,
        target: torch.Tensor,
        target_stats: TargetStats,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Photometric error ``(B, 1, H, W)`` and validity of one source view warped with ``disp``."""
        warped, valid = warp(source, disp, K, transform)
        error = photometric_error(warped, target, self.ssim_weight, target_stats)
        if self.error_window == "shiftable_ssim":
            l1_term = (1 - self.ssim_weight) * (warped - target).abs().mean(1, keepdim=True)
            error, _ = best_ssim_window_errors(error, None, l1_term, valid)
        return error, valid

    @property
    def uses_hint(self) -> bool:
        """Whether the loss sweeps the stereo partner for a depth hint (needs the stereo source)."""
        return self.hint_weight > 0

    def decode(self, raw: torch.Tensor) -> torch.Tensor:
        """``(B, 1, h, w)`` raw output -> ``(B, 1, h, w)`` disparity."""
        if raw.ndim != 4 or raw.shape[1] != 1:
            raise ValueError(f"raw must be (B, 1, h, w), got {tuple(raw.shape)}")
        return disparity_from_logits(raw + self.logit_offset, self.min_depth, self.max_depth)

    def predict(
        self, raw: torch.Tensor, size: tuple[int, int], image: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """``disp`` and ``depth`` ``(B, 1, H, W)`` at ``size``; ``image`` ``(B, 3, h, w)``, the network's input,
        guides the disparity where ``disp_guide_radius > 0``."""
        disp = upsample(self.decode(raw), size)
        if self.disp_guide_radius:
            disp = self._guided(disp, image)
        return {"disp": disp, "depth": 1.0 / disp}

    def _guided(self, disp: torch.Tensor, image: torch.Tensor | None) -> torch.Tensor:
        """``disp`` ``(B, 1, H, W)`` through the guided filter under ``image`` (``disp_guide_radius``)."""
        guided = guided_by_image(disp, image, self.disp_guide_radius, self.disp_guide_eps, "disp_guide")
        # The filter can overshoot a step a little; a disparity stays inside the output's range.
        return guided.clamp(1.0 / self.max_depth, 1.0 / self.min_depth)

    def forward(
        self,
        outputs: list[torch.Tensor],
        target: torch.Tensor,
        sources: dict[str, torch.Tensor],
        transforms: dict[str, torch.Tensor],
        K: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """Training loss; same arguments as :meth:`mixdepth.methods.MixtureMethod.forward` with 1-channel outputs.

        Returns:
            ``loss``, ``loss/photometric``, ``loss/smooth``, ``stats/automasked`` and ``stats/out_of_view``; with
            depth hints also ``loss/hint`` and ``stats/hint_used`` (share of pixels where the hint wins).
        """
        check_loss_inputs(outputs, target, sources, transforms, K, self.out_channels)
        # The images, target statistics and identity errors of each comparison resolution, computed once (with
        # loss_resolution="full" every scale shares the full-resolution ones).
        comparison_at = comparisons_by_size(self, target, sources, transforms, K)
        totals: dict[str, torch.Tensor] = {}
        for scale, raw in enumerate(outputs):
            disp_native = self.decode(raw)
            smooth = edge_aware_smoothness(disp_native, image_at(target, tuple(raw.shape[-2:]))) / 2.0**scale
            size = tuple(target.shape[-2:]) if self.loss_resolution == "full" else tuple(raw.shape[-2:])
            at = comparison_at(size)
            disp = upsample(disp_native, size)
            if self.disp_guide_training:
                disp = self._guided(disp, at.target)
            errors, valids = [], []
            for name, source in at.sources.items():
                error, valid = self._error(source, disp, at.K, transforms[name], at.target, at.target_stats)
                errors.append(error)
                valids.append(valid)
            error, _, usable, automasked = min_over_sources(errors, None, valids, at.identity)
            if self.error_window == "shiftable":
                error, _ = best_window_errors(error, None, automasked)
            photometric = masked_mean(error, usable)
            parts = {
                "loss": photometric + self.smoothness_weight * smooth,
                "loss/photometric": photometric.detach(),
                "loss/smooth": smooth.detach(),
                "stats/automasked": automasked.float().mean().detach(),
                "stats/out_of_view": out_of_view_fraction(valids),
            }
            if at.hint is not None:
                hint = masked_mean(hint_loss_map(disp, at.hint, error), usable)
                parts["loss"] = parts["loss"] + self.hint_weight * hint
                parts["loss/hint"] = hint.detach()
                parts["stats/hint_used"] = masked_mean((at.hint.error < error).float(), usable).detach()
            for key, value in parts.items():
                totals[key] = totals.get(key, 0.0) + value / len(outputs)
        return totals
