# KITTI Eigen Benchmark test set only (652 images, improved ground truth, no crop): `mixdepth-eval
# data=kitti_benchmark ckpt_path=...`. Build the list with `mixdepth-data keb-list` (docs/datasets.md).
name: kitti_benchmark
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
gt_root: ${data.root}/data_depth_annotated
test_split: eigen_benchmark
skip_unreadable: false

datamodule:
  _target_: mixdepth.data.datamodule.DepthDataModule
  batch_size: ${data.batch_size}
  num_workers: ${data.num_workers}
  train: null
  val: null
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
