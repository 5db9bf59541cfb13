# @package _global_
# Perception pretraining of the small vision encoder (LMDrive's first stage) on the embedded data: BEV occupancy
# of the agents from the clip's actor boxes, expert waypoints and traffic-light state. Writes
# ${pretrain.output}; instruction finetuning then loads it as model.vision_encoder.checkpoint and freezes it.
defaults:
  - override /data: embedded
  - override /model: tiny
  - override /trainer: cpu
experiment_name: pretrain_encoder
pipeline:
  stages: [data, pretrain_encoder, summary]
data:
  max_frames: 12
pretrain:
  epochs: 4
