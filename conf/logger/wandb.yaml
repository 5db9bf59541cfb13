wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: lad-drive
  name: ${run_name}
  save_dir: ${paths.run_dir}
  # "offline" unless WANDB_MODE says otherwise or WANDB_API_KEY is set (resolved at start-up).
  offline: ${lad_wandb_offline:}
  log_model: false
  group: ${experiment_name}
