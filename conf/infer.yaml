# Inference on one's own images (mixdepth-infer ckpt_path=... input=FILE_OR_DIR output=DIR).
# Writes per image NAME: NAME_depth.png (uint16, depth*256), NAME_depth.npy (float32 metres), NAME_depth_color.png,
# and for mixture models NAME_alpha.png, NAME_uncertainty.png/.npy; NAME.ply with ply=true. See docs/evaluation.md.
defaults:
  - _self_
  - paths: default
  - hydra: default

task_name: infer
ckpt_path: ???
# An image file or a folder of images (required).
input: null
# The output folder: not the input folder nor inside it.
output: ${paths.output_dir}
# Replace outputs that exist already (otherwise refused, naming them).
overwrite: false
# Also look into sub-folders of a folder input (outputs are named with the sub-folder path joined by "_").
recursive: false
# Ignore files whose extension is not an image one instead of reporting them as failures.
skip_non_images: false
# Network input size; null = the checkpoint's training size (data.height / data.width).
input_height: null
input_width: null
device: auto
# Inference options of the checkpoint's method instead of the trained ones, e.g. inference={alpha_guide_radius:8,
# alpha_guide_eps:1.0e-4} or +inference.alpha_threshold=0.6 for a mixture, inference={disp_guide_radius:1} for a
# baseline; choose them on the validation split (experiments/selection_threshold.py, experiments/guided_selection.py).
inference: null
progress: true
# Coloured point cloud per image.
ply: false
ply_binary: true
ply_max_depth: null
# Intrinsics in pixels of the input image. All null: the checkpoint's data.normalized_intrinsics if it has them,
# else KITTI-like fx = 0.581 W, fy = 1.924 H, principal point near the centre. One focal length given: square pixels;
# cx/cy null: image centre.
fx: null
fy: null
cx: null
cy: null
