# @package _global_
# Paper scale (LangAuto): LLaVA-v1.5-7B + LMDrive encoder, d = 512, 8 GPUs x batch 2 = global batch 16, 6 epochs
# split equally into the two curriculum stages, AdamW wd 0.1, 5e-7 -> 2e-5 -> 1e-6 (paper §IV).
# Needs LAD_DATASET_ROOT, LAD_LLM_PATH and LAD_VISION_ENCODER_CKPT (see README "Paper-scale path").
defaults:
  - override /data: lmdrive
  - override /model: paper
  - override /trainer: ddp
experiment_name: paper
pipeline:
  stages: [data, train, openloop, summary]
trainer:
  max_epochs: 6
training:
  gradient_checkpointing: false
  curriculum:
    stages:
      - {name: spatial_grounding, start_epoch: 0, lambda_action: 0.0}
      - {name: semantic_alignment, start_epoch: 3, lambda_action: 1.0}
optim:
  lr: 2.0e-5
  init_lr: 5.0e-7
  min_lr: 1.0e-6
  weight_decay: 0.1
  warmup_steps: 2000        # upstream: 2000 warmup steps in epoch 0
