# @package _global_
# Table 3 row 4 — Diffusion + lateral action p̂ as conditioning, no ego status.
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table3_lat
model:
  kind: diffusion
  diffusion:
    state_intent: {use_ego: false, use_lateral: true, use_longitudinal: false}
