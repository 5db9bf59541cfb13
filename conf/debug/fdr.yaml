# @package _global_
# One batch of train/val, no loggers: does the whole thing wire up?
defaults:
  - override /logger: none
trainer:
  fast_dev_run: true
  enable_progress_bar: false
