# @package _global_
# The mixture recipe that came closest to issue 11's targets on the synthetic data (docs/results/synthetic.md
# sections 10-37: 3600 steps, mode S, three seeds): stereo depth hints that pull the component nearer the hint and
# give alpha its target, neighbour propagation that pulls the farther component beyond an outline, L_alpha weighted
# by the cost of a wrong choice, and alpha from a decoder of its own. Off by default: the defaults are the paper's.
# Needs a stereo partner (mode S or MS). Its same-budget control is recipe=sharp_baseline:
#   mixdepth-train -m experiment=synthetic_repro mode=S recipe=sharp,sharp_baseline
# The method the options are for; another model= is refused before training (mixdepth.config.check_config).
recipe_method: mixdepth.methods.MixtureMethod
defaults:
  - override /model: mixture

model:
  hint_weight: 1.0
  hint_component: nearest
  hint_alpha: true
  alpha_weight: 1.0
  alpha_pixel_weight: choice_cost
  propagation_weight: 0.1
  propagation_target: farther

system:
  alpha_decoder: separate
