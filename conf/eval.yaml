# Evaluation entry point (mixdepth-eval ckpt_path=... [data=...]). The model is rebuilt from the checkpoint;
# the network input size is the one the checkpoint was trained at unless input_height/input_width are given.
defaults:
  - _self_
  - data: synthetic
  - paths: default
  - hydra: default

task_name: eval
seed: 42
ckpt_path: ???
split: test
input_height: null
input_width: null
# null: as in training (monocular -> per-image median scaling; stereo-trained -> metric).
median_scaling: null
# Inference options of the checkpoint's method instead of the trained ones, e.g. inference={alpha_guide_radius:8,
# alpha_guide_eps:1.0e-4} or +inference.alpha_threshold=0.6 for a mixture, inference={disp_guide_radius:1} for a
# baseline; choose them on the validation split (experiments/selection_threshold.py, experiments/guided_selection.py).
inference: null
device: auto
# Write Figure 3 / Figure 4 style pictures of the first N images under <run dir>/figures (0 = none).
save_figures: 0
# Image row (fraction of the height) used for the Figure 4 profile.
figures_row: 0.5
# Also write a coloured PLY point cloud per figure image.
save_ply: false
