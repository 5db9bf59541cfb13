# Every callback is a named entry instantiated generically (lightning-hydra-template style).
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.run_dir}/checkpoints
  filename: "epoch{epoch:02d}"
  auto_insert_metric_name: false
  save_last: true
  save_top_k: -1
  every_n_epochs: 1
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step
# Two-stage curriculum (λ_action per epoch), a pure function of the epoch: resume lands in the right stage.
curriculum:
  _target_: lad_drive.training.curriculum.CurriculumCallback
  stages: ${training.curriculum.stages}
# Fig.-4-style panels, confusion matrix and reliability diagram after validation (PNG + wandb/TensorBoard).
validation_figures:
  _target_: lad_drive.training.tracking.ValidationFiguresCallback
  every_n_epochs: ${training.figures.every_n_epochs}
  num_panels: ${training.figures.num_panels}
  plots_dir: ${paths.run_dir}/plots
