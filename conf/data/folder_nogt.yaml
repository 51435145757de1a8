# Your own videos / stereo pairs without any depth/ ground truth: data=folder_nogt data.root=PATH (one override).
# No validation or test split; the training task then keeps last.ckpt only (no best.ckpt, nothing to monitor) and
# writes no metrics.json.
defaults:
  - folder
  - _self_

name: folder_nogt
ground_truth: false
datamodule:
  val: null
  test: null
