# CSV always; wandb offline unless an API key is configured (see lad_drive.training.tracking).
defaults:
  - csv
  - wandb
