# Entry point of `lad-train` (Hydra). Groups are composed in this order, then the experiment delta,
# then local overrides and debug presets (lightning-hydra-template order).
defaults:
  - paths: default
  - data: embedded
  - model: tiny
  - trainer: cpu
  - logger: default
  - callbacks: default
  - hydra: default
  - _self_
  - experiment: null
  - optional local: default
  - debug: null

# Name of the run; the run directory is keyed on it (never on a timestamp) so DDP ranks and requeued
# SLURM jobs share one folder. Override with LAD_RUN_NAME or `run_name=...`.
experiment_name: default
run_name: ${oc.env:LAD_RUN_NAME,${experiment_name}}
seed: 42

# Which stages `lad-train` runs, in order. `make train` runs the whole embedded pipeline.
pipeline:
  stages: [train]

train: true
evaluate: true
ckpt_path: null   # resume from this checkpoint (e.g. ${paths.run_dir}/checkpoints/last.ckpt)
