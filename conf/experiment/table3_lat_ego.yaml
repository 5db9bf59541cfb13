# @package _global_
# Table 3 row 6 — LAD-Drive: diffusion conditioned on ego status and lateral p̂ (the paper's best row).
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table3_lat_ego
model:
  kind: diffusion
  diffusion:
    state_intent: {use_ego: true, use_lateral: true, use_longitudinal: false}
