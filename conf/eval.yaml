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
device: auto
