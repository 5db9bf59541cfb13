# @package _global_
# Table 4 — latent dimension d = 1024 of the diffusion decoder (LLM state -> 2-layer MLP bottleneck -> d).
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table4_d1024
model:
  kind: diffusion
  diffusion:
    bottleneck: mlp
    d_model: 1024
