"""The mixture method: decoding, the training loss of the paper (Section 3.3) and inference (eq. 14)."""

from __future__ import annotations

import torch
from torch import nn

from mixdepth.core.distribution import (
    MIXTURE_CHANNELS,
    MixtureParams,
    VarianceModel,
    decode_mixture,
    predict_mixture,
)
from mixdepth.core.guided_filter import keep_known
from mixdepth.core.output_range import component_logit_offsets, output_range
from mixdepth.core.photometric import SSIM_WEIGHT, ErrorVarianceMethod
from mixdepth.losses.reprojection import best_window_errors, min_over_sources
from mixdepth.losses.selection import GateRule, SelectionRule, component_gate, selection_weights
from mixdepth.methods.common import (
    ComparisonImages,
    check_loss_inputs,
    comparisons_by_size,
    compiled,
    guided_by_image,
    image_at,
    masked_mean,
    recomputed,
    selection_moments,
)
from mixdepth.methods.mixture_errors import component_errors
from mixdepth.methods.mixture_options import (
    check_error_windows,
    check_hint_alpha,
    check_loser_pixels,
    check_mixture_choices,
)
from mixdepth.methods.mixture_terms import mixture_smoothness, mixture_terms, scale_loss, training_stats
from mixdepth.methods.options import (
    check_count,
    check_fraction,
    check_guide,
    check_guide_known,
    check_loss_resolution,
    check_threshold,
    check_weight,
    checked_hint_sweep,
)

# Alpha's logit is taken of alpha clamped this far inside (0, 1): sigmoid(+-13.8) before the guided filter.
_ALPHA_LOGIT_EPS = 1e-6

__all__ = ["MixtureMethod"]


