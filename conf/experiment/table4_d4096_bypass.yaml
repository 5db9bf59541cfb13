# @package _global_
# Table 4 — bottleneck bypassed: the raw LLM hidden state (4096-d at paper size) feeds the decoder.
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table4_d4096_bypass
model:
  kind: diffusion
  diffusion:
    bottleneck: bypass
