# @package _global_
# Table 3 row 5 — Diffusion + ego status as conditioning, no lateral action.
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table3_ego
model:
  kind: diffusion
  diffusion:
    state_intent: {use_ego: true, use_lateral: false, use_longitudinal: false}
