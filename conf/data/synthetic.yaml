# Built-in procedurally rendered street scenes with exact ground truth (nothing to download).
height: 192
width: 640
batch_size: 8
num_workers: 2
eval_min_depth: 1.0e-3
eval_max_depth: 80.0
# Expected scene depths [min, max] in metres: both models' output parametrisation follows it (docs/datasets.md).
depth_range: [3.0, 75.0]
# Exact dense ground truth: edge accuracy/completeness and FlyingPoints are computed.
dense_gt: true
train_samples: 2000
val_samples: 32
test_samples: 64
supersample: 2
# Street geometry ranges that differ from the KITTI-like street (mixdepth.data.synthetic_layout.SceneLayout fields:
# facade_x, background_z, object_z, object_texture_scale, object_texture_falloff), e.g. data.layout={object_z:[10,40]}; null = the street.
layout: null

datamodule:
  _target_: mixdepth.data.datamodule.DepthDataModule
  batch_size: ${data.batch_size}
  num_workers: ${data.num_workers}
  train:
    _target_: mixdepth.data.synthetic.SyntheticDataset
    split: train
    num_samples: ${data.train_samples}
    height: ${data.height}
    width: ${data.width}
    frame_ids: ${mode.source_ids}
    seed: ${seed}
    augment: true
    supersample: ${data.supersample}
    layout: ${data.layout}
  val:
    _target_: mixdepth.data.synthetic.SyntheticDataset
    split: val
    num_samples: ${data.val_samples}
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    seed: ${seed}
    supersample: ${data.supersample}
    layout: ${data.layout}
  test:
    _target_: mixdepth.data.synthetic.SyntheticDataset
    split: test
    num_samples: ${data.test_samples}
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    seed: ${seed}
    supersample: ${data.supersample}
    layout: ${data.layout}
