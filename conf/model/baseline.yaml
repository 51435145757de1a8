# Single-disparity Monodepth2 loss: the paper's "MD2" / "HR-Depth" rows.
_target_: mixdepth.methods.BaselineMethod
min_depth: 0.1
max_depth: 100.0
# Depth a raw network output of 0 maps to (keeps reprojections in view at the start; null = sigmoid mid-range).
init_depth: 10.0
smoothness_weight: 1.0e-3
automask: true
