# @package _global_
# Table 3 row 2 — Baseline + FT & Opt.: the regression heads trained with the LAD-Drive recipe and
# the re-tuned controller (turn PID 1.2 / 0.8 / 0.35, the agent default).
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table3_baseline_ft
model:
  kind: regression
training:
  curriculum:
    stages:
      - {name: regression, start_epoch: 0, lambda_action: 0.0}
