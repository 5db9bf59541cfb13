# @package _global_
# Table 3 row 1 — Baseline: LMDrive's regression heads, LMDrive's recipe (lr 1e-4 -> 1e-5, wd 0.06, no
# curriculum) and LMDrive's controller gains (no fine-tuning / controller optimisation).
# Built on the embedded default (experiment tiny); at paper scale set the same keys on experiment=paper
# (docs/training.md lists them per row).
defaults:
  - tiny
experiment_name: table3_baseline
model:
  kind: regression
training:
  curriculum:
    stages:
      - {name: regression, start_epoch: 0, lambda_action: 0.0}
optim:
  lr: 1.0e-4
  init_lr: 1.0e-6
  min_lr: 1.0e-5
  weight_decay: 0.06
agent:
  controller:
    turn_pid: {k_p: 1.25, k_i: 0.75, k_d: 0.3, window: 40}
