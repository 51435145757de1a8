# Monocular video and stereo together; metric through the stereo baseline.
name: MS
source_ids: ["-1", "1", "s"]
median_scaling: false
pose_net:
  _target_: mixdepth.networks.PoseNet
  encoder_name: resnet18
  pretrained: false
  weights_path: null
  # Raw output -> radians / metres (Monodepth2: 0.01 both). The translation sets the monocular depth scale.
  rotation_scale: 0.01
  translation_scale: 0.01