class MixtureMethod(nn.Module):
    """Two-component Gaussian mixture disparity with propagated variance (the paper's method).

    Total loss, averaged over scales: ``L = L_mu + L_sigma + lambda_alpha L_alpha + lambda_s L_s``.

    Args:
        variance: disparity variance model (ablation variant); default per-pixel.
        depth_range: the data's expected depth range ``[min, max]`` (metres); the output parametrisation follows
            it (see :func:`mixdepth.core.output_range.output_range`). ``None``: the fixed ``[0.1, 100]`` m from 10 m.
        range_margin: factor between the data range and the disparity sigmoid's range.
        min_depth, max_depth: explicit range of the disparity sigmoid (``None``: from ``depth_range``).
        init_depth: depth that a raw output of 0 means: ``"auto"`` (from ``depth_range``), a depth, or ``None``
            (the sigmoid's mid-range).
        init_spread: factor ``>= 1`` between the components' starting depths and ``init_depth``: component 1
            starts at ``init_depth / init_spread``, component 2 at ``init_depth * init_spread`` (paper: 1, both at
            the same start; see :func:`~mixdepth.core.output_range.component_logit_offsets`).
        error_variance: ``"window"`` (first-order over the SSIM window, default) or ``"center"`` (released code).
        selection: ``"cdf"`` (paper eq. 10) or ``"posterior"`` (released code, ``alpha * Phi``).
        gate: ``"w"`` (round(w_k), paper) or ``"alpha"`` (round(alpha), released code).
        alpha_weight: ``lambda_alpha`` (0.1).
        smoothness_weight: ``lambda_s`` (1e-3), applied to both means.
        log_var_smoothness_weight: smoothness on the log variances (released code uses 1e-3; paper: 0).
        automask: let identity errors join the minimum (Monodepth2).
        ssim_weight: SSIM weight of the photometric error (0.85).
        ssim_context: ``"component"`` (paper: each component's SSIM window is its own warped image) or
            ``"selected"`` (the neighbours come from the image alpha selects; see
            :mod:`mixdepth.core.photometric_context`; the error variance is then with respect to the centre disparity,
            whatever ``error_variance`` says).
        sigma_loss: ``"paper"`` (``L_sigma = (sigma_E - mu_E)^2`` as printed, eq. 12: its gradient also moves the
            depth and pose through ``mu_E`` and the colour sensitivities) or ``"variance_only"`` (released code:
            ``mu_E`` and the sensitivities are detached, so ``L_sigma`` trains only the variances).
        alpha_automasked: ``"include"`` (automasked pixels enter ``L_alpha``, where ``w = 0.5`` pulls alpha to 0.5)
            or ``"exclude"`` (the paper's "static pixels are filtered out"; the released code drops them too).
        alpha_out_of_view: ``"include"`` (pixels where only one component's warp stays inside a source enter
            ``L_alpha``: there ``w`` is 1 for that component, so alpha learns to pick whichever hypothesis lands in
            view, the farther one at the left border of a left target in mode S) or ``"exclude"`` (``L_alpha`` only
            where both components have a valid warp; a missing match is no evidence for either).
        automask_stereo: let the unwarped stereo partner join the identity candidates (Monodepth2 and the released
            code do; off keeps mode S free of automasking).
        compile: run the per-source warp, SSIM and error variance through ``torch.compile`` (same values and
            gradients to float rounding; the first call compiles, which takes minutes on a CPU).
        recompute_errors: keep only the inputs of each per-source comparison for the backward pass and recompute
            the rest there (activation checkpointing): the same gradients, 1/13 of the memory kept for backward,
            and faster where memory is the bottleneck (two CPU cores, 192x640: about 1.3x faster at batch 8,
            1.25x slower at batch 2; ``docs/benchmarks.md``).
        alpha_threshold: inference selects component 2 where ``alpha >= alpha_threshold`` (paper eq. 14: 0.5; an
            option of this project, to be chosen on the validation split: ``experiments/selection_threshold.py``).
            Training is unchanged (the gate follows ``w`` or ``alpha >= 0.5``).
        nearer_threshold: ``None`` (eq. 14 with ``alpha_threshold``) or a depth-order rule instead: the nearer
            component only where alpha gives it at least this probability
            (:func:`mixdepth.core.distribution.second_selected`); inference only, chosen on the validation split.
        alpha_guide_radius: 0 (the paper) or the radius of a colour-guided filter that alpha passes through at
            inference, under the input image, before eq. 14 selects
            (:func:`mixdepth.core.guided_filter.guided_filter`, applied to alpha's logit): it moves alpha's 0.5
            crossing onto the image's outlines, as a matting filter snaps a coarse mask
            (docs/results/synthetic.md, section 28). Choose it, with ``alpha_guide_eps``, on the validation split
            (``experiments/guided_selection.py``).
        alpha_guide_eps: the filter's ridge penalty, in squared colour units of the ``[0, 1]`` image.
        alpha_guide_known: ``None`` (every pixel takes the filtered alpha) or the confidence ``|2 alpha - 1|`` from
            which a pixel keeps its own alpha, as a matting trimap's known region
            (:func:`mixdepth.core.guided_filter.keep_known`); a knob between eq. 14 and the filter everywhere.
        alpha_guide_training: also train through the filter (every scale's alpha, at the loss's resolution, under
            the target image; a trainable guided-filter layer, Wu et al. 2018), so the network learns the alpha
            whose filtered version fits its target instead of placing the crossing itself.
        alpha_target: what ``L_alpha`` teaches alpha: ``"w"`` (paper eq. 13, the soft weights, near 0.5 wherever
            the error distributions overlap) or ``"gate"`` (the one-hot choice that ``L_mu`` trains, so that alpha
            learns the decision inference makes).
        alpha_pixel_weight: how ``L_alpha`` weighs its pixels: ``"uniform"`` (paper eq. 13, a plain mean) or
            ``"choice_cost"`` (each pixel by what a wrong choice costs there, the components' log-disparity gap,
            :func:`~mixdepth.losses.selection.choice_cost`; a weighted mean, so the term keeps its scale). Where the
            two components agree the target is a coin toss that only pulls alpha to 0.5.
        loser_weight: weight ``epsilon`` of the component that the gate does *not* pick in ``L_mu`` (paper: 0, a
            hard winner-take-all). With ``epsilon > 0`` the other component is still pulled, weakly, towards its
            own photometric minimum wherever both warps are valid, so it cannot drift to a depth that no pixel
            supports (the "far everywhere" component 2 of ``docs/results/synthetic.md``) and stays a nearby second
            hypothesis where the winner is decided. ``L_sigma`` and ``L_alpha`` are unchanged.
        loser_pixels: where ``loser_weight`` applies: ``"all"`` (wherever both warps are valid) or ``"occluding"``
            (only where the loser is nearer than the winner and its selection weight at most 0.2: a foreground
            carried over an occlusion edge, :func:`~mixdepth.losses.selection.occluding_loser`).
        loss_resolution: ``"full"`` (Monodepth2, the paper: every scale's mixture upsampled and compared at the
            input resolution) or ``"scale"`` (each scale compared at its own resolution against area-downsampled
            images; see :class:`~mixdepth.methods.BaselineMethod`).
        hint_weight: weight of the stereo depth hints (0 = off, the paper; see
            :class:`~mixdepth.methods.BaselineMethod`). The hint joins ``L_mu``: it pulls the component that the
            gate trains at a pixel (``hint_component="gate"``) or the one whose mean is nearer the hint
            (``"nearest"``: a stable assignment, which the gate's flips between components are not), where the
            hint's error is lower than that component's, so it supplies a
            hypothesis without forcing both components onto it.
        selection_error: what ``w`` (eqs. 8-10) compares: ``"loss"`` (the paper: the training loss's SSIM + L1),
            ``"pixel"`` (the L1 term alone) or ``"shiftable"`` (the best 3x3 window containing the pixel); ``L_mu``,
            ``L_sigma`` still train the loss's error (``docs/results/synthetic.md``, sections 15-16; see
            :func:`~mixdepth.methods.common.selection_moments`).
        error_window: the error both the selection and the losses use at a pixel: ``"centred"`` (paper eq. 7),
            ``"shiftable"`` or ``"shiftable_ssim"`` (:mod:`mixdepth.losses.reprojection`); also a baseline option.
        hint_alpha: ``L_alpha``'s target, wherever the hint sweep found a match, is the component whose mean is
            nearer the hint (one-hot) instead of ``alpha_target``'s: the selection learns from the sweep's sharp
            decision where the components' photometric errors barely differ. Computes the hint even with
            ``hint_weight=0``; needs the stereo source.
        hint_alpha_decided_w: with ``hint_alpha``, where ``|w_2 - w_1|`` is at least this the target is ``w``'s
            choice instead of the hint's (``None``: the hint's everywhere it matched; ``docs/results/synthetic.md``
            section 31: with the temporal neighbours in mode MS a decided ``w`` is right more often than the hint).
        hint_window, hint_lr_check_px: how the hint is swept (see :class:`~mixdepth.methods.BaselineMethod`).
        propagation_weight: weight of a pull on the component the gate does *not* pick towards the neighbouring
            winner most unlike the pixel's own (0 = off, the paper; :mod:`mixdepth.losses.hypotheses`): next to an
            outline the loser then holds the other side's surface for the selection to take.
        propagation_radius: how far that neighbour may be, in pixels of the comparison resolution (``>= 1``).
        propagation_min_weight: only a neighbour whose winner has at least this selection weight is a candidate
            (0: every winner; an undecided one is often a stereo ambiguity).
        propagation_min_support: only a neighbour's winner that at least this many winners of the neighbourhood
            agree with (within 10 %, itself included) is a candidate (1: any; an isolated one is often an ambiguity).
        propagation_target: ``"loser"`` (above), ``"farther"``: pull the farther component towards the farthest
            neighbouring winner beyond it instead (:func:`~mixdepth.losses.hypotheses.farther_hypothesis`; section
            34), or ``"both"``: the two pulls added (section 36: under ``"farther"`` alone the loser drifts).
    """

    out_channels = MIXTURE_CHANNELS
    # Options that change only how a trained model predicts (mixdepth-eval / mixdepth-infer ``inference=...``).
    inference_options = (
        "alpha_threshold",
        "nearer_threshold",
        "alpha_guide_radius",
        "alpha_guide_eps",
        "alpha_guide_known",
    )

    def __init__(
        self,
        variance: VarianceModel | None = None,
        depth_range: tuple[float, float] | list[float] | None = None,
        range_margin: float = 2.0,
        min_depth: float | None = None,
        max_depth: float | None = None,
        init_depth: float | str | None = "auto",
        init_spread: float = 1.0,
        error_variance: ErrorVarianceMethod = "window",
        selection: SelectionRule = "cdf",
        gate: GateRule = "w",
        alpha_weight: float = 0.1,
        smoothness_weight: float = 1e-3,
        log_var_smoothness_weight: float = 0.0,
        automask: bool = True,
        ssim_weight: float = SSIM_WEIGHT,
        ssim_context: str = "component",
        sigma_loss: str = "paper",
        alpha_automasked: str = "include",
        alpha_out_of_view: str = "exclude",
        automask_stereo: bool = False,
        compile: bool = False,
        recompute_errors: bool = False,
        alpha_threshold: float = 0.5,
        nearer_threshold: float | None = None,
        alpha_guide_radius: int = 0,
        alpha_guide_eps: float = 1e-3,
        alpha_guide_known: float | None = None,
        alpha_guide_training: bool = False,
        alpha_target: str = "w",
        alpha_pixel_weight: str = "uniform",
        loser_weight: float = 0.0,
        loser_pixels: str = "all",
        loss_resolution: str = "full",
        hint_weight: float = 0.0,
        hint_window: str = "centred",
        hint_lr_check_px: float = 0.0,
        hint_component: str = "gate",
        hint_alpha: bool = False,
        hint_alpha_decided_w: float | None = None,
        selection_error: str = "loss",
        error_window: str = "centred",
        propagation_weight: float = 0.0,
        propagation_radius: int = 1,
        propagation_min_weight: float = 0.0,
        propagation_min_support: int = 1,
        propagation_target: str = "loser",
    ) -> None:
        super().__init__()
        check_mixture_choices(
            hint_component=hint_component,
            loser_pixels=loser_pixels,
            propagation_target=propagation_target,
            sigma_loss=sigma_loss,
            alpha_automasked=alpha_automasked,
            alpha_out_of_view=alpha_out_of_view,
            alpha_target=alpha_target,
            alpha_pixel_weight=alpha_pixel_weight,
            ssim_context=ssim_context,
            selection_error=selection_error,
            error_window=error_window,
            error_variance=error_variance,
            selection=selection,
            gate=gate,
        )
        self.loss_resolution = check_loss_resolution(loss_resolution)
        self.hint_weight, self.hint_component = check_weight("hint_weight", hint_weight), hint_component
        self.hint_alpha, self.hint_alpha_decided_w = check_hint_alpha(hint_alpha, hint_alpha_decided_w)
        self.loser_weight = check_fraction("loser_weight", loser_weight, " (paper: 0)")
        self.loser_pixels = check_loser_pixels(loser_pixels, self.loser_weight)
        self.propagation_weight = check_weight("propagation_weight", propagation_weight)
        self.propagation_radius = check_count("propagation_radius", propagation_radius)
        self.propagation_min_weight = check_fraction("propagation_min_weight", propagation_min_weight)
        self.propagation_min_support = check_count("propagation_min_support", propagation_min_support)
        self.propagation_target, self.alpha_out_of_view = propagation_target, alpha_out_of_view
        self.alpha_threshold = check_threshold("alpha_threshold", alpha_threshold, " (0.5: paper eq. 14)")
        self.nearer_threshold = (
            None if nearer_threshold is None else check_threshold("nearer_threshold", nearer_threshold, " or null")
        )
        self.alpha_guide_radius, self.alpha_guide_eps, self.alpha_guide_training = check_guide(
            "alpha_guide", alpha_guide_radius, alpha_guide_eps, alpha_guide_training
        )
        self.alpha_guide_known = check_guide_known("alpha_guide", alpha_guide_known, self.alpha_guide_radius)
        self.alpha_target, self.alpha_pixel_weight = alpha_target, alpha_pixel_weight
        self.selection_error, self.error_window = check_error_windows(selection_error, error_window)
        self.variance = variance if variance is not None else VarianceModel()
        self.output_range = output_range(depth_range, range_margin, min_depth, max_depth, init_depth)
        self.min_depth, self.max_depth = self.output_range.min_depth, self.output_range.max_depth
        self.hint_sweep = checked_hint_sweep(depth_range, self.output_range, hint_window, hint_lr_check_px)
        # The shared start's offset; with init_spread > 1 each component has its own, in component_offsets.
        self.logit_offset = self.output_range.logit_offset
        self.component_offsets = component_logit_offsets(self.output_range, init_spread)
        self.init_spread = float(init_spread)
        self.error_variance, self.selection, self.gate = error_variance, selection, gate
        self.alpha_weight, self.smoothness_weight = alpha_weight, smoothness_weight
        self.log_var_smoothness_weight = log_var_smoothness_weight
        self.automask, self.ssim_weight = automask, ssim_weight
        self.ssim_context = ssim_context
        self.sigma_loss, self.alpha_automasked, self.automask_stereo = sigma_loss, alpha_automasked, automask_stereo
        self.compile_errors = bool(compile)
        # Warp, SSIM and variance of one source: ~90 % of the loss, and at full resolution for every scale and
        # source, so one compiled graph serves them all (see mixdepth.methods.common.compiled).
        errors = compiled(self._component_errors) if compile else self._component_errors
        self.recompute_errors = bool(recompute_errors)
        self._errors = recomputed(errors) if recompute_errors else errors

    @property
    def uses_hint(self) -> bool:
        """Whether the loss sweeps the stereo partner for a depth hint (needs the stereo source)."""
        return self.hint_weight > 0 or self.hint_alpha

    def decode(self, raw: torch.Tensor) -> MixtureParams:
        """``(B, 5, h, w)`` raw output -> :class:`MixtureParams` at ``(h, w)``."""
        return decode_mixture(raw, self.variance, self.min_depth, self.max_depth, self.component_offsets)

    def predict(
        self, raw: torch.Tensor, size: tuple[int, int], image: torch.Tensor | None = None
    ) -> dict[str, torch.Tensor]:
        """Inference outputs at ``size`` (see :func:`mixdepth.core.distribution.predict_mixture`); ``image``
        ``(B, 3, h, w)``, the network's input, guides alpha where ``alpha_guide_radius > 0``."""
        params = self.decode(raw).resized(size)
        if self.alpha_guide_radius:
            params = self._guided(params, image)
        return predict_mixture(params, size, self.alpha_threshold, self.nearer_threshold)

    def _guided(self, params: MixtureParams, image: torch.Tensor | None) -> MixtureParams:
        """``params`` with alpha's logit through the guided filter under ``image`` (``alpha_guide_radius``): in
        logit space, so that alpha stays a probability and keeps its gradient where the filter overshoots."""
        logit = torch.logit(params.alpha, eps=_ALPHA_LOGIT_EPS)
        guided = guided_by_image(logit, image, self.alpha_guide_radius, self.alpha_guide_eps, "alpha_guide")
        alpha = torch.sigmoid(guided)
        if self.alpha_guide_known is not None:
            alpha = keep_known(params.alpha, alpha, self.alpha_guide_known)
        return MixtureParams(params.mu, params.var, alpha)

    def _component_errors(self, *comparison) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:func:`~mixdepth.methods.mixture_errors.component_errors` of ``comparison`` = ``(params, targets,
        target_stats, source, transform, K)`` under this method's settings: both components' error mean, variance
        and validity ``(B, 2, H, W)`` for one source view."""
        return component_errors(self, *comparison)

    def forward(
        self,
        outputs: list[torch.Tensor],
        target: torch.Tensor,
        sources: dict[str, torch.Tensor],
        transforms: dict[str, torch.Tensor],
        K: torch.Tensor,
    ) -> dict[str, torch.Tensor]:
        """Training loss.

        Args:
            outputs: per scale ``s``, raw ``(B, 5, H/2^s, W/2^s)`` decoder output.
            target: ``(B, 3, H, W)`` target image.
            sources: source images ``(B, 3, H, W)`` by frame id.
            transforms: ``T_src_from_tgt`` ``(B, 4, 4)`` by frame id.
            K: ``(B, 3, 3)`` intrinsics at ``(H, W)``.

        Returns:
            ``loss`` (differentiable scalar), the terms ``loss/mu``, ``loss/sigma``, ``loss/alpha``, ``loss/smooth``
            and detached diagnostics under ``stats/``.
        """
        check_loss_inputs(outputs, target, sources, transforms, K, self.out_channels)
        twice = (2, 1, 1, 1)  # one copy per component, as _component_errors batches them
        # Per comparison resolution (one with loss_resolution="full"): the images, the target's statistics and the
        # identity errors, and the target and its statistics repeated once per component.
        shared_at = comparisons_by_size(self, target, sources, transforms, K)
        images: dict[tuple[int, int], tuple[ComparisonImages, torch.Tensor, tuple[torch.Tensor, torch.Tensor]]] = {}

        def comparison_at(size: tuple[int, int]):
            if size not in images:
                at = shared_at(size)
                stats = (at.target_stats[0].repeat(twice), at.target_stats[1].repeat(twice))
                images[size] = (at, at.target.repeat(twice), stats)
            return images[size]

        totals: dict[str, torch.Tensor] = {}

        def accumulate(key: str, value: torch.Tensor) -> None:
            totals[key] = totals.get(key, 0.0) + value / len(outputs)

        for scale, raw in enumerate(outputs):
            params = self.decode(raw)
            scaled_target = image_at(target, tuple(raw.shape[-2:]))
            smooth, log_var_smooth = mixture_smoothness(
                params, scaled_target, scale, with_log_var=self.log_var_smoothness_weight > 0
            )
            size = tuple(target.shape[-2:]) if self.loss_resolution == "full" else tuple(raw.shape[-2:])
            at, targets, target_stats = comparison_at(size)
            full = params.resized(size)
            if self.alpha_guide_training:
                full = self._guided(full, at.target)
            per_source = [
                self._errors(full, targets, target_stats, at.sources[n], transforms[n], at.K) for n in at.sources
            ]
            means, variances, valids = (list(x) for x in zip(*per_source, strict=True))
            mean, var, usable, automasked = min_over_sources(means, variances, valids, at.identity)
            if self.error_window == "shiftable":
                mean, var = best_window_errors(mean, var, automasked)
            select_mean, select_var = selection_moments(
                self.selection_error, full, targets, at, transforms, valids, automasked, mean, var
            )
            weights = selection_weights(select_mean, select_var, full.alpha, self.selection)
            gate = component_gate(weights, full.alpha, self.gate)
            terms = mixture_terms(self, full, at.hint, mean, var, usable, automasked, weights, gate)
            if at.hint is not None:
                with torch.no_grad():
                    hint_used = (at.hint.error < mean).any(1, keepdim=True).float()
                    accumulate("stats/hint_used", masked_mean(hint_used, usable.any(dim=1, keepdim=True)))
            accumulate("loss", scale_loss(self, terms, smooth, log_var_smooth))
            for key, value in terms.items():
                accumulate(f"loss/{key}", value.detach())
            accumulate("loss/smooth", smooth.detach())
            for key, value in training_stats(full, weights, var, automasked, valids).items():
                accumulate(f"stats/{key}", value)
        return totals
