# Entry point of `lad-train` (Hydra). Groups are composed in this order, then the experiment delta,
# then local overrides and debug presets (lightning-hydra-template order).
defaults:
  - train_schema     # lad_drive/schemas/__init__.py TrainConfig: this file's own sections typed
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
# torch CPU threads of the run (null: torch's default, one per core). Float sums depend on the thread count, so a
# run's numbers repeat only at the same count (docs/results.md §8); experiment=tiny pins it.
cpu_threads: null
# oneDNN's cache of compiled CPU kernels (ONEDNN_PRIMITIVE_CACHE_CAPACITY, oneDNN's default 1024; the environment
# variable wins when set). bf16 autocast runs its GEMMs through oneDNN, which compiles a kernel per shape, and a
# training run meets thousands (windows of every length): with the default the cache thrashes and a `tiny` step
# costs ~25 % more. The same kernels run either way, so the numbers are identical (docs/results.md §21). null:
# oneDNN's default.
onednn_primitive_cache: 65536

# Which stages `lad-train` runs, in order (registry: lad_drive/pipeline.py STAGES). `make data` runs [data].
pipeline:
  stages: [train]
  # Skip a stage whose output carries the content fingerprint of its config and inputs (docs/training.md).
  skip_up_to_date: true
  # Closed-loop suite run by the `closed_loop` stage (lad_drive.eval.closed_loop.run_suite).
  closed_loop_suite: tiny
  closed_loop_max_routes: null
  closed_loop_workers: 1          # routes driven in parallel processes (lad-eval closed-loop --workers)
  openloop_max_batches: null      # null: every validation clip
  junction_radius_m: 20.0         # the `intent` stage's counterfactual spread is taken within this distance of a junction
  feature_cache_dir: ${paths.run_dir}/features   # the `cache_features` stage writes the frozen encoder's tokens here

# Training behaviour (lad_drive/training/system.py); model sizes live in conf/model/.
training:
  freeze: []                      # extra dotted parameter prefixes to freeze (the model config freezes encoder/LLM)
  unfreeze: []                    # dotted prefixes forced trainable
  gradient_checkpointing: false   # activation checkpointing inside the LLM
  lambda_action: 1.0              # λ_action when no curriculum callback runs
  eval_seed: 0                    # seed of the diffusion noise in validation / open-loop evaluation
  calibration_bins: 10            # reliability-diagram bins for the ECE of p̂
  checkpoint:
    # Frozen parts in Lightning checkpoints (lad_drive/models/frozen_weights.py). auto: leave out frozen parts
    # loaded from a file (model.llm.path, model.vision_encoder.checkpoint) and rebuild them from it on load (sha256
    # verified); keep randomly initialised ones. keep: store everything. drop: as auto, but refuse frozen random parts.
    frozen_weights: auto
  # Paper: 6 epochs split equally; stage 1 spatial grounding (λ_action 0), stage 2 semantic alignment (λ_action 1).
  curriculum:
    stages:
      - {name: spatial_grounding, start_epoch: 0, lambda_action: 0.0}
      - {name: semantic_alignment, start_epoch: 3, lambda_action: 1.0}
  figures:
    every_n_epochs: 1             # validation figures (Fig.-4 panels, confusion, reliability)
    num_panels: 2

# Perception pretraining of the vision encoder (lad_drive/training/pretrain_encoder.py, `pretrain_encoder` stage).
pretrain:
  output: ${paths.run_dir}/encoder/encoder.pt   # loaded by later stages as model.vision_encoder.checkpoint
  epochs: 2
  batch_size: 4
  train_batches_per_epoch: null   # null: one pass over the train clips
  frames_per_clip: 4              # evenly spaced frames per clip per step (bounds the encoder cost)
  decoded_passes: 0               # 0: decode the shards every epoch; N: decode N training passes once and replay
                                  # them for `epochs` epochs (decoding dominates a CPU epoch: lad_drive/data/replay.py;
                                  # 2 x 20 under the tiny recipe drove worse, docs/results.md §27)
  occupancy_pos_weight: 4.0       # occupied cells are rare (~1 % of the 8 x 8 grid); 4 and 10 (measured) leave the val IoU at 0
  bev: {range_lo: [-8.0, -16.0], range_hi: [24.0, 16.0], cells: 8}   # ego frame x forward, y left (m)
  head: {num_heads: 4, ffn_dim: 128, init_std: 0.02}
  junction_bins_m: [0.5, 10.0, 20.0, 30.0]   # junction-distance classes: inside, < 10, < 20, < 30 m, farther / none
  heading_target: false           # true: also regress the yaw augmentation's angle (how far the clip's car is turned
                                  # from the expert's heading; needs data.features.augment.yaw), so the frozen tokens
                                  # carry it for model.heading_head (docs/results.md §10)
  heading_scale_deg: 8.0          # the heading target is δ / scale
  loss_weights: {occupancy: 1.0, waypoints: 0.5, light: 0.1, junction: 0.5, heading: 1.0}
  optim: {lr: 1.0e-3, init_lr: 1.0e-5, min_lr: 1.0e-5, weight_decay: 0.05, betas: [0.9, 0.999], eps: 1.0e-8,
          warmup_steps: 0, warmup_fraction: 0.1, fused: false}

# DAgger rounds (the `on_policy` stage, lad_drive/eval/on_policy.py; docs/results.md §19): the trained agent drives the
# training-split routes, the expert takes over for expert_s wherever the car is trigger_m off its route or trigger_deg
# off its heading (its ticks alone carry labels), and stages 1-2 retrain from scratch on the aggregate.
on_policy:
  rounds: 0                       # 0: the stage does nothing
  dir: ${paths.run_dir}/on_policy # round r: <dir>/round<r>/{routes, data, run} (the drives depend on this run's model)
  trigger_m: 0.8
  trigger_deg: 20.0
  expert_s: [3.0, 5.0]            # each takeover lasts uniform(expert_s) seconds, seeded per route
  start_after_s: 1.0              # the expert drives each route's first second
  search_window_m: 25.0           # how far along the route the car's projection is searched
  index_offset: 1000              # round r's route folders are numbered from r x this (never meeting the base's)
  workers: ${pipeline.closed_loop_workers}   # routes driven in parallel (same drives for any number)

# AdamW + per-step linear warmup then cosine (paper: 5e-7 -> 2e-5 -> 1e-6, weight decay 0.1).
optim:
  lr: 2.0e-5
  init_lr: 5.0e-7
  min_lr: 1.0e-6
  weight_decay: 0.1
  betas: [0.9, 0.999]
  eps: 1.0e-8
  warmup_steps: 0                 # > 0: fixed warmup length; 0: warmup_fraction of all steps
  warmup_fraction: 0.05
  fused: false                    # true: torch's one-kernel AdamW (faster on CPU; same update, other rounding)

ckpt_path: null   # resume from this checkpoint (e.g. ${paths.run_dir}/checkpoints/last.ckpt)
