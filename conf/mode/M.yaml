# Monocular video: previous and next frames, pose network, per-image median scaling at evaluation.
name: M
source_ids: ["-1", "1"]
median_scaling: true
pose_net:
  _target_: mixdepth.networks.PoseNet
  encoder_name: resnet18
  pretrained: false
  weights_path: null
  # Raw output -> radians / metres (Monodepth2: 0.01 both). The translation sets the monocular depth scale.
  rotation_scale: 0.01
  translation_scale: 0.01
