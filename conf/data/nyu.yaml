# NYU-Depth v2 (docs/datasets.md; needs h5py: pip install 'mixdepth[nyu]'). Training (mode M only, no stereo)
# uses the per-frame h5 layout ${data.root}/${data.frames_dir}/train/<scene>/*.h5; validation and test use the
# labeled .mat with the official split (654 test images), ground truth inside the Eigen crop.
name: nyu
height: 288
width: 384
batch_size: 8
num_workers: 4
eval_min_depth: 1.0e-3
eval_max_depth: 10.0
# Expected scene depths [min, max] in metres: both models' output parametrisation follows it (docs/datasets.md).
depth_range: [0.5, 10.0]
dense_gt: true
root: ${paths.data_dir}/nyu
labeled_file: ${data.root}/nyu_depth_v2_labeled.mat
splits_file: ${data.root}/splits.mat
frames_dir: nyudepthv2
eval_mask: eigen
val_stride: 10
skip_unreadable: false

datamodule:
  _target_: mixdepth.data.datamodule.DepthDataModule
  batch_size: ${data.batch_size}
  num_workers: ${data.num_workers}
  train:
    _target_: mixdepth.data.nyu.NyuFramesDataset
    root: ${data.root}/${data.frames_dir}
    split: train
    height: ${data.height}
    width: ${data.width}
    frame_ids: ${mode.source_ids}
    ground_truth: false
    augment: true
    skip_unreadable: ${data.skip_unreadable}
  val:
    _target_: mixdepth.data.nyu.NyuLabeledDataset
    mat_path: ${data.labeled_file}
    splits_path: ${data.splits_file}
    split: test
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    eval_mask: ${data.eval_mask}
    stride: ${data.val_stride}
    skip_unreadable: ${data.skip_unreadable}
  test:
    _target_: mixdepth.data.nyu.NyuLabeledDataset
    mat_path: ${data.labeled_file}
    splits_path: ${data.splits_file}
    split: test
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    eval_mask: ${data.eval_mask}
    skip_unreadable: ${data.skip_unreadable}
