# @package _global_
# The embedded default: what `make train` runs on a CPU (<= 10 minutes on 2 cores). Data from the embedded world
# (`data.source=testgen` uses the data tools' generator instead), a perception-pretrained small encoder that is then
# frozen, the two-stage curriculum (3 + 3 epochs), open-loop evaluation and a closed-loop tiny suite.
defaults:
  - override /data: embedded
  - override /model: tiny
  - override /trainer: cpu
experiment_name: tiny
pipeline:
  stages: [data, pretrain_encoder, cache_features, stage1, stage2, openloop, intent, closed_loop, expert, summary]
  closed_loop_max_routes: null   # every route of the tiny suite
  closed_loop_workers: 2         # one route per core
  feature_cache_dir: ${paths.data_dir}/embedded/features   # shared by every run on this data and encoder
data:
  generate:
    num_routes: 40
  batch_size: 4
  max_frames: 16            # frugal clips on a CPU (paper: 40)
  features:
    lidar_max_points: 2048
trainer:
  max_epochs: 6
  log_every_n_steps: 2
training:
  curriculum:
    stages:
      - {name: spatial_grounding, start_epoch: 0, lambda_action: 0.0}
      - {name: semantic_alignment, start_epoch: 3, lambda_action: 1.0}
optim:
  lr: 1.0e-3                # a small model learns in minutes with a larger peak LR than the paper's 2e-5
  init_lr: 1.0e-5
  min_lr: 1.0e-5
  warmup_fraction: 0.1
pretrain:
  epochs: 3
  output: ${paths.data_dir}/embedded/encoder/encoder.pt   # shared by every run on this data (table rows too)
