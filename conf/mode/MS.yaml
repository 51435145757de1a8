# Monocular video and stereo together; metric through the stereo baseline.
name: MS
source_ids: ["-1", "1", "s"]
median_scaling: false
pose_net:
  _target_: mixdepth.networks.PoseNet
  encoder_name: resnet18
  pretrained: false
  weights_path: null
  # stacked: Monodepth2's encoder on the 6-channel pair; correlation: a cost-volume encoder that learns the yaw from
  # scratch (mixdepth.networks.correlation; docs/results/synthetic.md, mode M). Pretrained weights need stacked.
  architecture: stacked
  # free: six independent outputs (Monodepth2); vehicle: the lateral translation follows the yaw (a car's arc).
  motion_model: free
  # Raw output -> radians / metres (Monodepth2: 0.01 both). The translation sets the monocular depth scale:
  # null = 5 % of the depth training starts from (mixdepth.networks.pose.relative_translation_scale), and a rotation
  # unit of 0.05 rad moves a point at that depth as far as a translation unit (docs/results/synthetic.md, mode M).
  rotation_scale: 0.05
  translation_scale: null
