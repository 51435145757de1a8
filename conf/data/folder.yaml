# Your own videos / stereo pairs: data=folder data.root=PATH (layout in docs/datasets.md). Validation and test use
# the frames that have depth/ ground truth; without any, use data=folder_nogt.
name: folder
height: 192
width: 640
batch_size: 8
num_workers: 4
eval_min_depth: 1.0e-3
eval_max_depth: 80.0
# Expected scene depths [min, max] in metres, which both models' output parametrisation follows (docs/datasets.md).
# null: depth_range in ROOT/calib.yaml, else [1, 80] (outdoor driving). Near or indoor scenes must set it.
depth_range: null
dense_gt: false
root: ${paths.data_dir}/folder
# null = every sub-folder with a left/ folder.
sequences: null
test_sequences: ${data.sequences}
crop: null
val_stride: 10
# Target cameras of the training split: auto = left and right where every sequence has right/ (Monodepth2 trains on
# both KITTI cameras; in mode S the right targets supervise the left border that has no match), or [left].
train_sides: auto
skip_unreadable: false

datamodule:
  _target_: mixdepth.data.datamodule.DepthDataModule
  batch_size: ${data.batch_size}
  num_workers: ${data.num_workers}
  train:
    _target_: mixdepth.data.folder.FolderDataset
    root: ${data.root}
    height: ${data.height}
    width: ${data.width}
    frame_ids: ${mode.source_ids}
    sequences: ${data.sequences}
    crop: ${data.crop}
    augment: true
    skip_unreadable: ${data.skip_unreadable}
    sides: ${data.train_sides}
  val:
    _target_: mixdepth.data.folder.FolderDataset
    root: ${data.root}
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    sequences: ${data.test_sequences}
    ground_truth: auto
    crop: ${data.crop}
    stride: ${data.val_stride}
    skip_unreadable: ${data.skip_unreadable}
  test:
    _target_: mixdepth.data.folder.FolderDataset
    root: ${data.root}
    height: ${data.height}
    width: ${data.width}
    frame_ids: []
    sequences: ${data.test_sequences}
    ground_truth: filter
    crop: ${data.crop}
    skip_unreadable: ${data.skip_unreadable}
