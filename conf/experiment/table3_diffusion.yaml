# @package _global_
# Table 3 row 3 — Diffusion decoder without lateral-action or ego conditioning (z_si unused).
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table3_diffusion
model:
  kind: diffusion
  diffusion:
    state_intent: {use_ego: false, use_lateral: false, use_longitudinal: false}
