# KITTI raw: Eigen-Zhou training/validation, Eigen Benchmark test (docs/datasets.md). The split lists are not
# bundled: put Monodepth2's splits/eigen_zhou/{train,val}_files.txt under ${data.split_dir}/eigen_zhou/ and build
# ${data.split_dir}/eigen_benchmark/test_files.txt with `mixdepth-data keb-list`.
name: kitti
height: 192
width: 640
batch_size: 8
num_workers: 4
eval_min_depth: 1.0e-3
eval_max_depth: 100.0
# Expected scene depths [min, max] in metres: both models' output parametrisation follows it (docs/datasets.md).
depth_range: [1.0, 80.0]
dense_gt: false
root: ${paths.data_dir}/kitti
split_dir: ${data.root}/splits
# Improved ground truth (KITTI's data_depth_annotated, with its train/ and val/ folders).
gt_root: ${data.root}/data_depth_annotated
train_split: eigen_zhou
val_split: eigen_zhou
test_split: eigen_benchmark
val_stride: 1
skip_unreadable: false

datamodule:
  _target_: mixdepth.data.datamodule.DepthDataModule
  batch_size: ${data.batch_size}
  num_workers: ${data.num_workers}
  train:
    _target_: mixdepth.data.kitti.KittiDataset
    root: ${data.root}
    split_file: ${data.split_dir}/${data.train_split}/train_files.txt
    height: ${data.height}
    width: ${data.width}
    frame_ids: ${mode.source_ids}
    augment: true
    skip_unreadable: ${data.skip_unreadable}
  val:
    # The validation frames that have improved ground truth (the others are left out with a warning).
    _target_: mixdepth.data.kitti.KittiDataset
    root: ${data.root}
    split_file: ${data.split_dir}/${data.val_split}/val_files.txt
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    ground_truth: filter
    gt_root: ${data.gt_root}
    stride: ${data.val_stride}
    skip_unreadable: ${data.skip_unreadable}
  test:
    _target_: mixdepth.data.kitti.KittiDataset
    root: ${data.root}
    split_file: ${data.split_dir}/${data.test_split}/test_files.txt
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    ground_truth: required
    gt_root: ${data.gt_root}
    skip_unreadable: ${data.skip_unreadable}
