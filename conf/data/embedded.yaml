# The embedded default dataset: routes collected in the highway-env world, packed into clip shards.
defaults:
  - schema                            # lad_drive/schemas/data.py DataConfig: every key typed
  # `data.pack` IS the pack config the pipeline packs with (conf/pack/default.yaml, then the embedded delta, with
  # conf/labeling/default.yaml under `labeling`): `lad-data pack --config embedded` composes the same files the
  # same way, so `lad-train data.pack.cameras.front_crop=96` and a hand-run pack agree.
  - /pack@pack: [default, embedded]
  - /labeling@pack.labeling: default
  - /anchors@anchors: default           # conf/anchors/default.yaml, as `lad-data anchors` reads it
  - _self_

name: embedded
# Where the routes come from: `synth` = the embedded world (`lad-data synth`), `testgen` = the data tools' generator
# of routes with known trajectories (no simulator needed).
source: synth
source_dir: ${paths.data_dir}/embedded/routes        # LMDrive-layout route folders
shards_dir: ${paths.data_dir}/embedded/shards        # webdataset shards + manifest.json written by `lad-data pack`
anchors_dir: ${paths.data_dir}/embedded/anchors      # anchors.npy + anchor_stats.json written by `lad-data anchors`
# The shards the pack config asks for (a brace pattern of its fixed counts, or every shard of the split when null).
train_urls: ${lad_shard_urls:${.shards_dir},train,${.pack.shards.num_shards.train}}
val_urls: ${lad_shard_urls:${.shards_dir},val,${.pack.shards.num_shards.val}}
features_dir: null          # feature-cache shards (`lad-data cache-features`); when set, training skips the encoder
batch_size: 4
num_workers: 0
shuffle_buffer: 50          # encoded clips held for shuffling (before decode)
train_batches_per_epoch: null   # null: one pass over the manifest's train clips per epoch
max_frames: 40

# How the pipeline's `data` stage builds the dataset.
generate:
  num_routes: 24
  seed: ${seed}
  workers: 2               # `lad-data synth --workers`
  synth_suite: null         # null: the `synth` default suite (conf/sim)
  synth_set: {}             # extra conf/sim overrides for `lad-data synth --set KEY=VALUE`, e.g.
                            # {sensors: {lidar: {channels: 32}}} (on the command line:
                            # +data.generate.synth_set.sensors.lidar.channels=32)
  testgen_image_size: [200, 150]
  testgen_lidar_points: 1500
pack:                       # over conf/pack/{default,embedded}.yaml: 64 px crops, 4 train + 2 val shards
  seed: ${seed}
pack_workers: 2             # one shard per core: the same shards, and a round's 176 routes pack in 12 s instead of 21 s
anchors:
  k: 20
  seed: ${seed}

# Model inputs (lad_drive.data.features.ClipFeatureBuilder, shared with the closed-loop agent).
features:
  cameras: [front, left, right, rear, center]
  image_sizes: null         # null: the pack-time sizes; {view: [H, W]} resizes in the workers
  use_lidar: true
  lidar_max_points: 4096    # points per frame after shuffling (paper: 40000)
  max_instruction_tokens: 64
  max_frames: ${..max_frames}
  train_window: random_end  # which frames make a sample: random_end (a window ending anywhere) | head (first frames)
  eval_window: chunks       # chunks (every frame once, windows ending at the clip's end) | head
  seed: ${seed}
  augment:
    enabled: false          # LMDrive configured RandomResize [0.95, 1.05] but never applied it
    scale_jitter: [0.95, 1.05]
    yaw:                      # the car's heading turned by an offset: the road seen at an angle and the expert's path
                              # back to it (lad_drive/data/yaw_rotation.py; exact for cameras and LiDAR)
      probability: 0.0        # share of training windows rotated (> 0 caches the rotated tokens of every offset)
      offsets_deg: [-8.0, -4.0, 4.0, 8.0]   # + = turned left
      camera_fov_deg: 100.0   # horizontal FOV of the raw cameras (conf/sim/sensors.yaml, LMDrive: 100)
