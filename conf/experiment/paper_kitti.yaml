# @package _global_
# The paper's training recipe (Section "Implementation Details") on KITTI Eigen-Zhou: ConvNeXt-Base pretrained on
# ImageNet, 640x192, batch 8, 30 epochs, Adam 1e-4 -> 1e-5 after 15 epochs, flips + colour jitter, one GPU.
# The pose network's ResNet18 is pretrained too in Monodepth2: add mode.pose_net.pretrained=true for M / MS.
# Choose decoder / mode / model / variance on the command line (see experiments/README.md).
defaults:
  - override /data: kitti
  - override /encoder: convnext_base
  - override /trainer: gpu

encoder:
  pretrained: true

data:
  height: 192
  width: 640
  batch_size: 8
  num_workers: 8

trainer:
  max_epochs: 30

optimizer:
  lr: 1.0e-4

scheduler:
  step_size: 15
  gamma: 0.1
