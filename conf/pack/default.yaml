# `lad-data pack`: LMDrive / GraphPilot routes -> webdataset clip shards. Paper (LMDrive) sizes.
# CLI flags override these keys; the resolved config is recorded in OUT/manifest.json.
seed: 0                          # clip windows, paraphrase choice, notice draw and route order derive from it
label_source: geometric          # geometric (data_tools.labeling, conf/labeling/) | gt_command (dataset RoadOption)
instruction_table: null          # null = packaged table; or a path to an LMDrive instruction_dict.json
jpeg_quality: 90                 # JPEG quality of the pack-time crops
multiprocessing_context: spawn   # start method of the --workers pool (spawn is safe next to torch/CUDA)

clips:                           # LMDrive training-loader windowing, drawn once at pack time
  interval: 2                    # source frames between clip frames (0.2 s)
  max_frames: 40                 # at most 40 clip frames (8 s)
  window_frames: 80              # source frames covered by one window
  start_jitter: 2                # start = start_frame + U{0..start_jitter}
  end_jitter: 1                  # end = start + window_frames - U{0..end_jitter}
  argless_backstep_max: 16       # argument-free instructions: step back U{0..min(16, max(0, 80 - length))}
  turn_end_extension: 12         # Turn-* instructions: end_frame + 12
  min_frames: 4                  # shorter clips are skipped (reason clip_too_short)
  notice_probability: 1.0        # keep a notice in the window with this probability (1.0: always; LMDrive's
                                 # 0.25 attach rate belongs to training-time augmentation)

split:                           # LMDrive default: weathers 12, 13, 20 are validation
  val_weathers: [12, 13, 20]
  val_towns: []

shards:
  clips_per_shard: 128           # used when num_shards is null
  num_shards:                    # fixed shard counts per split (null = from clips_per_shard)
    train: null
    val: null
  shuffle_routes: true           # seeded route order before chunking, so shards mix towns and weathers

cameras:                         # model input sizes: (width, height) resize then square centre crop
  front_resize: [341, 256]
  front_crop: 224
  side_resize: [195, 146]
  side_crop: 128
  center_fraction: 0.16          # rgb_center = crop of the raw front, 128 of 800 px wide ...
  center_size: 128               # ... resized to this size

lidar:
  ego_half_extent_m: 1.2         # points with |x| < 1.2 and |y| < 1.2 m are the ego vehicle
