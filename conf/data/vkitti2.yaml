# Virtual KITTI 2 (docs/datasets.md): dense ground truth, so edge accuracy/completeness and FlyingPoints apply.
# The paper only tests on it (all five scenes, clone); to train on it too, pick disjoint scenes, e.g.
# data.train_scenes=[Scene01,Scene02,Scene06,Scene18] data.test_scenes=[Scene20].
name: vkitti2
height: 192
width: 640
batch_size: 8
num_workers: 4
eval_min_depth: 1.0e-3
eval_max_depth: 80.0
# Expected scene depths [min, max] in metres: both models' output parametrisation follows it (docs/datasets.md).
depth_range: [1.0, 80.0]
dense_gt: true
root: ${paths.data_dir}/vkitti2
train_scenes: [Scene01, Scene02, Scene06, Scene18]
val_scenes: [Scene20]
test_scenes: [Scene01, Scene02, Scene06, Scene18, Scene20]
variations: [clone]
test_variations: [clone]
val_stride: 20
test_stride: 1
skip_unreadable: false

datamodule:
  _target_: mixdepth.data.datamodule.DepthDataModule
  batch_size: ${data.batch_size}
  num_workers: ${data.num_workers}
  train:
    _target_: mixdepth.data.vkitti2.VKitti2Dataset
    root: ${data.root}
    height: ${data.height}
    width: ${data.width}
    frame_ids: ${mode.source_ids}
    scenes: ${data.train_scenes}
    variations: ${data.variations}
    cameras: [0, 1]
    ground_truth: false
    augment: true
    skip_unreadable: ${data.skip_unreadable}
  val:
    _target_: mixdepth.data.vkitti2.VKitti2Dataset
    root: ${data.root}
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    scenes: ${data.val_scenes}
    variations: ${data.variations}
    stride: ${data.val_stride}
    skip_unreadable: ${data.skip_unreadable}
  test:
    _target_: mixdepth.data.vkitti2.VKitti2Dataset
    root: ${data.root}
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    scenes: ${data.test_scenes}
    variations: ${data.test_variations}
    stride: ${data.test_stride}
    skip_unreadable: ${data.skip_unreadable}
