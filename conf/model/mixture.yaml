# The paper's method: two-component disparity mixture with propagated variance.
_target_: mixdepth.methods.MixtureMethod
variance: ${variance}
min_depth: 0.1
max_depth: 100.0
# Depth a raw network output of 0 maps to (keeps reprojections in view at the start; null = sigmoid mid-range).
init_depth: 10.0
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
