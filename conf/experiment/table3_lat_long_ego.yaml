# @package _global_
# Table 3 row 7 — adds a longitudinal action head whose p̂ also conditions the decoder.
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table3_lat_long_ego
model:
  kind: diffusion
  action_decoder:
    longitudinal: true
  diffusion:
    state_intent: {use_ego: true, use_lateral: true, use_longitudinal: true}
