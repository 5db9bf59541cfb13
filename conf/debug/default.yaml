# @package _global_
# Debugging preset: single process, anomaly detection, no loggers, fp32.
defaults:
  - override /logger: none
trainer:
  max_epochs: 1
  accelerator: cpu
  devices: 1
  precision: 32-true
  detect_anomaly: true
data:
  num_workers: 0
