# Event files under <run dir>/tensorboard/ (tensorboard --logdir logs/).
tensorboard:
  _target_: lightning.pytorch.loggers.TensorBoardLogger
  save_dir: ${paths.output_dir}
  name: tensorboard
  version: ""
  default_hp_metric: false
