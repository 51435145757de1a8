# Single-disparity Monodepth2 loss: the paper's "MD2" / "HR-Depth" rows.
_target_: mixdepth.methods.BaselineMethod
# Output parametrisation: the disparity sigmoid spans [min / range_margin, max * range_margin] of the data's expected
# depths and starts at their geometric mean (mixdepth.core.output_range.output_range). min_depth / max_depth / init_depth
# override it (init_depth: auto = derived, null = the sigmoid's mid-range, or a depth in metres).
depth_range: ${data.depth_range}
range_margin: 2.0
min_depth: null
max_depth: null
init_depth: auto
smoothness_weight: 1.0e-3
automask: true
# Let the unwarped stereo partner join the automask candidates (Monodepth2).
automask_stereo: false
# Run the per-source warp, SSIM and error variance through torch.compile (the first step compiles: minutes on CPU).
compile: false
# full: every scale compared at the input resolution (Monodepth2, the paper); scale: each scale at its own
# resolution against downsampled images (Monodepth, SfMLearner), whose photometric basin is wider.
loss_resolution: full
# The photometric error at a pixel, for the selection and the losses alike: centred (paper eq. 7, Monodepth2: the SSIM
# window centred on the pixel), shiftable (the best of the nine 3x3 windows containing it, which need not reach over
# an outline) or shiftable_ssim (that window's SSIM term plus the pixel's own L1 term).
error_window: centred
# Stereo depth hints (Watson et al. 2019; 0 = off, the paper): a winner-take-all disparity sweep of the stereo partner
# over depth_range supervises |log disp - log disp_hint| wherever the hint's photometric error beats the prediction's
# (mixdepth.losses.depth_hints; mode S or MS). For the mixture it pulls the component the gate trains.
hint_weight: 0.0
# The sweep's SSIM window: centred (the loss's own, which fattens foreground edges by about a pixel) or shiftable
# (the best of the nine 3x3 windows containing the pixel).
hint_window: centred
# Left-right check: drop the hint where a sweep from the partner's side disagrees by more than this many pixels
# (half-occlusions beside objects); 0 = off. Doubles the sweep's cost.
hint_lr_check_px: 0.0
# 0 (the paper) or the radius of a colour-guided filter (He et al. 2010) the disparity passes through under the input
# image at inference: the control for the mixture's alpha_guide_radius. Choose it on the validation split.
disp_guide_radius: 0
disp_guide_eps: 1.0e-3
# Train through the same filter (every scale, at the loss's resolution): the control for alpha_guide_training.
disp_guide_training: false
