# Disparity variance variant (paper Table 4 and text ablation); ignored by model=baseline.
_target_: mixdepth.core.distribution.VarianceModel
variant: const_color
init_log_var: -9.0
min_log_var: -20.0
max_log_var: 2.0
