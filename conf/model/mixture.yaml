# The paper's method: two-component disparity mixture with propagated variance.
_target_: mixdepth.methods.MixtureMethod
variance: ${variance}
# Output parametrisation: the disparity sigmoid spans [min / range_margin, max * range_margin] of the data's expected
# depths and starts at their geometric mean (mixdepth.core.output_range.output_range). min_depth / max_depth / init_depth
# override it (init_depth: auto = derived, null = the sigmoid's mid-range, or a depth in metres).
depth_range: ${data.depth_range}
range_margin: 2.0
min_depth: null
max_depth: null
init_depth: auto
# Factor >= 1 between the components' starts and init_depth: component 1 starts at init_depth / init_spread, component 2
# at init_depth * init_spread (paper: 1; (max/min)^(1/4) = 2.236 for the synthetic [3, 75] m puts each at the log-middle
# of its half of the range). Not with init_from, whose copied head already holds the depths.
init_spread: 1.0
# window: first-order variance over the SSIM window (default); center: the released code's simplification.
error_variance: window
# cdf: paper eq. 12; posterior: released code (alpha * Phi).
selection: cdf
# w: gate L_mu/L_sigma by round(w) (paper); alpha: by round(alpha) (released code).
gate: w
alpha_weight: 0.1
smoothness_weight: 1.0e-3
log_var_smoothness_weight: 0.0
automask: true
# component: each component's SSIM window is its own warped image (paper); selected: the window's neighbours come
# from the image alpha selects (this project's option, see mixdepth/photometric_context.py).
ssim_context: component
# paper: L_sigma = (sigma_E - mu_E)^2 as printed (also moves depth and pose); variance_only: released code (mu_E and
# the colour sensitivities detached, L_sigma trains only the variances).
sigma_loss: paper
# include: automasked pixels enter L_alpha (w = 0.5 there); exclude: static pixels filtered out of L_alpha.
alpha_automasked: include
# include: pixels where only one component's warp stays in view enter L_alpha (w = 1 for it, so alpha learns to pick
# the hypothesis that lands in view); exclude: L_alpha only where both components have a valid warp.
alpha_out_of_view: exclude
# Let the unwarped stereo partner join the automask candidates (Monodepth2, released code).
automask_stereo: false
# Run the per-source warp, SSIM and error variance through torch.compile (the first step compiles: minutes on CPU).
compile: false
# Recompute each per-source comparison in the backward pass instead of keeping it (less memory; faster at large batch on CPU).
recompute_errors: false
# Inference selects component 2 where alpha >= alpha_threshold (paper eq. 14: 0.5). Choose another on the validation
# split only (experiments/selection_threshold.py); training does not use it.
alpha_threshold: 0.5
# Or select by depth order: the nearer component only where alpha gives it at least this probability (null: eq. 14
# with alpha_threshold). Inference only; choose it on the validation split (experiments/selection_threshold.py --rule nearer).
nearer_threshold: null
# 0 (the paper) or the radius of a colour-guided filter (He et al. 2010) alpha's logit passes through under the input
# image before eq. 14, so its 0.5 crossing lands on the image's outlines. Inference only; choose radius and eps on the
# validation split (experiments/guided_selection.py).
alpha_guide_radius: 0
alpha_guide_eps: 1.0e-3
# null (every pixel filtered) or the confidence |2 alpha - 1| from which a pixel keeps its own alpha (a matting
# trimap's known region): a knob between eq. 14 and the filter everywhere, wherever the filter applies.
alpha_guide_known: null
# Train through the same filter too (every scale's alpha at the loss's resolution, a trainable guided-filter layer).
alpha_guide_training: false
# What L_alpha teaches alpha: w (paper eq. 13, soft weights) or gate (the one-hot choice L_mu trains).
alpha_target: w
# How L_alpha weighs its pixels: uniform (paper eq. 13) or choice_cost (by what a wrong choice costs there, the
# components' log-disparity gap; where they agree the target is a coin toss that pulls alpha to 0.5).
alpha_pixel_weight: uniform
# Weight of the component the gate does not pick in L_mu (paper: 0, winner-take-all); above 0 the other component
# stays anchored to its own photometric minimum wherever both warps are valid.
loser_weight: 0.0
# Where loser_weight applies: all (wherever both warps are valid) or occluding (only where the loser is nearer than
# the winner and decisively worse: a foreground carried over an occlusion edge).
loser_pixels: all
# What the selection weights w compare: loss (the paper: the SSIM + L1 error), pixel (the per-pixel L1 term alone) or
# shiftable (each component's error from the best 3x3 window containing the pixel), so that an SSIM window reaching
# over an outline does not decide a background-side pixel; L_mu still uses the loss's SSIM + L1.
selection_error: loss
# The photometric error at a pixel, for the selection and the losses alike: centred (paper eq. 7, Monodepth2: the SSIM
# window centred on the pixel), shiftable (the best of the nine 3x3 windows containing it, which need not reach over
# an outline) or shiftable_ssim (that window's SSIM term plus the pixel's own L1 term).
error_window: centred
# full: every scale compared at the input resolution (Monodepth2, the paper); scale: each scale at its own
# resolution against downsampled images (Monodepth, SfMLearner), whose photometric basin is wider.
loss_resolution: full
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
# Which component the hint pulls: gate (the one L_mu trains at the pixel) or nearest (the one whose mean is nearer the hint).
hint_component: gate
# L_alpha's target where the hint sweep found a match: the component nearer the hint (true) or alpha_target's (false).
# With true, alpha_target acts only where the sweep found no match in view (in mode S a bit-identical run, section 20).
hint_alpha: false
# With hint_alpha: where the selection weights are at least this decided (|w_2 - w_1|), L_alpha's target is w's own
# choice instead of the hint's; null = the hint's wherever it matched (docs/results/synthetic.md section 31, mode MS).
hint_alpha_decided_w: null
# Neighbour-hypothesis propagation (PatchMatch-style; 0 = off, the paper): pulls the component that loses a pixel
# towards the neighbouring winner most unlike the pixel's own, |log d_loser - log d_neighbour|, so that next to an
# outline the loser holds the other side's surface (mixdepth.losses.hypotheses).
propagation_weight: 0.0
# How far that neighbour may be, in pixels of the comparison resolution.
propagation_radius: 1
# Only a neighbour whose winner has at least this selection weight w is propagated (0: every winner; an undecided
# winner, w near 0.5, is often a stereo ambiguity that would otherwise become every neighbour's target).
propagation_min_weight: 0.0
# Only a neighbour's winner that at least this many winners of the neighbourhood agree with (within 10 % in
# disparity, itself included) is propagated (1: any; an isolated winner is often a stereo ambiguity).
propagation_min_support: 1
# Which component is pulled: loser (above), or farther: the farther component towards the farthest neighbouring
# winner more than 10 % beyond it, where it holds an in-between depth at an outline (docs/results/synthetic.md s. 34),
# or both: the two pulls added (section 36).
propagation_target: loser
