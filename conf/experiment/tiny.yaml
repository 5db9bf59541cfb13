# @package _global_
# The embedded default: what `make train` runs on a CPU. Data from the embedded world (`data.source=testgen` uses the
# data tools' generator instead), a perception-pretrained small encoder that is then frozen (its tokens cached once),
# the two-stage curriculum (8 + 16 epochs), two DAgger rounds (on-policy drives, the expert taking over where the car
# deviates, stages 1-2 retrained on the aggregate), open-loop and intent evaluation, the closed-loop tiny suite (every
# route) and the expert on the same routes. The recipe and the measurements behind it: docs/results.md, "Why the action head
# collapsed"; deviations from the paper: docs/model.md, "How p̂ is trained".
defaults:
  - override /data: embedded
  - override /model: tiny
  - override /trainer: cpu
experiment_name: tiny
# Two threads (OMP_NUM_THREADS wins when set): the numbers in docs/results.md then repeat on any machine with two or
# more cores of the same instruction set, not only on a two-core one (the small GEMMs gain nothing from more).
cpu_threads: ${oc.decode:${oc.env:OMP_NUM_THREADS,2}}
pipeline:
  stages: [data, pretrain_encoder, cache_features, stage1, stage2, on_policy, openloop, intent, closed_loop, expert,
           summary]
  closed_loop_max_routes: null   # every route of the tiny suite
  closed_loop_workers: 2         # one route per core
  feature_cache_dir: ${paths.data_dir}/embedded/features   # shared by every run on this data and encoder
data:
  generate:
    num_routes: 80            # 40 routes left ~15 validation clips: too few to tell 0.8 from 0.9 accuracy
  batch_size: 4
  max_frames: 16            # paper: 40, which trains a better open loop here and drives worse (docs/results.md §28)
  features:
    lidar_max_points: 2048
    augment:
      yaw:
        probability: 0.5    # half the training windows seen from the car turned by ±4° / ±8°: what the heading head
                            # learns from (docs/results.md §10)
model:
  llm:
    frozen: false           # a random-initialised LLM has no language to keep; frozen it cannot pass the direction on
  heading_head:
    enabled: true           # the trajectory turned by δ̂ read from the vision tokens: the first change decided on the
                            # validation routes of three seeds (+11.3 DS [+1.5, +21.6], docs/results.md §10)
  drivable_head:
    enabled: true           # modes that leave the road (by the drivable area read from the vision tokens) lose their
                            # score; the planner is unchanged: +3.1 DS [+1.0, +5.8] on the validation routes of four
                            # seeds (docs/results.md §13)
  diffusion:
    intent_film: true       # z_si scales/shifts every mode (single-key attention only adds one vector to all modes)
  loss:
    belief_teacher_forcing: 0.5   # half the training frames condition the decoder on the label: it learns what p̂ means
trainer:
  max_epochs: 24            # 3 + 3 epochs stopped with the action CE still falling (train CE 0.6-0.8)
  log_every_n_steps: 2
  check_val_every_n_epoch: 8  # validate at the end of each third (a full validation pass costs ~10 s here)
training:
  curriculum:
    stages:                 # the paper's split (one third spatial grounding), on a longer schedule, but with the action
                            # CE from the first epoch (paper: λ_action = 0 in stage 1): 16 epochs of CE left the
                            # direction unlearnt on some seeds (seed 7: every RIGHT read as LEFT), 24 learn it
                            # (docs/results.md §6)
      - {name: spatial_grounding, start_epoch: 0, lambda_action: 1.0}
      - {name: semantic_alignment, start_epoch: 8, lambda_action: 1.0}
optim:
  lr: 1.0e-3                # a small model learns in minutes with a larger peak LR than the paper's 2e-5
  init_lr: 1.0e-5
  min_lr: 1.0e-5
  warmup_fraction: 0.1
agent:                      # the closed-loop stage's agent (the DAgger rounds drive with conf/agent/default.yaml)
  inference:
    target_margin_m: 2.0    # drive the most confident of the modes heading for the route's target point, not the
                            # most confident of all: +20.5 DS [+15.7, +25.3] on the validation routes of two seeds
                            # (docs/results.md §35; the paper's argmax: null)
  safety_brake:
    enabled: true           # a full brake when taller-than-kerb LiDAR returns stand in the chosen path within the
                            # braking distance: +5.3 DS [+2.3, +8.7] on top of the selection, validation routes of two
                            # seeds (docs/results.md §37; conf/agent/default.yaml keeps it off)
  kerb_avoidance:
    enabled: true           # where kerb-high returns stand in the chosen mode's path, drive the most confident allowed
                            # mode whose path is clear: ΔDS on the validation routes of three seeds, docs/results.md §40
on_policy:
  rounds: 2                 # two DAgger rounds, the expert taking over where the car deviates: +5.2 DS [+2.5, +7.8]
                            # over 4 training seeds x 96 validation routes, +6.6 on the fresh ones (docs/results.md §19)
pretrain:
  epochs: 3
  heading_target: true      # the encoder also learns the rotation, so the head can read it on every seed (§10)
  output: ${paths.data_dir}/embedded/encoder/encoder.pt   # shared by every run on this data (table rows too)
