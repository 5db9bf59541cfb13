# The LMDrive / GraphPilot dataset packed with `lad-data pack $LAD_DATASET_ROOT ${paths.data_dir}/lmdrive/shards`.
defaults:
  - schema                            # lad_drive/schemas/data.py DataConfig: every key typed
  - /pack@pack: [default]             # `data.pack` is the pack config (paper sizes), labeling under `labeling`
  - /labeling@pack.labeling: default
  - /anchors@anchors: default           # conf/anchors/default.yaml, as `lad-data anchors` reads it
  - _self_

name: lmdrive
source: lmdrive
source_dir: ${paths.dataset_root}
shards_dir: ${paths.data_dir}/lmdrive/shards
anchors_dir: ${paths.data_dir}/lmdrive/anchors
train_urls: ${lad_shard_urls:${.shards_dir},train,${.pack.shards.num_shards.train}}  # null counts: every shard
val_urls: ${lad_shard_urls:${.shards_dir},val,${.pack.shards.num_shards.val}}
features_dir: null
batch_size: 2          # per GPU; 8 GPUs -> global batch 16 (paper)
num_workers: 6
shuffle_buffer: 200
train_batches_per_epoch: null
max_frames: 40

generate: null
pack:
  seed: ${seed}
pack_workers: 16
anchors:
  k: 20
  seed: ${seed}

features:
  cameras: [front, left, right, rear, center]
  image_sizes: {front: [224, 224], left: [128, 128], right: [128, 128], rear: [128, 128], center: [128, 128]}
  use_lidar: true
  lidar_max_points: 40000
  max_instruction_tokens: 64
  max_frames: ${..max_frames}
  train_window: random_end  # which frames make a sample: random_end (a window ending anywhere) | head (first frames)
  eval_window: chunks       # chunks (every frame once, windows ending at the clip's end) | head
  seed: ${seed}
  augment:
    enabled: true
    scale_jitter: [0.95, 1.05]
    yaw:                      # the car's heading turned by an offset (lad_drive/data/yaw_rotation.py; docs/data.md)
      probability: 0.0
      offsets_deg: [-8.0, -4.0, 4.0, 8.0]   # + = turned left
      camera_fov_deg: 100.0   # LMDrive's cameras
