# Training entry point (mixdepth-train). Defaults are the paper's (Section "Implementation Details") on the
# built-in synthetic data; `experiment=synthetic_cpu` is the small CPU preset used by `make train`.
defaults:
  - _self_
  - data: synthetic
  - model: mixture
  - variance: per_pixel
  - encoder: convnext_base
  - decoder: md2
  - mode: M
  - trainer: cpu
  - logger: tensorboard
  - callbacks: default
  - paths: default
  - hydra: default
  - experiment: null
  # A named set of method options found in docs/results/synthetic.md (null: the paper's; conf/recipe/).
  - recipe: null
  # After the experiment, so that a debug preset (fewer epochs, batches) wins over it.
  - debug: null

task_name: train
seed: 42
# Run the test split with the best checkpoint after fitting and write metrics.json.
test_after_fit: true
# Resume: a checkpoint path, or "last" = the newest checkpoints/last.ckpt of this run directory (hydra.run.dir=...)
# or else of the newest run under logs/train/ (training continues in that run's directory; docs/reliability.md).
ckpt_path: null
# A run directory that already holds checkpoints is refused unless this is a resume of it or overwrite=true
# (which deletes that run's checkpoints, TensorBoard logs and metrics first).
overwrite: false
# A resume is refused when a setting differs from the checkpoint's, including settings added to mixdepth after the
# checkpoint was written ('<absent>' there); true lets those new settings go on with their current values (printed).
resume_accept_new_keys: false
# Warm start: a new run initialised from a trained mixdepth checkpoint (e.g. a mixture from a baseline: both mean
# heads copied from the baseline's disparity head; mixdepth.checkpoint.warm_start).
init_from: null

optimizer:
  _target_: torch.optim.Adam
  _partial_: true
  lr: 1.0e-4

scheduler:
  _target_: torch.optim.lr_scheduler.StepLR
  _partial_: true
  step_size: 15
  gamma: 0.1

system:
  _target_: mixdepth.system.DepthSystem
  encoder: ${encoder}
  decoder: ${decoder}
  method: ${model}
  source_ids: ${mode.source_ids}
  pose_net: ${mode.pose_net}
  optimizer: ${optimizer}
  scheduler: ${scheduler}
  median_scaling: ${mode.median_scaling}
  eval_min_depth: ${data.eval_min_depth}
  eval_max_depth: ${data.eval_max_depth}
  num_logged_images: 2
  dense_gt: ${data.dense_gt}
  # Diagnostic: ground-truth poses (synthetic data) instead of the pose network: true (all), or only
  # rotation | translation | speed (the network's translation rescaled to the true length).
  oracle_pose: false
  # Correct each temporal pose by the best yaw of a photometric grid search before the loss (mode M; off:
  # Monodepth2). mixdepth.losses.yaw_search, docs/results/synthetic.md section 3.
  yaw_search: false
  # Then refine each temporal pose by N damped Gauss-Newton steps of direct image alignment at the current depth
  # (all six degrees of freedom, a constant to the gradient; 0: off, Monodepth2). mixdepth.losses.pose_refinement,
  # docs/results/synthetic.md section 32.
  pose_refinement: 0
  # The pose network's learning rate relative to optimizer.lr.
  pose_lr_scale: 1.0
  # Train only the pose network for the first N steps (for a warm-started depth network in mode M).
  depth_frozen_steps: 0
  # Mixture only: the released code's selection rule (posterior, gate=alpha) for the first N steps, then the
  # configured one (DepthSystem.apply_rule_schedule). 0: the configured rule throughout.
  released_rule_steps: 0
  # Mixture only: L_alpha weighs 0 before step N, model.alpha_weight from N on (alpha learns once the components
  # have moved; docs/results/synthetic.md section 33). 0: from the start (the paper).
  alpha_start_step: 0
  # Mixture only: shared (the paper: alpha is a channel of the one decoder) or separate (alpha from a second
  # decoder of the same kind, sharing only the encoder; docs/results/synthetic.md section 33).
  alpha_decoder: shared
