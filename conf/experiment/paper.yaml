# @package _global_
# Paper scale (LangAuto): LLaVA-v1.5-7B + LMDrive encoder, d = 512, 8 GPUs, global batch 16.
# Needs LAD_DATASET_ROOT, LAD_LLM_PATH and LAD_VISION_ENCODER_CKPT (see README "Paper-scale path").
defaults:
  - override /data: lmdrive
  - override /model: paper
  - override /trainer: ddp
experiment_name: paper
trainer:
  max_epochs: 6
