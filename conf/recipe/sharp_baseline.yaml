# @package _global_
# recipe=sharp's control: the single-disparity baseline with the same stereo depth hints (a hinted baseline; the
# mixture's other terms have no counterpart in it). Needs a stereo partner (mode S or MS).
# The method the options are for; another model= is refused before training (mixdepth.config.check_config).
recipe_method: mixdepth.methods.BaselineMethod
defaults:
  - override /model: baseline

model:
  hint_weight: 1.0
