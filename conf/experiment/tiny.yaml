# @package _global_
# The embedded default: what `make train` runs on a CPU.
defaults:
  - override /data: embedded
  - override /model: tiny
  - override /trainer: cpu
experiment_name: tiny
